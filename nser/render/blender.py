"""Blender Cycles as the second renderer: the twin's scene description rendered path-traced.

The twin (:class:`nser.sim.twin.Twin`) stays the one source of the scene: the car's visual
shapes and their poses come from its pybullet body (so a user's URDF or scale is followed), the
room sizes, textures and ceiling light from its config, the cameras from its intrinsics and
gimbal. This module turns that into a JSON scene description, runs
:mod:`nser.render.blender_worker` in an interpreter that has ``bpy`` (a separate process: ``bpy``
5.0 pins numpy < 2, the project runs on numpy 2), and reads back the image with its own ground
truth: the car mask from the object-index pass, the part map from the depth pass.

What differs from the twin on purpose: path-traced light (an area light with soft shadows, a
dim sky fill, bounce light), physically based materials, and by default a carpet that no
generator of the twin can make (Blender's own procedural texture nodes).
"""

from __future__ import annotations

import importlib.util
import logging
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from nser.core.errors import ConfigError, DataError, check_choice
from nser.core.io import write_json
from nser.geometry.camera import Intrinsics
from nser.render.geometry import blender_camera, part_map, pose_matrix

log = logging.getLogger(__name__)

WORKER = Path(__file__).with_name("blender_worker.py")
CAR_PASS = 1  # object pass index of the car; distractors get 2, 3, ...; the room 0
CARPETS = ("procedural", "twin")
ENV_PYTHON = "NSER_BLENDER_PYTHON"
INSTALL_HINT = (
    "install Blender's Python module in its own environment (it pins numpy < 2): "
    "`python3.11 -m venv ~/.venvs/bpy && ~/.venvs/bpy/bin/pip install bpy`, then pass "
    f"render_heldout.python=~/.venvs/bpy/bin/python or set {ENV_PYTHON}; a Blender 4.2+ "
    "executable (render_heldout.python=/path/to/blender) works too."
)


def worker_command(python: str | None = None) -> list[str]:
    """The command that runs the worker: in ``python`` (an interpreter with ``bpy`` or a
    ``blender`` executable), else ``$NSER_BLENDER_PYTHON``, else this interpreter when it has
    ``bpy``, else a ``blender`` on the PATH. A clear ConfigError when there is none."""
    exe = python or os.environ.get(ENV_PYTHON)
    if not exe:
        if importlib.util.find_spec("bpy") is not None:
            exe = sys.executable
        else:
            exe = shutil.which("blender")
    if not exe:
        raise ConfigError(
            f"the second renderer needs Blender's bpy and none was found; {INSTALL_HINT}"
        )
    path = shutil.which(os.path.expanduser(str(exe)))
    if path is None:
        raise ConfigError(
            f"render_heldout.python={exe!r} is not an executable file; {INSTALL_HINT}"
        )
    if Path(path).name.lower().startswith("blender"):
        return [
            path,
            "-b",
            "--factory-startup",
            "--python-exit-code",
            "1",
            "--python",
            str(WORKER),
            "--",
        ]
    return [path, str(WORKER)]


def has_bpy(python: str | None = None) -> bool:
    """Whether :func:`worker_command` finds an interpreter that imports ``bpy`` (for tests)."""
    try:
        cmd = worker_command(python)
    except ConfigError:
        return False
    if "-b" in cmd:
        return True
    probe = subprocess.run([cmd[0], "-c", "import bpy"], capture_output=True, timeout=120)
    return probe.returncode == 0


def _visual_shapes(client: int, uid: int, pass_index: int) -> list[dict]:
    """Blender objects of a pybullet body's visual shapes, in world coordinates."""
    import pybullet as pb

    out = []
    for vs in pb.getVisualShapeData(uid, physicsClientId=client):
        link, geom, dims, fname, lpos, lorn, rgba = vs[1], vs[2], vs[3], vs[4], vs[5], vs[6], vs[7]
        # visual frames are given in the link frame (the URDF's), not its centre-of-mass frame
        if link == -1:
            pos, orn = pb.getBasePositionAndOrientation(uid, physicsClientId=client)
            ipos, iorn = pb.getDynamicsInfo(uid, -1, physicsClientId=client)[3:5]
            frame = pose_matrix(pos, orn) @ np.linalg.inv(pose_matrix(ipos, iorn))
        else:
            st = pb.getLinkState(uid, link, computeForwardKinematics=1, physicsClientId=client)
            frame = pose_matrix(st[4], st[5])
        world = frame @ pose_matrix(lpos, lorn)
        o = {"matrix": world.tolist(), "rgba": list(rgba), "pass_index": pass_index}
        if geom == pb.GEOM_MESH:
            name = fname.decode() if isinstance(fname, bytes) else str(fname)
            o.update(kind="mesh", file=name, scale=[float(d) for d in dims])
        elif geom == pb.GEOM_BOX:
            o.update(kind="box", scale=[float(d) for d in dims])
        elif geom == pb.GEOM_CYLINDER:
            o.update(kind="cylinder", scale=[float(dims[1]), float(dims[1]), float(dims[0])])
        elif geom == pb.GEOM_SPHERE:
            o.update(kind="sphere", scale=[float(dims[0])] * 3)
        else:
            log.warning("visual shape of geometry type %s is not rendered by Blender", geom)
            continue
        out.append(o)
    return out


