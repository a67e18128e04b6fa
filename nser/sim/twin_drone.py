"""The kinematic drone in the twin: where it starts, what its camera sees, how far it is from the
goal pose. One home for what the flight loop's twin backend (:class:`nser.flight.backends.
TwinBackend`) and the gymnasium environment (:class:`nser.sim.env.TwinEnv`) share; each adds its
own way of commanding the drone (a command queue with latency; one action per step).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from nser.sim.drone import DroneState, KinematicDrone, draw_dynamics, params_from_config
from nser.sim.poses import Pose2D, jitter, start_pose
from nser.sim.twin import Frame, Twin


class TwinDrone:
    """A drone in its own twin (one pybullet client); :meth:`place` it before rendering."""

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
        self.params = params_from_config(drone)
        self.goal = Pose2D.from_cfg(sim["goal"])
        self.drone: KinematicDrone | None = None
        self.dynamics: dict[str, Any] = {}  # what drone.randomize drew for this run
        self.start_pose: Pose2D | None = None
        self.frame: Frame | None = None

    def pose_of(self, name: str, rng: np.random.Generator, jittered: bool = True) -> Pose2D:
        """The start pose ``name`` (``goal``: the goal pose, never jittered), jittered by
        ``sim.jitter`` with draws from ``rng``."""
        if name == "goal":
            return self.goal
        p = start_pose(name, self.sim_cfg["poses"])
        if not jittered:
            return p
        j = self.sim_cfg.get("jitter", {})
        return jitter(p, rng, float(j.get("pos_std", 0.0)), float(j.get("yaw_std_deg", 0.0)))

    def place(self, pose: Pose2D, seed: int) -> None:
        """Hover at ``pose`` at the take-off altitude, the drone's response drawn for ``seed``
        (:func:`nser.sim.drone.draw_dynamics`; its noise and wind seeded by it too)."""
        params, self.dynamics = draw_dynamics(self.params, seed)
        self.drone = KinematicDrone(
            params, DroneState(pose.x, pose.y, params.altitude, pose.yaw), seed=seed
        )
        self.start_pose = pose

    def render(self, rgb: bool) -> Frame:
        """What the camera sees from the drone now (kept as :attr:`frame`)."""
        s = self.drone.s
        self.frame = self.twin.render(s.x, s.y, s.z, s.yaw, rgb=rgb)
        return self.frame

    def goal_distance(self) -> tuple[float, float]:
        """Ground-truth distance (m) and yaw error (deg) to the goal pose."""
        g, s = self.goal, self.drone.s
        return math.hypot(s.x - g.x, s.y - g.y), math.degrees(
            math.atan2(math.sin(s.yaw - g.yaw), math.cos(s.yaw - g.yaw))
        )

    def close(self) -> None:
        self.twin.close()
