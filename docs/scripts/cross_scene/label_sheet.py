"""A picture sheet of the two meanings of front and back on the same frames (docs/results.md).

    python docs/scripts/cross_scene/label_sheet.py OUT.jpg BODY_RUN ANNOTATION_RUN FRAMES

BODY_RUN and ANNOTATION_RUN are the same run generated with ``sim.part_labels=body`` and
``sim.part_labels=annotation``; FRAMES a comma list of frame indices. Rows: the frame (cropped round
the car, 2×), the twin's body labels, the paper's annotation labels (red front, blue back).
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
from split_sheet import colour, crop, label

from nser.core.io import atomic_write_bytes


def main() -> None:
    out, body, ann, frames = sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3]), sys.argv[4]
    cols = []
    for i in (int(f) for f in frames.split(",")):
        name = f"{i:06d}"
        img = cv2.imread(str(body / "images" / f"{name}.jpg"))
        parts = [
            cv2.imread(str(r / "parts" / f"{name}.png"), cv2.IMREAD_UNCHANGED) for r in (body, ann)
        ]
        if img is None or any(p is None for p in parts):
            raise SystemExit(f"frame {name} is missing from {body} or {ann}")
        v, u = np.nonzero(parts[0] > 0)
        centre = (int(v.mean()), int(u.mean()))
        tiles = [label(crop(img, centre), f"frame {i}")]
        tiles += [
            label(crop(colour(p), centre), t)
            for p, t in zip(parts, ("body", "annotation"), strict=True)
        ]
        cols.append(np.vstack(tiles))
    sheet = np.hstack(cols)
    ok, buf = cv2.imencode(".jpg", sheet, [cv2.IMWRITE_JPEG_QUALITY, 90])
    atomic_write_bytes(out, buf.tobytes())
    print(out, sheet.shape)


if __name__ == "__main__":
    main()
