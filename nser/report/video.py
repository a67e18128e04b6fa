"""Annotated flight videos: the frame, goal (green) and current (red, front edge thick) keypoints,
error and commands. Written to a temporary name and renamed when closed."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from nser.geometry.camera import Intrinsics


def annotate(rgb: np.ndarray, kp: np.ndarray | None, goal: np.ndarray, row: dict) -> np.ndarray:
    img = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    s = max(1, img.shape[1] // 320)
    cv2.polylines(img, [np.round(goal).astype(np.int32)], True, (0, 200, 0), s)
    if kp is not None:
        p = np.round(kp).astype(np.int32)
        cv2.polylines(img, [p], True, (0, 0, 230), s)
        cv2.line(img, tuple(p[0]), tuple(p[1]), (0, 0, 255), 2 * s)
        for i, q in enumerate(p):
            cv2.putText(
                img, str(i), tuple(q), cv2.FONT_HERSHEY_SIMPLEX, 0.3 * s, (255, 255, 255), 1
            )
    err = row.get("error_px", np.nan)
    txt = f"t={row['t']:.1f}s err={err:.0f}px cmd=({row['cmd_roll']},{row['cmd_pitch']},{row['cmd_yaw']})"
    cv2.putText(
        img, txt, (4, 12 * s), cv2.FONT_HERSHEY_SIMPLEX, 0.35 * s, (255, 255, 255), 1, cv2.LINE_AA
    )
    return img


class VideoWriter:
    def __init__(self, path: Path, intr: Intrinsics, fps: float) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = self.path.with_name(f".{self.path.stem}.tmp{os.getpid()}{self.path.suffix}")
        self.w = cv2.VideoWriter(
            str(self.tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (intr.width, intr.height)
        )
        self.n = 0

    def write(self, rgb: np.ndarray | None, kp, goal, row) -> None:
        if rgb is not None:
            self.w.write(annotate(rgb, kp, goal, row))
            self.n += 1

    def close(self) -> None:
        self.w.release()
        if self.n and self.tmp.exists():
            os.replace(self.tmp, self.path)
        else:
            self.tmp.unlink(missing_ok=True)
