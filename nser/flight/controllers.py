"""Controllers the flight loop can fly with: frame → PCMD.

- :class:`TeacherController` — NSER-IBVS: perception → ordered keypoints → IBVS law → PCMD.
- the student (frame → CNN → PCMD) lives in :mod:`nser.flight.student_controller`; both are
  built from config by :func:`nser.flight.session.build_controller`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from nser.core.errors import ConfigError, check_choice
from nser.flight.types import TEACHER_TERMINATION, Decision
from nser.geometry.camera import Intrinsics
from nser.geometry.heading import KEYPOINT_ORDERS, front_heading, heading_shift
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
    """NSER-IBVS (or the classical 6-DOF law) over a perception.

    With ``controller.keypoint_order=heading`` the keypoints of each frame are put in the cyclic
    order whose front lies nearest ``heading`` (rad, on the ground, the frame of the
    observations' yaw): the car's front as the goal capture saw it. A frame without a yaw keeps
    the perception's order (counted in :attr:`unanchored`).
    """

    termination = TEACHER_TERMINATION

    def __init__(
        self,
        perception: Perception,
        intr: Intrinsics,
        goal: np.ndarray,
        cfg: Mapping[str, Any],
        altitude: float,
        gimbal_deg: float,
        heading: float | None = None,
    ) -> None:
        self.perception = perception
        self.needs_rgb = perception.needs_rgb
        if hasattr(perception, "set_gimbal"):  # the camera's tilt, for the car's size prior
            perception.set_gimbal(gimbal_deg)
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
        self.pitch_down = math.radians(gimbal_deg)
        self.order = str(cfg.get("keypoint_order", "perception"))
        check_choice("controller.keypoint_order", self.order, KEYPOINT_ORDERS)
        if self.order == "heading" and heading is None:
            raise ConfigError(
                "controller.keypoint_order=heading needs the car's heading: the twin captures "
                "it with the goal; a goal file must record it ('heading'), or give "
                "goal.heading_deg (the compass heading of the car's nose, as the drone's yaw "
                "reads it)."
            )
        self.heading = heading if self.order == "heading" else None
        self.reordered = self.unanchored = 0
        self.last: PerceptionResult | None = None

    def reset(self) -> None:
        self.perception.reset()

    def _anchor(self, res: PerceptionResult, obs: Observation) -> PerceptionResult:
        """``res`` with its keypoints in the order that keeps the car's heading."""
        yaw = float((obs.pose or {}).get("yaw", math.nan))
        k = None
        if math.isfinite(yaw):
            kp = self.intr.undistort(res.keypoints)
            k = heading_shift(kp, self.intr, yaw, self.pitch_down, self.heading)
        if k is None:
            self.unanchored += 1
            return res
        if k == 0:
            return res
        self.reordered += 1
        return replace(res, keypoints=np.roll(res.keypoints, -k, axis=0), rule="heading")

    def __call__(self, obs: Observation) -> Decision:
        res = self.perception(obs)
        if self.heading is not None and res.keypoints is not None:
            res = self._anchor(res, obs)
        self.last = res
        step = self.law.compute(self.intr.undistort(res.keypoints))
        return Decision.from_step(step, res.keypoints, res.served)


def goal_heading(goal: np.ndarray, intr: Intrinsics, yaw: float, gimbal_deg: float) -> float | None:
    """The car's front heading (rad) that goal keypoints seen at drone ``yaw`` give, or None."""
    if not math.isfinite(yaw):
        return None
    return front_heading(
        intr.undistort(np.asarray(goal, float)), intr, yaw, math.radians(gimbal_deg)
    )
