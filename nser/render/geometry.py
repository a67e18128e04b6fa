"""Pure geometry of the second renderer: Blender's camera from the project's pinhole camera,
world matrices of pybullet poses, the front/back part map from a depth pass, and the held-out
viewpoints (numpy only, no I/O)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from nser.geometry.camera import Intrinsics, world_to_camera
from nser.geometry.obb import PART_BACK, PART_FRONT

# OpenCV camera axes (x right, y down, z forward) → Blender's (x right, y up, looking down -z)
CV_TO_BLENDER = np.diag([1.0, -1.0, -1.0])


def blender_camera(
    intr: Intrinsics,
    cam_pos: np.ndarray,
    R_wc: np.ndarray,  # noqa: N803
) -> dict:
    """Blender camera of a pinhole camera: 4×4 world matrix, horizontal FOV and lens shift.

    Blender's horizontal sensor fit makes ``angle`` the horizontal FOV; its shift is in units of
    the larger image side, with +y up, so an off-centre principal point becomes a shift."""
    m = np.eye(4)
    m[:3, :3] = np.asarray(R_wc, float) @ CV_TO_BLENDER
    m[:3, 3] = np.asarray(cam_pos, float)
    side = float(max(intr.width, intr.height))
    return {
        "matrix": m.tolist(),
        "hfov_rad": 2.0 * math.atan(intr.width / (2.0 * intr.f)),
        "shift": [(intr.width / 2.0 - intr.cx) / side, (intr.cy - intr.height / 2.0) / side],
    }


def pose_matrix(pos: Sequence[float], quat_xyzw: Sequence[float]) -> np.ndarray:
    """4×4 transform of a position and a pybullet (x, y, z, w) quaternion."""
    x, y, z, w = (float(q) for q in quat_xyzw)
    n = math.sqrt(x * x + y * y + z * z + w * w) or 1.0
    x, y, z, w = x / n, y / n, z / n, w / n
    m = np.eye(4)
    m[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    m[:3, 3] = [float(p) for p in pos]
    return m


def part_map(
    mask: np.ndarray,
    depth: np.ndarray,
    intr: Intrinsics,
    cam_pos: np.ndarray,
    R_wc: np.ndarray,  # noqa: N803
    car_xy: tuple[float, float] = (0.0, 0.0),
    car_yaw: float = 0.0,
) -> np.ndarray:
    """Front/back labels (uint8: 0, 1 front, 2 back) of the car's pixels, as the twin defines
    them: each pixel's surface point (depth unprojected to the world) lies in front of the plane
    through the car's footprint centre across its heading, or behind it."""
    part = np.zeros(mask.shape, np.uint8)
    v, u = np.nonzero(mask)
    if v.size == 0:
        return part
    cam = intr.unproject(np.stack([u + 0.5, v + 0.5], 1), depth[v, u])
    world = cam @ np.asarray(R_wc, float).T + np.asarray(cam_pos, float)
    x_car = (world[:, 0] - car_xy[0]) * math.cos(car_yaw) + (world[:, 1] - car_xy[1]) * math.sin(
        car_yaw
    )
    part[v, u] = np.where(x_car >= 0.0, PART_FRONT, PART_BACK)
    return part


def project_points(
    points: np.ndarray,
    intr: Intrinsics,
    cam_pos: np.ndarray,
    R_wc: np.ndarray,  # noqa: N803
) -> np.ndarray:
    """Pixels (N, 2) of world points (N, 3); points behind the camera give NaN."""
    return intr.project(world_to_camera(points, cam_pos, R_wc))


def envelope_views(
    rng: np.random.Generator,
    n: int,
    paths: int,
    starts: Sequence[tuple[float, float, float]],
    goal: tuple[float, float, float],
    altitude: float,
    altitude_std: float = 0.0,
) -> list[tuple[float, float, float, float]]:
    """``n`` drone poses (x, y, z, yaw) on ``paths`` approach paths from jittered flight start
    poses round the car to the goal, facing it: the views a flight meets
    (:func:`nser.sim.trajectories.approach_waypoints`), spread evenly over the paths."""
    from nser.sim.trajectories import approach_waypoints

    if n < 1 or paths < 1:
        raise ValueError("envelope_views needs n >= 1 and paths >= 1")
    paths = min(paths, n)
    sizes = [n // paths + (1 if k < n % paths else 0) for k in range(paths)]
    out = []
    for size in sizes:
        for wp in approach_waypoints(rng, max(size, 2), starts, goal)[:size]:
            z = altitude + (float(rng.normal(0.0, altitude_std)) if altitude_std > 0 else 0.0)
            out.append((wp.x, wp.y, z, wp.yaw))
    return out
