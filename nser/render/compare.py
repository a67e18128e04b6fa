"""The second renderer against the twin, frame by frame: do both engines see the same scene?

For every frame of a held-out run, the twin renders the same drone pose; the two ground truths
are compared (mask IoU, part-label agreement, mask centroid offset) and a few frames are put side
by side (twin | Blender | Blender's part map) in one picture. A low IoU means the scene
description was not carried over (a car pose, scale or camera convention), not a look change.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from nser.core.io import atomic_write_bytes
from nser.data.runs import frame_name, read_table
from nser.geometry.obb import PART_BACK, PART_FRONT


def _tint(rgb: np.ndarray, part: np.ndarray) -> np.ndarray:
    out = rgb.copy()
    for label, colour in ((PART_FRONT, (255, 60, 60)), (PART_BACK, (60, 220, 60))):
        m = part == label
        out[m] = (0.45 * out[m] + 0.55 * np.array(colour)).astype(np.uint8)
    return out


def _label(img: np.ndarray, text: str) -> np.ndarray:
    img = img.copy()
    cv2.putText(img, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def twin_agreement(twin: Any, run_dir: Path, sheet_frames: int = 3) -> tuple[dict, np.ndarray]:
    """Per-frame agreement of a held-out run's ground truth with the twin's at the same poses,
    and a picture (RGB) of ``sheet_frames`` evenly spread frames, one row each."""
    table = read_table(run_dir)
    ext = "jpg" if (run_dir / "images" / f"{frame_name(0)}.jpg").is_file() else "png"
    rows, sheet = [], []
    pick = set(np.linspace(0, len(table) - 1, max(sheet_frames, 1)).round().astype(int).tolist())
    for i, r in table.iterrows():
        name = frame_name(int(r["frame"]))
        part = cv2.imread(str(run_dir / "parts" / f"{name}.png"), cv2.IMREAD_UNCHANGED)
        ref = twin.render(r["drone_x"], r["drone_y"], r["drone_z"], r["drone_yaw"], rgb=i in pick)
        a, b = part > 0, ref.mask
        union = int((a | b).sum())
        both = a & b
        row = {
            "frame": int(r["frame"]),
            "blender_pixels": int(a.sum()),
            "twin_pixels": int(b.sum()),
            "mask_iou": float((a & b).sum() / union) if union else None,
            "part_agreement": float((part[both] == ref.part[both]).mean()) if both.any() else None,
        }
        if a.any() and b.any():
            (va, ua), (vb, ub) = np.nonzero(a), np.nonzero(b)
            row["centroid_du"] = float(ua.mean() - ub.mean())
            row["centroid_dv"] = float(va.mean() - vb.mean())
        rows.append(row)
        if i in pick and sheet_frames > 0:
            bgr = cv2.imread(str(run_dir / "images" / f"{name}.{ext}"), cv2.IMREAD_COLOR)
            rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            sheet.append(
                np.hstack(
                    [
                        _label(ref.rgb, f"twin (pybullet) {name}"),
                        _label(rgb, "Blender Cycles"),
                        _label(_tint(rgb, part), "Blender GT parts (red front)"),
                    ]
                )
            )

    def stat(key: str) -> dict:
        v = np.array([r[key] for r in rows if r.get(key) is not None], float)
        if v.size == 0:
            return {"mean": None, "min": None, "n": 0}
        return {"mean": float(v.mean()), "min": float(v.min()), "n": int(v.size)}

    summary = {
        "frames": len(rows),
        "mask_iou": stat("mask_iou"),
        "part_agreement": stat("part_agreement"),
        "centroid_du": stat("centroid_du"),
        "centroid_dv": stat("centroid_dv"),
        "per_frame": rows,
    }
    return summary, (np.vstack(sheet) if sheet else np.zeros((1, 1, 3), np.uint8))


def write_png(path: Path, rgb: np.ndarray) -> Path:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError(f"could not encode {path}")
    return atomic_write_bytes(path, buf.tobytes())