def _write_png(path: Path, rgb: np.ndarray) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    return str(path)


def scene_description(twin: Any, opts: Mapping[str, Any], folder: Path) -> dict:
    """The twin's scene (car, distractors, room, light) as the worker's JSON description.

    ``opts``: ``carpet`` (procedural | twin), ``carpet_colors``, ``light_power_w``,
    ``light_size_m``, ``sky_strength``, ``sky_color``. Textures the twin makes are written
    under ``folder/textures``."""
    check_choice("render_heldout.carpet", str(opts.get("carpet", "procedural")), CARPETS)
    sc = twin.scene
    objects = _visual_shapes(sc.client, sc.car.uid, CAR_PASS)
    for k, uid in enumerate(sc.distractor_ids):
        objects += _visual_shapes(sc.client, uid, CAR_PASS + 1 + k)
    if not any(o["pass_index"] == CAR_PASS for o in objects):
        raise ConfigError(
            "the car body has no visual shape Blender can render (mesh or primitive)."
        )
    carpet_tex, floor_tex, wall_tex = twin.textures
    tex = folder / "textures"
    geo = twin.geo
    hx, hy, hz = geo.room_size[0] / 2, geo.room_size[1] / 2, geo.room_height
    cx, cy = geo.carpet_size[0] / 2, geo.carpet_size[1] / 2
    tile = 2.0  # m: the twin's floor and wall textures are 2 m tiles
    floor = {
        "name": "floor",
        "corners": [[-hx, -hy, -0.002], [hx, -hy, -0.002], [hx, hy, -0.002], [-hx, hy, -0.002]],
        "material": {
            "kind": "image",
            "image": _write_png(tex / "floor.png", floor_tex),
            "repeat": [2 * hx / tile, 2 * hy / tile],
            "roughness": 0.7,
            "bump": 0.05,
        },
    }
    if str(opts.get("carpet", "procedural")) == "twin":
        carpet_mat = {
            "kind": "image",
            "image": _write_png(tex / "carpet.png", carpet_tex),
            "repeat": [1, 1],
            "roughness": 0.95,
            "bump": 0.2,
        }
    else:
        carpet_mat = {
            "kind": "procedural_carpet",
            "size_m": list(geo.carpet_size),
            "colors": [list(map(float, c)) for c in opts.get("carpet_colors") or []]
            or [[0.42, 0.24, 0.18], [0.16, 0.19, 0.27], [0.62, 0.55, 0.42]],
        }
    carpet = {
        "name": "carpet",
        "corners": [[-cx, -cy, 0.0], [cx, -cy, 0.0], [cx, cy, 0.0], [-cx, cy, 0.0]],
        "material": carpet_mat,
    }
    wall_png = _write_png(tex / "wall.png", wall_tex)
    wall_tile = float((twin.cfg.get("walls") or {}).get("tile_m") or tile)
    wall_tile_h = wall_tile * wall_tex.shape[0] / wall_tex.shape[1]
    walls = []
    for k, (a, b) in enumerate(
        (
            ((hx, -hy), (hx, hy)),
            ((-hx, hy), (-hx, -hy)),
            ((hx, hy), (-hx, hy)),
            ((-hx, -hy), (hx, -hy)),
        )
    ):
        length = float(np.hypot(b[0] - a[0], b[1] - a[1]))
        walls.append(
            {
                "name": f"wall{k}",
                "corners": [[*a, 0.0], [*b, 0.0], [*b, hz], [*a, hz]],
                "material": {
                    "kind": "image",
                    "image": wall_png,
                    "repeat": [length / wall_tile, hz / wall_tile_h],
                    "roughness": 0.9,
                },
            }
        )
    light = {
        "name": "ceiling",
        "type": "AREA",
        "position": list(twin.lighting.light_pos),
        "power_w": float(opts.get("light_power_w", 150.0)),
        "size_m": float(opts.get("light_size_m", 0.5)),
        "color": list(twin.lighting.tint),
    }
    return {
        "objects": objects,
        "surfaces": [floor, carpet, *walls],
        "lights": [light],
        "world": {
            "color": list(opts.get("sky_color", (0.8, 0.85, 1.0))),
            "strength": float(opts.get("sky_strength", 0.35)),
        },
    }


