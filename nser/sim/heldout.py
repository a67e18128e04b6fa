"""The held-out scene's files (``sim=heldout``): a car and a floor that training never sees.

``python -m nser.sim.heldout [DIR]`` (default ``data/heldout_scene``) writes, all generated here
(nothing downloaded, free to use):

- ``car.glb`` — :func:`heldout_car`: a rounded green hatchback with a white roof, an orange
  front bumper and dark wheels, front along the mesh's ``+x``. Its shape (ellipsoid body and
  cabin) is neither the pybullet racecar nor the prism-built cars of :mod:`nser.sim.cars` that
  ``sim=twin_random`` trains on, nor the project's boxy toy car that it scatters as a distractor;
- ``floor.png`` — :func:`parquet_floor`: a wooden plank floor with grain, knots and a few
  scattered dark mats, unlike the procedural carpets and the cartoon-car rugs of training.

``conf/sim/heldout.yaml`` points at these files and sets its light just outside the training
ranges of ``conf/sim/twin_random.yaml``. Cross-scene figures: ``docs/results.md``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from nser.core.io import atomic_write_bytes

DEFAULT_DIR = "data/heldout_scene"


def heldout_car(length: float = 0.4) -> Any:
    """A rounded hatchback (front +x, up +z), ``length`` mesh units long; a ``trimesh.Scene``."""
    import trimesh

    s = length / 0.4

    def ellipsoid(radii, pos, rgb):
        m = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
        m.apply_scale(np.asarray(radii) * s)
        m.apply_translation(np.asarray(pos) * s)
        m.visual.face_colors = [*rgb, 255]
        return m

    parts = [
        ellipsoid((0.20, 0.095, 0.05), (0.0, 0.0, 0.07), (40, 160, 70)),  # body, green
        ellipsoid((0.11, 0.08, 0.055), (-0.03, 0.0, 0.11), (235, 235, 235)),  # roof, white
        ellipsoid((0.025, 0.08, 0.03), (0.18, 0.0, 0.06), (250, 120, 20)),  # bumper, orange
    ]
    for x in (0.12, -0.12):
        for y in (0.085, -0.085):
            w = trimesh.creation.cylinder(radius=0.032 * s, height=0.03 * s, sections=20)
            w.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
            w.apply_translation(np.array([x, y, 0.032]) * s)
            w.visual.face_colors = [35, 30, 30, 255]
            parts.append(w)
    return trimesh.Scene(parts)


def parquet_floor(size: int = 512, seed: int = 0) -> np.ndarray:
    """A top view (RGB uint8) of a wooden plank floor with grain, knots and two dark mats."""
    rng = np.random.default_rng(seed)
    img = np.zeros((size, size, 3), np.float32)
    plank_w = size // 8
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    for i in range(8):
        y0, y1 = i * plank_w, (i + 1) * plank_w
        tone = np.array([150, 100, 60], np.float32) * rng.uniform(0.8, 1.15)
        phase = rng.uniform(0, 2 * np.pi)
        grain = 0.88 + 0.12 * np.sin(xx[y0:y1] * 0.05 + 6 * np.sin(yy[y0:y1] * 0.21 + phase))
        img[y0:y1] = tone * grain[..., None]
        img[y1 - 2 : y1] *= 0.55  # the joint between planks
        for cut in rng.uniform(0, size, 2).astype(int):  # butt joints
            img[y0:y1, max(cut - 1, 0) : cut + 1] *= 0.6
    for _ in range(10):  # knots
        c = tuple(int(v) for v in rng.uniform(0, size, 2))
        ax = (int(rng.uniform(4, 9)), int(rng.uniform(2, 5)))
        cv2.ellipse(img, c, ax, 0, 0, 360, (70, 45, 25), -1)
    for _ in range(2):  # dark mats
        c = rng.uniform(0.15, 0.85, 2) * size
        w, h = rng.uniform(0.12, 0.22, 2) * size
        box = cv2.boxPoints(((float(c[0]), float(c[1])), (float(w), float(h)), rng.uniform(0, 90)))
        cv2.fillPoly(img, [box.astype(np.int32)], (45, 50, 60))
    light = 0.8 + 0.35 * (1 - xx / size) * (0.6 + 0.4 * yy / size)
    out = img * light[..., None] + rng.normal(0, 3, img.shape)
    return np.clip(out, 0, 255).astype(np.uint8)


def write_heldout(folder: str | Path = DEFAULT_DIR) -> dict[str, Path]:
    """Write ``car.glb`` and ``floor.png`` into ``folder`` (atomically; the same bytes each time)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    ok, png = cv2.imencode(".png", cv2.cvtColor(parquet_floor(), cv2.COLOR_RGB2BGR))
    assert ok
    return {
        "mesh": atomic_write_bytes(folder / "car.glb", heldout_car().export(file_type="glb")),
        "floor": atomic_write_bytes(folder / "floor.png", png.tobytes()),
    }


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) > 1 or (args and args[0].startswith("-")):
        print(
            f"usage: python -m nser.sim.heldout [DIR]   (default {DEFAULT_DIR}: car.glb, floor.png)"
        )
        return 2
    for name, p in write_heldout(args[0] if args else DEFAULT_DIR).items():
        print(f"{name}: {p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
