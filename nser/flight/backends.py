"""Backends the flight loop runs on. The twin is the reference backend (simulated time);
``olympe`` (a real Anafi or Parrot Sphinx) lives in :mod:`nser.flight.olympe_backend`.

A backend takes off and tilts the gimbal (:meth:`start`), yields processed frames
(:meth:`observe`), holds a PCMD command for a duration (:meth:`send`), lets time pass until the
next processed frame (:meth:`advance`) and lands (:meth:`land`, told the flight's status).
A simulated-time backend's ``send`` also takes ``delay`` (s): the command acts that much later,
the previous one acting meanwhile (the twin's command latency, :mod:`nser.flight.latency`).
The loop calls ``report(obs, decision, row, found)`` for every processed frame (the real
backend's safety supervisor watches the target and records there; the twin ignores it), and
logs ``dynamics`` (the drone response drawn for the run; empty on a real drone).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from nser.geometry.camera import Intrinsics
from nser.perception.base import Observation
from nser.sim.twin import Twin
from nser.sim.twin_drone import TwinDrone


class Backend(Protocol):
    intr: Intrinsics
    clock: str  # "sim" or "wall"
    dynamics: dict[str, Any]

    def start(self, pose: str, seed: int, gimbal_deg: float) -> None: ...

    def observe(self, rgb: bool) -> Observation: ...

    def send(self, pcmd: np.ndarray, duration: float) -> None: ...

    def advance(self, dt: float) -> None: ...

    def land(self, status: str | None = None) -> None: ...

    def report(
        self, obs: Observation, decision: Any, row: Mapping[str, Any], found: bool
    ) -> None: ...

    def state(self) -> dict[str, float]: ...

    def close(self) -> None: ...


EPS = 1e-9  # s: shorter spans of simulated time are not integrated


class TwinBackend(TwinDrone):
    """The drone in the digital twin: a kinematic Anafi under PCMD commands, on simulated time.

    Its pose, drawn response and goal distance are the twin's (:class:`~nser.sim.twin_drone.
    TwinDrone`): each run draws its drone from ``drone.randomize`` (what was drawn is in
    :attr:`dynamics`). A command sent with a delay waits in a queue, in order, while the command
    before it acts (or the drone hovers once that one expired).
    """

    clock = "sim"

    def __init__(
        self,
        sim: Mapping[str, Any],
        camera: Mapping[str, Any],
        drone: Mapping[str, Any],
        twin: Twin | None = None,
    ) -> None:
        super().__init__(sim, camera, drone, twin)
        self._cmd = np.zeros(3, dtype=np.int64)
        self._cmd_left = 0.0
        # commands on their way: [time left before it acts (s), pcmd, duration (s)], in order
        self._pending: deque[list] = deque()
        self.landed = False

    def start(self, pose: str, seed: int, gimbal_deg: float) -> None:
        """Hover at the (jittered) start pose with the gimbal tilted; tracking starts now."""
        p = self.pose_of(pose, np.random.default_rng(seed))
        self.twin.set_gimbal(gimbal_deg)
        self.place(p, seed)
        self._cmd[:] = 0
        self._cmd_left = 0.0
        self._pending.clear()
        self.landed = False

    def observe(self, rgb: bool) -> Observation:
        frame = self.render(rgb)
        # the car's nose heading as the twin placed it (a told splitter's heading, where the
        # flight was given none: on a real drone, goal.heading_deg)
        extra = {"car_heading": float(frame.car["yaw"])} if "yaw" in frame.car else {}
        return Observation(
            t=self.drone.s.t, rgb=frame.rgb, part=frame.part, pose=self.state(), extra=extra
        )

    def send(self, pcmd: np.ndarray, duration: float, delay: float = 0.0) -> None:
        """Hold ``pcmd`` for ``duration`` s from ``delay`` s of simulated time on (never before
        a command sent earlier: the link keeps the order)."""
        cmd = np.clip(np.asarray(pcmd, dtype=np.int64), -100, 100)
        wait = max(float(delay), self._pending[-1][0] if self._pending else 0.0)
        if wait > EPS:
            self._pending.append([wait, cmd, float(duration)])
        else:
            self._cmd, self._cmd_left = cmd, float(duration)

    def advance(self, dt: float) -> None:
        """Let ``dt`` seconds pass; a command expires after its duration (then the drone hovers);
        a pending command takes over when its delay has passed."""
        left = float(dt)
        while left > EPS:
            span = min(left, self._pending[0][0]) if self._pending else left
            held = min(span, self._cmd_left)
            if held > EPS:
                self.drone.step(self._cmd, held)
            if span - held > EPS:
                self.drone.step(np.zeros(3), span - held)
            self._cmd_left = max(0.0, self._cmd_left - span)
            left -= span
            for item in self._pending:
                item[0] -= span
            while self._pending and self._pending[0][0] <= EPS:
                _, self._cmd, self._cmd_left = self._pending.popleft()

    def land(self, status: str | None = None) -> None:
        self._cmd[:] = 0
        self._cmd_left = 0.0
        self._pending.clear()
        self.landed = True

    def report(self, obs: Observation, decision: Any, row: Mapping[str, Any], found: bool) -> None:
        """Nothing to watch: the twin's flight ends by its termination rule alone."""

    def state(self) -> dict[str, float]:
        s = self.drone.s
        return {"x": s.x, "y": s.y, "z": s.z, "yaw": s.yaw, "distance": self.drone.distance}
