"""The pybullet part of the twin: the toy car and optional distractor objects.

Only non-planar objects live in pybullet (the room is ray-cast, see :mod:`nser.sim.room`). The
car is ``pybullet_data/racecar/racecar.urdf`` (a 1/10 RC car), scaled and placed so that its
footprint centre sits at the world origin with its front toward +x (docs/design.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as pb
import pybullet_data

from nser.core.errors import ConfigError
from nser.geometry.camera import Intrinsics

BACKGROUND_ID = -1


def _obj_bounds(path: str) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds of an OBJ's vertices (``v`` lines)."""
    pts = [
        [float(t) for t in line.split()[1:4]]
        for line in Path(path).read_text().splitlines()
        if line.startswith("v ")
    ]
    a = np.asarray(pts, float)
    return a.min(0), a.max(0)


def _free_spot(rng: np.random.Generator, carpet_size: tuple[float, float]) -> tuple[float, float]:
    """A distractor's place on the carpet, clear of the car and of the flight area round it
    (up to 50 draws; the last one stands if none is clear)."""
    for _try in range(50):
        x = rng.uniform(-carpet_size[0] / 2 + 0.2, carpet_size[0] / 2 - 0.2)
        y = rng.uniform(-carpet_size[1] / 2 + 0.2, carpet_size[1] / 2 - 0.2)
        if math.hypot(x, y) > 0.9:
            break
    return x, y


@dataclass(frozen=True)
class CarBody:
    """The car's body id and its footprint in the car frame (origin at the footprint centre)."""

    uid: int
    half_length: float
    half_width: float
    height: float


def gl_view_matrix(cam_pos: np.ndarray, R_wc: np.ndarray) -> list[float]:  # noqa: N803
    """pybullet view matrix of an OpenCV-convention camera (x right, y down, z forward)."""
    fwd, down = R_wc[:, 2], R_wc[:, 1]
    return pb.computeViewMatrix(list(cam_pos), list(np.asarray(cam_pos) + fwd), list(-down))


def gl_projection_matrix(intr: Intrinsics, near: float, far: float) -> list[float]:
    """pybullet's ``fov`` is vertical: f = (H/2) / tan(vfov/2).

    A principal point off the image centre (a calibrated camera) needs the general OpenGL
    frustum of K instead: NDC x = 2(f·X/Z + cx)/W − 1, y = 1 − 2(f·Y/Z + cy)/H.
    """
    if intr.centred:
        return pb.computeProjectionMatrixFOV(intr.vfov_deg, intr.width / intr.height, near, far)
    w, h = float(intr.width), float(intr.height)
    P = np.array(  # noqa: N806
        [
            [2 * intr.f / w, 0.0, 1 - 2 * intr.cx / w, 0.0],
            [0.0, 2 * intr.f / h, 2 * intr.cy / h - 1, 0.0],
            [0.0, 0.0, -(far + near) / (far - near), -2 * far * near / (far - near)],
            [0.0, 0.0, -1.0, 0.0],
        ]
    )
    return P.T.reshape(-1).tolist()  # column-major, like pybullet's own matrices


def linear_depth(zbuf: np.ndarray, near: float, far: float) -> np.ndarray:
    """Optical-axis depth from the GL z-buffer: z = far·near / (far − (far − near)·d)."""
    return (far * near / (far - (far - near) * zbuf)).astype(np.float32)


