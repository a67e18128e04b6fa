"""Controllers the flight loop can fly with: frame → PCMD.

- :class:`TeacherController` — NSER-IBVS: perception → ordered keypoints → IBVS law → PCMD.
- the student (frame → CNN → PCMD) lives in :mod:`nser.flight.student_controller`; both are
  built from config by :func:`nser.flight.session.build_controller`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from nser.core.errors import ConfigError
from nser.flight.types import TEACHER_TERMINATION, Decision
from nser.geometry.camera import Intrinsics
from nser.ibvs.commands import CommandConfig
from nser.ibvs.law import GainSchedule, IBVSController
from nser.perception import build_perception  # noqa: F401  (the teacher's perception factory)
from nser.perception.base import Observation, Perception, PerceptionResult


def command_config(c: Mapping[str, Any]) -> CommandConfig:
    try:
        return CommandConfig(
            max_speed=float(c["max_speed"]),
            max_yaw_rate_deg=float(c["max_yaw_rate_deg"]),
            yaw_dead_zone=float(c["yaw_dead_zone"]),
            rounding=str(c["rounding"]),
            bounds=None if c["bounds"] is None else tuple(int(b) for b in c["bounds"]),
            dead_zone_test=str(c.get("dead_zone_test", "rounded")),
            small_velocity=None
            if c.get("small_velocity") is None
            else tuple(float(x) for x in c["small_velocity"]),
        )
    except ValueError as exc:
        raise ConfigError(f"controller.commands: {exc}") from exc


class TeacherController:
    """NSER-IBVS (or the classical 6-DOF law) over a perception."""

    termination = TEACHER_TERMINATION

    def __init__(
        self,
        perception: Perception,
        intr: Intrinsics,
        goal: np.ndarray,
        cfg: Mapping[str, Any],
        altitude: float,
        gimbal_deg: float,
    ) -> None:
        self.perception = perception
        self.needs_rgb = perception.needs_rgb
        # keypoints and goals are measured in the camera's frames; a calibrated lens
        # (intr.lens) maps them to its ideal pinhole first, where the IBVS law holds
        self.intr = intr
        goal = intr.undistort(np.asarray(goal, float))
        ib = cfg["ibvs"]
        try:
            self.law = IBVSController(
                intr,
                np.asarray(goal, float),
                mode=str(ib["mode"]),
                depth_model=str(ib["depth_model"]),
                gains=GainSchedule(
                    tuple(ib["gains"]["far"]),
                    tuple(ib["gains"]["near"]),
                    float(ib["gains"]["switch_px"]),
                ),
                command_cfg=command_config(cfg["commands"]),
                z0=float(ib.get("z0", 1.0)),
                height=altitude,
                pitch_down=math.radians(gimbal_deg),
            )
        except ValueError as exc:
            raise ConfigError(f"controller.ibvs: {exc}") from exc
        self.last: PerceptionResult | None = None

    def reset(self) -> None:
        self.perception.reset()

    def __call__(self, obs: Observation) -> Decision:
        res = self.perception(obs)
        self.last = res
        step = self.law.compute(self.intr.undistort(res.keypoints))
        return Decision.from_step(step, res.keypoints)
