"""The digital twin: scene + room + gimbal camera, rendering RGB with exact ground truth.

Ground truth for every frame: the car mask, the front/back part map (``sim.part_labels``: the
paper's annotation split of the mask, or the car's depth pixels unprojected into the car frame and
split at its footprint centre), the optical-axis depth, car and drone poses, intrinsics and
extrinsics. With ``rgb=False`` only the objects are rendered (the car
needs no room to be segmented).
"""

from __future__ import annotations

import logging
import math
import pkgutil
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pybullet as pb

from nser.core.errors import ConfigError, check_choice, check_range
from nser.core.io import atomic_write_bytes
from nser.geometry.calibration import camera_intrinsics, render_maps
from nser.geometry.camera import Intrinsics, camera_rotation
from nser.geometry.obb import PART_BACK, PART_FRONT
from nser.geometry.split import PART_LABELS, part_map_as
from nser.sim import appearance
from nser.sim.assets import prepare_target_mesh, toy_car
from nser.sim.randomize import SceneDraw, draw_scene
from nser.sim.room import Lighting, RoomGeometry, RoomRenderer
from nser.sim.scene import Scene
from nser.sim.textures import (
    carpet_texture,
    floor_texture,
    lay_mats,
    load_image,
    rug_photo,
    tiled_texture,
    wall_texture,
)

log = logging.getLogger(__name__)

GIMBAL_RANGE_DEG = (30.0, 90.0)
TARGET_CACHE = "outputs/cache/meshes"  # converted target meshes (sim.target.cache_dir)
URDF_TARGET = "urdf"  # in a sim.target.mesh list: the sim.car URDF instead of a mesh
QUALITIES = ("low", "high")
RENDERERS = ("tiny", "egl", "auto")


@dataclass
class Frame:
    """One rendered frame and its ground truth."""

    rgb: np.ndarray | None  # (H, W, 3) uint8 RGB
    part: np.ndarray  # (H, W) uint8: 0 background, 1 front, 2 back
    depth: np.ndarray  # (H, W) float32 optical-axis depth (m) of objects, inf on the room
    intr: Intrinsics
    cam_pos: np.ndarray  # world position of the camera (m)
    R_wc: np.ndarray  # noqa: N815 - world-from-camera rotation (OpenCV camera axes)
    gimbal_deg: float
    drone: dict[str, float] = field(default_factory=dict)
    car: dict[str, float] = field(default_factory=dict)

    @property
    def mask(self) -> np.ndarray:
        return self.part > 0

    def extrinsics(self) -> np.ndarray:
        """4×4 camera-from-world transform."""
        T = np.eye(4)  # noqa: N806
        T[:3, :3] = self.R_wc.T
        T[:3, 3] = -self.R_wc.T @ self.cam_pos
        return T


def _images(key: str, value: Any) -> list[np.ndarray]:
    """One image or a list of images (for randomisation) from a path or a list of paths."""
    if value is None or value == "" or value == []:
        return []
    paths = [value] if isinstance(value, str) else list(value)
    return [load_image(key, p) for p in paths]


def _pick(images: list[np.ndarray], pick: Any, seed: int) -> np.ndarray:
    return images[(int(pick) if pick is not None else seed) % len(images)]


@dataclass
class SceneInputs:
    """What the user's files give the twin, all checked before anything is built or written."""

    intr: Intrinsics
    floor_images: list[np.ndarray]
    wall_images: list[np.ndarray]
    target_obj: str | None = None
    target_info: dict | None = None
    # all of sim.target.mesh; (None, None) is the sim.car URDF
    targets: list[tuple[str | None, dict | None]] = field(default_factory=list)
    random_floor_images: list[np.ndarray] = field(default_factory=list)

    def choose_target(self, index: int) -> None:
        if self.targets:
            self.target_obj, self.target_info = self.targets[index % len(self.targets)]


