"""Does a controller's keypoint order turn over during its flights? (docs/results.md)

    python docs/scripts/cross_scene/order_changes.py EVAL_DIR [EVAL_DIR ...]

For every flight log (``flights/*.csv`` of ``python -m nser.evaluate``) it compares the
controller's ordered keypoints of each frame with those of the frame before: the cyclic shift
of the four corners that brings them closest. A shift other than 0 is a change of the front
decision between two frames (2: front and back exchanged; 1 or 3: a quarter turn). Prints, per
evaluation, the flights, the frames compared and the changes, and the flights with any.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from nser.geometry.obb import closest_shift

KP = [f"kp_{a}{i}" for i in range(4) for a in "uv"]


def order_changes(points: np.ndarray) -> list[tuple[int, int]]:
    """(frame, shift) for each frame whose order is a cyclic shift of the previous frame's."""
    out = []
    for t in range(1, len(points)):
        a, b = points[t], points[t - 1]
        if not (np.isfinite(a).all() and np.isfinite(b).all()):
            continue
        if (k := closest_shift(a, b)) != 0:
            out.append((t, k))
    return out


for folder in map(Path, sys.argv[1:]):
    flights = sorted((folder / "flights").glob("*.csv"))
    frames, changed = 0, {}
    for f in flights:
        pts = pd.read_csv(f, usecols=KP)[KP].to_numpy(float).reshape(-1, 4, 2)
        frames += max(0, len(pts) - 1)
        if ch := order_changes(pts):
            changed[f.stem] = ch
    print(
        f"{folder}: {len(flights)} flights, {frames} frame pairs, "
        f"{sum(map(len, changed.values()))} order changes in {len(changed)} flights"
    )
    for name, ch in changed.items():
        print(f"  {name}: {ch[:10]}")
