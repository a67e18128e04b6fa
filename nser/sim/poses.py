"""Start and goal poses (docs/design.md) and their seeded jitter. Values come from config
(``conf/sim/twin.yaml``: ``poses`` and ``goal``); this module only interprets them."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from nser.core.errors import ConfigError

POSE_NAMES = (
    "up_left",
    "up_right",
    "front_left",
    "front_right",
    "left",
    "right",
    "down_left",
    "down_right",
)


@dataclass(frozen=True)
class Pose2D:
    """A drone pose on the hover plane: position (m) and heading yaw (rad, CCW from +x)."""

    x: float
    y: float
    yaw: float

    @classmethod
    def from_cfg(cls, d: Mapping) -> Pose2D:
        return cls(float(d["x"]), float(d["y"]), math.radians(float(d["yaw_deg"])))

    def as_dict(self) -> dict[str, float]:
        return {"x": self.x, "y": self.y, "yaw_deg": math.degrees(self.yaw)}


def start_pose(name: str, poses: Mapping) -> Pose2D:
    """The named start pose; an unknown name is a clear error listing the known ones."""
    if name not in poses:
        raise ConfigError(f"start pose {name!r} is unknown; known poses: {', '.join(poses)}.")
    return Pose2D.from_cfg(poses[name])


def jitter(pose: Pose2D, rng: np.random.Generator, pos_std: float, yaw_std_deg: float) -> Pose2D:
    """A seeded perturbation of a start pose (runs of one pose differ by it)."""
    dx, dy = rng.normal(0.0, pos_std, 2) if pos_std > 0 else (0.0, 0.0)
    dyaw = math.radians(rng.normal(0.0, yaw_std_deg)) if yaw_std_deg > 0 else 0.0
    return Pose2D(pose.x + float(dx), pose.y + float(dy), pose.yaw + dyaw)


def run_seed(base_seed: int, pose_name: str, run_index: int) -> int:
    """A stable per-run seed (independent of the order runs are scheduled in)."""
    idx = POSE_NAMES.index(pose_name) if pose_name in POSE_NAMES else sum(map(ord, pose_name)) % 97
    return int(base_seed) * 1_000_003 + idx * 10_007 + int(run_index)