def check_scene(sim: Mapping[str, Any], camera: Mapping[str, Any]) -> SceneInputs:
    """Read and check the calibration, floor/wall images and target meshes of a twin config.

    Bad input is a ConfigError. The target meshes are converted for pybullet into their cache
    folder (only once a mesh has loaded and checked out; later calls find it there).
    """
    intr = camera_intrinsics(camera)
    floor = sim.get("floor") or {}
    walls = sim.get("walls") or {}
    inputs = SceneInputs(
        intr,
        _images("sim.floor.image", floor.get("image")),
        _images("sim.walls.image", walls.get("image")),
    )
    for key, group in (("sim.floor.tile_m", floor), ("sim.walls.tile_m", walls)):
        t = group.get("tile_m")
        try:
            bad = t is not None and not (0.01 <= float(t) <= 100.0)
        except (TypeError, ValueError):
            bad = True
        if bad:
            raise ConfigError(
                f"{key}={t!r} must be the metres one copy of the image covers (0.01–100)."
            )
    rnd = sim.get("randomize") or {}
    inputs.random_floor_images = _images("sim.randomize.floor_images", rnd.get("floor_images"))
    target = sim.get("target") or {}
    meshes = target.get("mesh")
    if meshes:  # one mesh, or a list (one per twin): paths or mappings overriding the settings
        entries = [meshes] if isinstance(meshes, str | Mapping) else list(meshes)
        for e in entries:
            if e == URDF_TARGET:  # the sim.car URDF (the racecar) as one of the list's targets
                inputs.targets.append((None, None))
                continue
            t = {**target, **(e if isinstance(e, Mapping) else {"mesh": e})}
            obj, info = prepare_target_mesh(t, target.get("cache_dir") or TARGET_CACHE)
            inputs.targets.append((str(obj), info))
        pick = target.get("pick")
        inputs.choose_target(int(pick) if pick is not None else int(sim.get("seed", 0)))
    return inputs


def _distractor_cars(
    inputs: SceneInputs, sim: Mapping[str, Any], draw: SceneDraw
) -> list[tuple[str, float]]:
    """Car-like distractors: the list's other target meshes, then the project's toy car."""
    if draw.distractor_cars <= 0:
        return []
    cache = Path((sim.get("target") or {}).get("cache_dir") or TARGET_CACHE)
    glb = cache / "toy_car_distractor.glb"
    if not glb.is_file():
        atomic_write_bytes(glb, toy_car(0.4).export(file_type="glb"))
    toy, _ = prepare_target_mesh({"mesh": str(glb), "length_m": 0.4}, cache)
    pool = [o for o, _ in inputs.targets if o not in (None, inputs.target_obj)] + [str(toy)]
    rng = np.random.default_rng(draw.seed + 3)
    return [
        (pool[i % len(pool)], float(rng.uniform(*draw.distractor_scale)))
        for i in range(draw.distractor_cars)
    ]


def _interp(name: str) -> int:
    check_choice("sim.qualities.*.interpolation", name, ("nearest", "linear"))
    return cv2.INTER_NEAREST if name == "nearest" else cv2.INTER_LINEAR


