"""Example user files for the twin: a toy car mesh, a floor photo and a camera calibration.

``python -m nser.sim.examples DIR`` writes, all generated here (nothing downloaded):

- ``toy_car.glb`` — :func:`nser.sim.assets.toy_car`, its front along the mesh's **-y** axis (as
  many modelling tools export), 0.40 mesh units long;
- ``floor.png`` — a synthetic "photo" of a play rug: a beige weave printed with cartoon cars of
  many colours (distractors that look like the target, like the paper's carpet), with uneven
  lighting and sensor noise, 1.0 m across per copy;
- ``cam.yaml`` — a calibration in the ROS ``camera_info`` layout: an Anafi-like 1280×720 camera
  with mild barrel distortion.

They serve the walkthrough in ``docs/user_scene.md`` and stand in for the user's own files.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2

from nser.core.io import atomic_write_bytes, atomic_write_text
from nser.sim.textures import rug_photo

CALIBRATION_YAML = """\
# An Anafi-like camera calibrated at 1280x720 (ROS camera_info layout)
image_width: 1280
image_height: 720
camera_matrix:
  rows: 3
  cols: 3
  data: [925.0, 0.0, 646.0, 0.0, 921.0, 355.0, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.12, 0.05, 0.0004, -0.0006, 0.0]
"""


def write_examples(folder: str | Path) -> dict[str, Path]:
    """Write the example mesh, floor photo and calibration into ``folder`` (atomically)."""
    from nser.sim.assets import toy_car

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    glb = toy_car(0.4, front_axis="-y", up_axis="+z").export(file_type="glb")
    ok, png = cv2.imencode(".png", cv2.cvtColor(rug_photo(), cv2.COLOR_RGB2BGR))
    assert ok
    paths = {
        "mesh": atomic_write_bytes(folder / "toy_car.glb", glb),
        "floor": atomic_write_bytes(folder / "floor.png", png.tobytes()),
        "calibration": atomic_write_text(folder / "cam.yaml", CALIBRATION_YAML),
    }
    return paths


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1 or args[0].startswith("-"):
        print("usage: python -m nser.sim.examples DIR   (writes toy_car.glb, floor.png, cam.yaml)")
        return 2
    for name, p in write_examples(args[0]).items():
        print(f"{name}: {p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