@dataclass
class RenderedFrame:
    """One Blender frame with its own ground truth (same fields as the twin's frame needs)."""

    name: str
    rgb: np.ndarray  # (H, W, 3) uint8
    part: np.ndarray  # (H, W) uint8 0 / 1 front / 2 back
    depth: np.ndarray  # (H, W) float32, inf where no object of the scene's objects
    cam_pos: np.ndarray
    R_wc: np.ndarray  # noqa: N815

    @property
    def mask(self) -> np.ndarray:
        return self.part > 0


@dataclass(frozen=True)
class Camera:
    name: str
    intr: Intrinsics
    cam_pos: np.ndarray
    R_wc: np.ndarray  # noqa: N815


def render(
    scene: dict,
    cameras: Sequence[Camera],
    settings: Mapping[str, Any],
    folder: Path,
    car_yaw: float,
    python: str | None = None,
) -> Iterator[RenderedFrame]:
    """Render ``cameras`` with Blender into ``folder`` (resumable) and yield the frames.

    ``settings``: ``samples``, ``denoise``, ``threads`` (0 = all cores), ``seed``,
    ``max_bounces``, ``view_transform``, ``exposure``."""
    if not cameras:
        return
    intr = cameras[0].intr
    if any(c.intr != intr for c in cameras):
        raise ConfigError("all cameras of one Blender render must share their intrinsics.")
    cmd = worker_command(python)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    spec = {
        **scene,
        "output_dir": str(folder / "frames"),
        "render": {
            "width": intr.width,
            "height": intr.height,
            "near": float(settings.get("near", 0.02)),
            "far": float(settings.get("far", 30.0)),
            "samples": int(settings.get("samples", 8)),
            "denoise": bool(settings.get("denoise", True)),
            "threads": int(settings.get("threads", 0)),
            "seed": int(settings.get("seed", 0)),
            "max_bounces": int(settings.get("max_bounces", 4)),
            "view_transform": str(settings.get("view_transform", "Standard")),
            "exposure": float(settings.get("exposure", 0.0)),
        },
        "cameras": [{"name": c.name, **blender_camera(c.intr, c.cam_pos, c.R_wc)} for c in cameras],
    }
    if spec["render"]["samples"] < 1:
        raise ConfigError(f"render_heldout.samples={spec['render']['samples']} must be >= 1.")
    path = write_json(folder / "scene.json", spec)
    t0 = time.perf_counter()
    times: list[float] = []
    with (
        open(folder / "worker.log", "a") as out_log,
        open(folder / "worker.err", "w+") as err_log,
    ):
        proc = subprocess.Popen(
            [*cmd, str(path)], stdout=subprocess.PIPE, stderr=err_log, text=True, bufsize=1
        )
        try:
            assert proc.stdout is not None
            for line in proc.stdout:
                out_log.write(line)
                if line.startswith("frame "):
                    times.append(float(line.split()[2]))
                    log.info(
                        "Blender frame %s: %s s (%d/%d)",
                        *line.split()[1:3],
                        len(times),
                        len(cameras),
                    )
            rc = proc.wait()
        finally:
            if proc.poll() is None:  # interrupted: stop the worker (rendered frames are kept)
                proc.terminate()
                proc.wait()
        if rc != 0:
            err_log.seek(0)
            tail = " ".join(err_log.read().strip().splitlines()[-6:])
            raise DataError(f"Blender's worker failed (exit {rc}) on {path}: {tail}")
    log.info(
        "Blender rendered %d frame(s) in %.1f s (%s s a frame)",
        len(times),
        time.perf_counter() - t0,
        f"{np.mean(times):.2f}" if times else "-",
    )
    for c in cameras:
        yield load_frame(folder / "frames", c, car_yaw)


def load_frame(frames_dir: Path, cam: Camera, car_yaw: float) -> RenderedFrame:
    """A worker's output for ``cam``: the image, and the ground truth from its passes."""
    png, npz = frames_dir / f"{cam.name}.png", frames_dir / f"{cam.name}.npz"
    bgr = cv2.imread(str(png), cv2.IMREAD_COLOR)
    if bgr is None or not npz.is_file():
        raise DataError(f"Blender's worker left no {png} / {npz}; delete {frames_dir} and re-run.")
    with np.load(npz) as z:
        depth, index = z["depth"], z["index"]
    mask = index == CAR_PASS
    part = part_map(mask, depth, cam.intr, cam.cam_pos, cam.R_wc, car_yaw=car_yaw)
    objects = index >= CAR_PASS
    return RenderedFrame(
        cam.name,
        cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB),
        part,
        np.where(objects, depth, np.float32(np.inf)).astype(np.float32),
        np.asarray(cam.cam_pos, float),
        np.asarray(cam.R_wc, float),
    )