class Twin:
    """The twin of the paper's test room, built from the ``sim`` and ``camera`` config groups."""

    def __init__(
        self, sim: Mapping[str, Any], camera: Mapping[str, Any], quality: str | None = None
    ) -> None:
        self.cfg = sim
        self.quality = str(quality or sim.get("quality", "low"))
        check_choice("sim.quality", self.quality, QUALITIES)
        self.part_labels = str(sim.get("part_labels", PART_LABELS[0]))
        check_choice("sim.part_labels", self.part_labels, PART_LABELS)
        self.q = sim["qualities"][self.quality]
        inputs = check_scene(sim, camera)
        seed = int(sim.get("seed", 0))
        rnd = sim.get("randomize") or {}
        # one scene draw per twin (its seeds: sim.seed and the carpet seed, which
        # generate.randomize_carpet changes per run); None: the configured scene as it is
        self.draw: SceneDraw | None = None
        if rnd:
            self.draw = draw_scene(
                rnd,
                (seed, int((sim.get("carpet") or {}).get("seed", 0))),
                len(inputs.random_floor_images),
                len(inputs.targets),
            )
            inputs.choose_target(self.draw.target_index)
        self.intr = inputs.intr
        self.target_info = inputs.target_info
        # a calibrated lens: render its ideal pinhole (grown to hold every ray), then remap
        self._render_intr, self._lens_maps = self.intr, None
        if self.intr.lens is not None:
            self._render_intr, mx, my = render_maps(self.intr.lens)
            self._lens_maps = (mx, my)
        self.near, self.far = float(camera.get("near", 0.02)), float(camera.get("far", 30.0))
        self.gimbal_deg = 45.0
        self.set_gimbal(float(camera.get("gimbal_deg", 45.0)))
        car = sim["car"]
        room = sim["room"]
        self.geo = RoomGeometry(
            tuple(room["carpet_size"]), tuple(room["size"]), float(room["height"])
        )
        self.scene = Scene(
            str(car["urdf"]),
            float(car["scale"]),
            float(car.get("yaw_deg", 0.0)),
            int(sim.get("distractors", 0)) + (self.draw.distractors if self.draw else 0),
            seed if self.draw is None else self.draw.seed,
            self.geo.carpet_size,
            target_obj=inputs.target_obj,
        )
        if self.draw is not None:
            self.scene.add_mesh_distractors(
                _distractor_cars(inputs, sim, self.draw),
                np.random.default_rng(self.draw.seed + 5),
                self.geo.carpet_size,
                tint=True,
            )
        self._renderer = self._pick_renderer(str(sim.get("renderer", "tiny")))
        self._seed = seed if self.draw is None else self.draw.seed
        self._appearance = dict(sim.get("appearance") or {})
        rand_app = self._appearance.pop("random", None)
        self._sensor = appearance.SensorModel(rand_app, seed + 23) if rand_app else None
        ppm = float(self.q["texture_ppm"])
        floor, walls = sim.get("floor") or {}, sim.get("walls") or {}
        d = self.draw
        if d is not None and not inputs.floor_images and d.floor != "procedural":
            img = (
                rug_photo(512, d.carpet_seed, d.rug_cars)
                if d.floor == "cars"
                else inputs.random_floor_images[d.floor_image]
            )
            carpet = tiled_texture(img, self.geo.carpet_size, ppm, d.floor_tile_m)
        elif d is not None and not inputs.floor_images:
            carpet = carpet_texture(d.carpet_style, d.carpet_seed, self.geo.carpet_size, ppm)
        elif inputs.floor_images:  # the user's carpet photo, tiled every floor.tile_m metres
            t = floor.get("tile_m")
            carpet = tiled_texture(
                _pick(inputs.floor_images, floor.get("pick"), seed),
                self.geo.carpet_size,
                ppm,
                None if t is None else float(t),
            )
        else:
            carpet = carpet_texture(
                str(sim["carpet"]["style"]),
                int(sim["carpet"].get("seed", seed)),
                self.geo.carpet_size,
                ppm,
            )
        if d is not None and d.floor_mats:
            mats = np.random.default_rng([d.seed, 6151])
            carpet = lay_mats(carpet, mats, d.floor_mats, ppm, d.mat_side_m)
        if inputs.wall_images:  # one tile of walls.tile_m metres, repeated along the walls
            img = _pick(inputs.wall_images, walls.get("pick"), seed)
            tm = float(walls.get("tile_m") or 2.0)
            wall = tiled_texture(img, (tm, tm * img.shape[0] / img.shape[1]), ppm, None)
        else:
            wall = wall_texture(seed, pixels_per_m=ppm / 3)
        self.textures = (carpet, floor_texture(seed, pixels_per_m=ppm / 2), wall)
        self.light = dict(self.q["lighting"])
        if d is not None:  # the drawn light: direction, strength and colour
            self.light.update(d.light)
            self.light["color"] = list(d.light["tint"])
        lt = self.light
        self.lighting = Lighting(
            ambient=float(lt["ambient"]),
            diffuse=float(lt["diffuse"]),
            light_pos=tuple(lt.get("position", (0.3, -0.4, 2.8))),
            tint=tuple(lt.get("tint", (1.0, 1.0, 1.0))),
            shadow_strength=float(self.q.get("floor_shadow", 0.0)),
        )
        car_fp = ((0.0, 0.0), self.scene.car.half_length, self.scene.car.half_width)
        self.room = RoomRenderer(
            self.geo,
            *self.textures,
            self.lighting,
            ppm,
            car_fp,
            _interp(str(self.q["interpolation"])),
        )

    # -- configuration --------------------------------------------------------------------------
    def set_gimbal(self, pitch_deg: float) -> None:
        """Tilt the gimbal to ``pitch_deg`` below the horizon (30–90°)."""
        check_range("camera.gimbal_deg", pitch_deg, *GIMBAL_RANGE_DEG)
        self.gimbal_deg = float(pitch_deg)

    def _pick_renderer(self, name: str) -> int:
        check_choice("sim.renderer", name, RENDERERS)
        if name == "tiny":
            return pb.ER_TINY_RENDERER
        egl = pkgutil.get_loader("eglRenderer")
        if egl is not None:
            try:
                plugin = pb.loadPlugin(
                    egl.get_filename(), "_eglRendererPlugin", physicsClientId=self.scene.client
                )
                if plugin >= 0:
                    log.info("using pybullet's EGL renderer")
                    return pb.ER_BULLET_HARDWARE_OPENGL
            except pb.error:
                pass
        if name == "egl":
            raise ConfigError(
                "sim.renderer=egl but pybullet's EGL plugin could not load (no EGL/Mesa here); use sim.renderer=tiny or auto."
            )
        return pb.ER_TINY_RENDERER

    def describe(self) -> dict[str, Any]:
        """What this twin shows (for a run's meta.json): its target and its scene draw."""
        target = (self.target_info or {}).get("source") or str(self.cfg["car"]["urdf"])
        out: dict[str, Any] = {"target": target}
        if self.draw is not None:
            out["draw"] = asdict(self.draw)
        return out

    @property
    def car(self) -> dict[str, float]:
        return {"x": 0.0, "y": 0.0, "yaw": self.scene.car_yaw}

    def camera_pose(
        self, x: float, y: float, z: float, yaw: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Camera position and world-from-camera rotation for a drone pose (gimbal-stabilised)."""
        off = np.asarray(self.cfg.get("camera_offset", (0.0, 0.0, 0.0)), float)
        c, s = math.cos(yaw), math.sin(yaw)
        pos = np.array([x + c * off[0] - s * off[1], y + s * off[0] + c * off[1], z + off[2]])
        return pos, camera_rotation(yaw, math.radians(self.gimbal_deg))

    # -- rendering ------------------------------------------------------------------------------
    def render(self, x: float, y: float, z: float, yaw: float, rgb: bool = True) -> Frame:
        """Render the view of a drone at (x, y, z, yaw) with ground truth."""
        cam_pos, R = self.camera_pose(x, y, z, yaw)  # noqa: N806
        ss = int(self.q.get("supersample", 1)) if rgb else 1
        rintr = self._render_intr
        intr = rintr.scaled(ss) if ss > 1 else rintr
        light = self.light
        obj_rgb, obj_depth, seg = self.scene.render(
            intr, cam_pos, R, self.near, self.far, light, self._renderer
        )
        part = self._part_map(seg, obj_depth, intr, cam_pos, R)
        depth = np.where(seg >= 0, obj_depth, np.float32(np.inf))
        image = None
        if rgb:
            # objects stand inside the room, so they always cover it
            image = self.room.render(intr, cam_pos, R)
            obj = seg >= 0
            image[obj] = obj_rgb[obj]
        if ss > 1:
            part = _downsample_parts(part, ss)
            image = cv2.resize(image, (rintr.width, rintr.height), interpolation=cv2.INTER_AREA)
            depth = depth[ss // 2 :: ss, ss // 2 :: ss]
        if image is not None and self.draw is not None:  # the target's drawn colour
            image = appearance.recolor_target(
                image, part > 0, self.draw.target_hue_deg, self.draw.target_brightness
            )
        if self._lens_maps is not None:  # the lens: labels and depth nearest, colour linear
            mx, my = self._lens_maps
            part = cv2.remap(part, mx, my, cv2.INTER_NEAREST, borderValue=0)
            depth = cv2.remap(depth, mx, my, cv2.INTER_NEAREST, borderValue=float("inf"))
            if image is not None:
                image = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderValue=(0, 0, 0))
        # per-frame draws seeded by the view, so frames do not depend on the render order
        fseed = _frame_seed(self._seed, x, y, z, yaw, self.gimbal_deg)
        if self._appearance:  # fixed effects (sim=twin_shifted); labels follow its distortion
            if image is None:
                part = appearance.warp_labels(part, self._appearance)
            else:
                frng = np.random.default_rng(fseed)
                image, part = appearance.apply(image, part, self._appearance, frng)
        if image is not None and self._sensor is not None:  # per-frame sensor draws
            image = self._sensor(image, fseed)
        # the labels' meaning (sim.part_labels), on the final mask
        part = part_map_as(
            part,
            self.part_labels,
            self.intr,
            yaw,
            math.radians(self.gimbal_deg),
            self.scene.car_yaw,
        )
        return Frame(
            rgb=image,
            part=part,
            depth=depth,
            intr=self.intr,
            cam_pos=cam_pos,
            R_wc=R,
            gimbal_deg=self.gimbal_deg,
            drone={"x": x, "y": y, "z": z, "yaw": yaw},
            car=self.car,
        )

    def _part_map(
        self,
        seg: np.ndarray,
        depth: np.ndarray,
        intr: Intrinsics,
        cam_pos: np.ndarray,
        R: np.ndarray,
    ) -> np.ndarray:  # noqa: N803
        """Front/back labels of the car's pixels: unproject, move into the car frame, split at x = 0."""
        part = np.zeros(seg.shape, np.uint8)
        v, u = np.nonzero(seg == self.scene.car.uid)
        if v.size == 0:
            return part
        cam = intr.unproject(np.stack([u + 0.5, v + 0.5], 1), depth[v, u])
        world = cam @ R.T + cam_pos
        cy, sy = math.cos(self.scene.car_yaw), math.sin(self.scene.car_yaw)
        x_car = world[:, 0] * cy + world[:, 1] * sy
        part[v, u] = np.where(x_car >= 0.0, PART_FRONT, PART_BACK)
        return part

    def close(self) -> None:
        self.scene.close()

    def __enter__(self) -> Twin:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def run_scene(
    sim: Mapping[str, Any], carpet: tuple[str, int] | None, distractors: int
) -> dict[str, Any]:
    """The ``sim`` config of one generated run's scene: its carpet (style, seed), which with
    ``sim.randomize`` also seeds the run's scene draw, and its distractor count. Both are what
    :mod:`nser.generate` records in a run's meta (``carpet``, ``spec.distractors``), so a run's
    scene can be rebuilt from its meta (the goal a label job captures in it)."""
    s = dict(sim)
    s["distractors"] = int(distractors)
    if carpet is not None:
        s["carpet"] = {"style": str(carpet[0]), "seed": int(carpet[1])}
    return s


def _frame_seed(seed: int, *view: float) -> int:
    """A seed of the twin's seed and a view (pose to 0.1 mm / 1e-5 rad)."""
    q = [int(round(v * 1e4)) & 0xFFFFFFFF for v in view]
    return int(np.random.SeedSequence([abs(int(seed)), *q]).generate_state(1)[0])


def _downsample_parts(part: np.ndarray, ss: int) -> np.ndarray:
    """Majority vote per ss×ss block: car if ≥ half the samples are car; front if front ≥ back."""
    h, w = part.shape[0] // ss, part.shape[1] // ss
    blocks = part[: h * ss, : w * ss].reshape(h, ss, w, ss)
    front = (blocks == PART_FRONT).sum(axis=(1, 3))
    back = (blocks == PART_BACK).sum(axis=(1, 3))
    car = 2 * (front + back) >= ss * ss
    return np.where(car, np.where(front >= back, PART_FRONT, PART_BACK), 0).astype(np.uint8)
