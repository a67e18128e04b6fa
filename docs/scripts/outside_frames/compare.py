"""Imported runs against the twin run they were made from: intrinsics, PSNR of the frames,
IoU of the carried-over masks (the 4:3 crop: against the twin's frame cropped and scaled alike)."""

import json
import sys
from pathlib import Path

import cv2
import numpy as np

twin, data = Path(sys.argv[1]), Path(sys.argv[2])
ti = json.loads((twin / "meta.json").read_text())["intrinsics"]
for name, crop in (
    ("full", None),
    ("crop43", (80, 45, 560, 315)),
):  # 4:3 → the twin's x 80..560, y 45..315
    run = data / "runs" / name
    it = json.loads((run / "meta.json").read_text())["intrinsics"]
    psnr, iou = [], []
    for k, img in enumerate(sorted((twin / "images").glob("*.jpg"))):
        a = cv2.imread(str(img))
        m = cv2.imread(str(twin / "masks" / f"{img.stem}.png"), 0)
        if crop:
            x0, y0, x1, y1 = crop
            a = cv2.resize(a[y0:y1, x0:x1], (640, 360), interpolation=cv2.INTER_CUBIC)
            m = cv2.resize(m[y0:y1, x0:x1], (640, 360), interpolation=cv2.INTER_NEAREST)
        b = cv2.imread(str(run / "images" / f"{k:06d}.jpg"))
        psnr.append(cv2.PSNR(a, b))
        mb = cv2.imread(str(run / "masks" / f"{k:06d}.png"), 0) > 0
        ma = m > 0
        if ma.sum() >= 60:
            iou.append((ma & mb).sum() / (ma | mb).sum())
    print(
        f"{name}: intrinsics f {it['f']:.3f} cx {it['cx']:.2f} cy {it['cy']:.2f} (twin f {ti['f']:.3f}); "
        f"PSNR {np.mean(psnr):.1f} dB (min {np.min(psnr):.1f}); mask IoU {np.mean(iou):.4f} (min {np.min(iou):.4f}) over {len(iou)} frames"
    )

# the same labels rasterised at the twin's own size (no import): what the import adds is the difference
from nser.data.ground_truth import read_truth  # noqa: E402

base, through = [], []
for t in read_truth(twin / "images", twin / "labels"):
    m = cv2.imread(str(twin / "masks" / f"{t.name}.png"), 0) > 0
    if m.sum() < 60:
        continue
    lab = t.mask(m.shape)
    imp = cv2.imread(str(data / "runs" / "full" / "masks" / f"{t.name}.png"), 0) > 0
    base.append((m & lab).sum() / (m | lab).sum())
    through.append((imp & lab).sum() / (imp | lab).sum())
print(
    f"labels rasterised at 640x360 vs twin masks: IoU {np.mean(base):.4f} (min {np.min(base):.4f}); "
    f"imported (1080p, ingested back) vs rasterised labels: IoU {np.mean(through):.4f} (min {np.min(through):.4f})"
)
