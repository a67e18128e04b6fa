"""Outside sources from a twin run: its frames ×3 (1920×1080 jpg, an mp4) and a 4:3 crop of them
(1440×1080), with the run's YOLO-seg labels mapped, and the calibrations of both cameras."""

import sys
from pathlib import Path

import cv2
import numpy as np

run, out = Path(sys.argv[1]), Path(sys.argv[2])
K = 465.60288917518244 * 3
for d in ("full", "full_labels", "crop43", "crop43_labels"):
    (out / d).mkdir(parents=True, exist_ok=True)
vw = cv2.VideoWriter(str(out / "clip.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (1920, 1080))
for k, img in enumerate(sorted((run / "images").glob("*.jpg"))):
    big = cv2.resize(cv2.imread(str(img)), (1920, 1080), interpolation=cv2.INTER_CUBIC)
    name = f"frame_{k + 1}"
    cv2.imwrite(str(out / "full" / f"{name}.jpg"), big, [cv2.IMWRITE_JPEG_QUALITY, 90])
    cv2.imwrite(
        str(out / "crop43" / f"{name}.jpg"), big[:, 240:1680], [cv2.IMWRITE_JPEG_QUALITY, 90]
    )
    vw.write(big)
    lab = (run / "labels" / f"{img.stem}.txt").read_text()
    (out / "full_labels" / f"{name}.txt").write_text(lab)
    rows = []
    for line in lab.splitlines():
        v = np.array(line.split()[1:], float).reshape(-1, 2)
        v[:, 0] = np.clip((v[:, 0] * 1920 - 240) / 1440, 0, 1)
        rows.append("0 " + " ".join(f"{x:.6f}" for x in v.reshape(-1)))
    (out / "crop43_labels" / f"{name}.txt").write_text("\n".join(rows) + ("\n" if rows else ""))
vw.release()
(out / "full.txt").write_text(f"# size: 1920 1080\n{K} 0 960\n0 {K} 540\n0 0 1\n")
(out / "crop43.txt").write_text(f"# size: 1440 1080\n{K} 0 720\n0 {K} 540\n0 0 1\n")
