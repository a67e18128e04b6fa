"""Backends the flight loop runs on. The twin is the reference backend (simulated time);
``olympe`` (a real Anafi or Parrot Sphinx) lives in :mod:`nser.flight.olympe_backend`.

A backend takes off and tilts the gimbal (:meth:`start`), yields processed frames
(:meth:`observe`), holds a PCMD command for a duration (:meth:`send`), lets time pass until the
next processed frame (:meth:`advance`) and lands (:meth:`land`, told the flight's status).
A backend may also have ``report(obs, decision, row, found)``, which the loop calls for every
processed frame (the real backend's safety supervisor watches the target and records there).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from nser.geometry.camera import Intrinsics
from nser.perception.base import Observation
from nser.sim.drone import DroneParams, DroneState, KinematicDrone
from nser.sim.poses import Pose2D, jitter, start_pose
from nser.sim.twin import Frame, Twin


class Backend(Protocol):
    intr: Intrinsics
    clock: str  # "sim" or "wall"

    def start(self, pose: str, seed: int, gimbal_deg: float) -> None: ...

    def observe(self, rgb: bool) -> Observation: ...

    def send(self, pcmd: np.ndarray, duration: float) -> None: ...

    def advance(self, dt: float) -> None: ...

    def land(self, status: str | None = None) -> None: ...

    def state(self) -> dict[str, float]: ...

    def close(self) -> None: ...


class TwinBackend:
    """The drone in the digital twin: a kinematic Anafi under PCMD commands, on simulated time."""

    clock = "sim"

    def __init__(
        self,
        sim: Mapping[str, Any],
        camera: Mapping[str, Any],
        drone: Mapping[str, Any],
        twin: Twin | None = None,
    ) -> None:
        self.sim_cfg = sim
        self.twin = twin or Twin(sim, camera)
        self.intr = self.twin.intr
        self.params = DroneParams(**dict(drone))
        self.drone: KinematicDrone | None = None
        self._cmd = np.zeros(3, dtype=np.int64)
        self._cmd_left = 0.0
        self.start_pose: Pose2D | None = None
        self.frame: Frame | None = None
        self.landed = False

    def start(self, pose: str, seed: int, gimbal_deg: float) -> None:
        """Hover at the (jittered) start pose with the gimbal tilted; tracking starts now."""
        if pose == "goal":
            p = Pose2D.from_cfg(self.sim_cfg["goal"])
        else:
            j = self.sim_cfg.get("jitter", {})
            p = jitter(
                start_pose(pose, self.sim_cfg["poses"]),
                np.random.default_rng(seed),
                float(j.get("pos_std", 0.0)),
                float(j.get("yaw_std_deg", 0.0)),
            )
        self.start_pose = p
        self.twin.set_gimbal(gimbal_deg)
        self.drone = KinematicDrone(
            self.params, DroneState(p.x, p.y, self.params.altitude, p.yaw), seed=seed
        )
        self._cmd[:] = 0
        self._cmd_left = 0.0
        self.landed = False

    def observe(self, rgb: bool) -> Observation:
        s = self.drone.s
        self.frame = self.twin.render(s.x, s.y, s.z, s.yaw, rgb=rgb)
        return Observation(t=s.t, rgb=self.frame.rgb, part=self.frame.part, pose=self.state())

    def send(self, pcmd: np.ndarray, duration: float) -> None:
        self._cmd = np.clip(np.asarray(pcmd, dtype=np.int64), -100, 100)
        self._cmd_left = float(duration)

    def advance(self, dt: float) -> None:
        """Let ``dt`` seconds pass; a command expires after its duration (then the drone hovers)."""
        held = min(dt, self._cmd_left)
        if held > 1e-9:
            self.drone.step(self._cmd, held)
        if dt - held > 1e-9:
            self.drone.step(np.zeros(3), dt - held)
        self._cmd_left = max(0.0, self._cmd_left - dt)

    def land(self, status: str | None = None) -> None:
        self._cmd[:] = 0
        self._cmd_left = 0.0
        self.landed = True

    def state(self) -> dict[str, float]:
        s = self.drone.s
        return {"x": s.x, "y": s.y, "z": s.z, "yaw": s.yaw, "distance": self.drone.distance}

    def goal_distance(self) -> tuple[float, float]:
        """Ground-truth distance (m) and yaw error (deg) to the goal pose."""
        g = Pose2D.from_cfg(self.sim_cfg["goal"])
        s = self.drone.s
        return math.hypot(s.x - g.x, s.y - g.y), math.degrees(
            math.atan2(math.sin(s.yaw - g.yaw), math.cos(s.yaw - g.yaw))
        )

    def close(self) -> None:
        self.twin.close()