class Scene:
    """A pybullet DIRECT client holding the car and the distractors."""

    def __init__(
        self,
        car_urdf: str = "racecar/racecar.urdf",
        car_scale: float = 0.5,
        car_yaw_deg: float = 0.0,
        distractors: int = 0,
        distractor_seed: int = 0,
        carpet_size: tuple[float, float] = (5.0, 4.0),
        target_obj: str | Path | None = None,
    ) -> None:
        """``target_obj``: a car-frame OBJ from :func:`nser.sim.assets.prepare_target_mesh`
        (front +x, up +z, metres) used instead of the URDF."""
        if car_scale <= 0:
            raise ConfigError(f"sim.car.scale={car_scale!r} must be > 0.")
        self.client = pb.connect(pb.DIRECT)
        pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=self.client)
        try:
            if target_obj is not None:
                uid = self._load_mesh(str(target_obj))
            else:
                uid = self._load_urdf(car_urdf, car_scale)
            lo, hi = self._footprint(uid)
        except BaseException:
            self.close()
            raise
        centre = (lo + hi) / 2
        yaw = math.radians(car_yaw_deg)
        self.car_yaw = yaw
        c, s = math.cos(yaw), math.sin(yaw)
        base = np.array(
            [-(c * centre[0] - s * centre[1]), -(s * centre[0] + c * centre[1]), -lo[2]]
        )
        pb.resetBasePositionAndOrientation(
            uid, base.tolist(), pb.getQuaternionFromEuler([0, 0, yaw]), physicsClientId=self.client
        )
        self.car = CarBody(
            uid, float(hi[0] - lo[0]) / 2, float(hi[1] - lo[1]) / 2, float(hi[2] - lo[2])
        )
        self.distractor_ids: list[int] = []
        self._add_distractors(distractors, distractor_seed, carpet_size)

    def _load_urdf(self, car_urdf: str, car_scale: float) -> int:
        if (
            not Path(car_urdf).is_file()
            and not (Path(pybullet_data.getDataPath()) / car_urdf).is_file()
        ):
            raise ConfigError(
                f"sim.car.urdf={car_urdf!r} was found neither as a file nor in pybullet_data; "
                "give the path of a URDF file."
            )
        return pb.loadURDF(
            car_urdf,
            [0, 0, 0],
            globalScaling=car_scale,
            useFixedBase=True,
            physicsClientId=self.client,
        )

    def _load_mesh(self, obj: str) -> int:
        """A static body of the converted mesh: textured visual, box collision of its extents."""
        vis = pb.createVisualShape(pb.GEOM_MESH, fileName=obj, physicsClientId=self.client)
        if vis < 0:
            raise ConfigError(f"pybullet could not load the converted target mesh {obj}.")
        lo, hi = _obj_bounds(obj)
        col = pb.createCollisionShape(
            pb.GEOM_BOX,
            halfExtents=((hi - lo) / 2).tolist(),
            collisionFramePosition=((hi + lo) / 2).tolist(),
            physicsClientId=self.client,
        )
        return pb.createMultiBody(0, col, vis, [0, 0, 0], physicsClientId=self.client)

    def close(self) -> None:
        try:
            pb.disconnect(self.client)
        except pb.error:  # already closed
            pass

    def _footprint(self, uid: int) -> tuple[np.ndarray, np.ndarray]:
        """Visual extents of a body, measured by rendering it: depth unprojected to world points.

        The racecar's collision shapes do not cover its chassis mesh, so AABBs are no use.
        """
        intr = Intrinsics.from_hfov(200, 200, 20.0)
        pts = []
        for eye, up in (
            ((0, 0, 4.0), (1, 0, 0)),
            ((0, -4.0, 0.05), (0, 0, 1)),
            ((4.0, 0, 0.05), (0, 0, 1)),
        ):
            eye = np.asarray(eye, float)
            fwd = -eye / np.linalg.norm(eye)
            upv = np.asarray(up, float)
            right = np.cross(fwd, upv)
            right /= np.linalg.norm(right)
            down = np.cross(fwd, right)
            R = np.stack([right, down, fwd], axis=1)  # noqa: N806
            img = pb.getCameraImage(
                200,
                200,
                gl_view_matrix(eye, R),
                gl_projection_matrix(intr, 1.0, 8.0),
                renderer=pb.ER_TINY_RENDERER,
                physicsClientId=self.client,
            )
            seg = np.reshape(img[4], (200, 200))
            depth = linear_depth(np.reshape(img[3], (200, 200)), 1.0, 8.0)
            v, u = np.nonzero(seg == uid)
            if v.size == 0:
                continue
            cam = intr.unproject(np.stack([u + 0.5, v + 0.5], 1), depth[v, u])
            pts.append(cam @ R.T + eye)
        if not pts:
            raise ConfigError(
                "the car model renders no pixels; check sim.car.urdf and sim.car.scale."
            )
        allp = np.concatenate(pts)
        return allp.min(0), allp.max(0)

    def _add_distractors(self, n: int, seed: int, carpet_size: tuple[float, float]) -> None:
        rng = np.random.default_rng(seed + 101)
        for _ in range(int(n)):
            kind = rng.choice(["box", "cylinder", "sphere"])
            col = [*rng.uniform(0.1, 0.95, 3).tolist(), 1.0]
            if kind == "box":
                he = rng.uniform(0.04, 0.15, 3)
                vis = pb.createVisualShape(
                    pb.GEOM_BOX, halfExtents=he.tolist(), rgbaColor=col, physicsClientId=self.client
                )
                z = he[2]
            elif kind == "cylinder":
                r, h = rng.uniform(0.03, 0.1), rng.uniform(0.08, 0.4)
                vis = pb.createVisualShape(
                    pb.GEOM_CYLINDER, radius=r, length=h, rgbaColor=col, physicsClientId=self.client
                )
                z = h / 2
            else:
                r = rng.uniform(0.04, 0.12)
                vis = pb.createVisualShape(
                    pb.GEOM_SPHERE, radius=r, rgbaColor=col, physicsClientId=self.client
                )
                z = r
            x, y = _free_spot(rng, carpet_size)
            uid = pb.createMultiBody(
                0,
                -1,
                vis,
                [x, y, z],
                pb.getQuaternionFromEuler([0, 0, rng.uniform(0, 6.28)]),
                physicsClientId=self.client,
            )
            self.distractor_ids.append(uid)

    def add_mesh_distractors(
        self,
        meshes: list[tuple[str, float]],
        rng: np.random.Generator,
        carpet_size: tuple[float, float],
        tint: bool = False,
    ) -> None:
        """Place car-frame OBJ meshes (path, scale) on the floor, clear of the car (> 0.9 m).

        ``tint``: multiply each one's colours by a random colour (variety from one model).
        """
        for obj, scale in meshes:
            col = [*rng.uniform(0.35, 1.0, 3).tolist(), 1.0] if tint else [1.0, 1.0, 1.0, 1.0]
            vis = pb.createVisualShape(
                pb.GEOM_MESH,
                fileName=str(obj),
                meshScale=[float(scale)] * 3,
                rgbaColor=col,
                physicsClientId=self.client,
            )
            x, y = _free_spot(rng, carpet_size)
            uid = pb.createMultiBody(
                0,
                -1,
                vis,
                [x, y, 0.0],
                pb.getQuaternionFromEuler([0, 0, rng.uniform(0, 6.28)]),
                physicsClientId=self.client,
            )
            self.distractor_ids.append(uid)

    def render(
        self,
        intr: Intrinsics,
        cam_pos: np.ndarray,
        R_wc: np.ndarray,  # noqa: N803
        near: float,
        far: float,
        light: dict,
        renderer: int = pb.ER_TINY_RENDERER,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Image of the objects (TinyRenderer, or EGL): RGB (H, W, 3), linear depth, body ids."""
        img = pb.getCameraImage(
            intr.width,
            intr.height,
            gl_view_matrix(cam_pos, R_wc),
            gl_projection_matrix(intr, near, far),
            renderer=renderer,
            shadow=int(light.get("shadow", 0)),
            lightDirection=list(light.get("direction", (0.3, -0.4, 1.0))),
            lightColor=list(light.get("color", (1.0, 1.0, 1.0))),
            lightAmbientCoeff=float(light.get("ambient", 0.6)),
            lightDiffuseCoeff=float(light.get("diffuse", 0.35)),
            lightSpecularCoeff=float(light.get("specular", 0.05)),
            physicsClientId=self.client,
        )
        h, w = intr.height, intr.width
        rgb = np.reshape(np.asarray(img[2], np.uint8), (h, w, 4))[:, :, :3]
        depth = linear_depth(np.reshape(np.asarray(img[3], np.float32), (h, w)), near, far)
        seg = np.reshape(np.asarray(img[4], np.int32), (h, w))
        return rgb, depth, seg
