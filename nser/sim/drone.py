"""Kinematic quadrotor driven by Anafi PCMD percentages (DESIGN §3).

Roll/pitch percentages set a body-frame velocity target (100 % ↔ ``max_speed``) reached through a
first-order lag; yaw percentage sets a yaw rate (100 % ↔ ``max_yaw_rate_deg``, + = clockwise seen
from above); altitude is held. Integration runs at a fixed step on simulated time. Optional wind
gusts (an Ornstein–Uhlenbeck world-frame velocity) and process noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from nser.core.errors import ConfigError


@dataclass
class DroneParams:
    max_speed: float = 2.0  # m/s at 100 %
    max_yaw_rate_deg: float = 60.0  # deg/s at 100 %
    tau_velocity: float = 0.3  # s, first-order lag of body velocity
    tau_yaw: float = 0.15  # s, first-order lag of yaw rate
    dt: float = 1.0 / 60.0  # s, integration step
    altitude: float = 1.1  # m, take-off hover height, held
    wind_std: float = 0.0  # m/s, stationary std of the gust velocity
    wind_tau: float = 2.0  # s, gust correlation time
    noise_std: float = 0.0  # m/s per sqrt(s), process noise on velocity

    def __post_init__(self) -> None:
        for key in ("max_speed", "max_yaw_rate_deg", "dt", "altitude"):
            if not getattr(self, key) > 0:
                raise ConfigError(f"drone.{key}={getattr(self, key)!r} must be > 0.")
        for key in ("tau_velocity", "tau_yaw", "wind_std", "wind_tau", "noise_std"):
            if getattr(self, key) < 0:
                raise ConfigError(f"drone.{key}={getattr(self, key)!r} must be >= 0.")


@dataclass
class DroneState:
    x: float
    y: float
    z: float
    yaw: float  # rad, counter-clockwise from +x
    v_forward: float = 0.0  # body frame, m/s
    v_right: float = 0.0
    yaw_rate: float = 0.0  # rad/s, counter-clockwise
    t: float = 0.0  # simulated seconds
    wind: np.ndarray = field(default_factory=lambda: np.zeros(2))

    @property
    def position(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z])

    def pose(self) -> dict[str, float]:
        return {"x": self.x, "y": self.y, "z": self.z, "yaw": self.yaw}


class KinematicDrone:
    """Integrates :class:`DroneState` under a held PCMD command."""

    def __init__(self, params: DroneParams, state: DroneState, seed: int | None = None) -> None:
        self.p = params
        self.s = state
        self.rng = np.random.default_rng(seed)
        self.distance = 0.0  # metres flown (horizontal), for the paper's flight distance

    def targets(self, pcmd: np.ndarray) -> tuple[float, float, float]:
        """Body velocity targets (forward, right) in m/s and yaw-rate target (rad/s, CCW)."""
        roll, pitch, yaw = (float(c) for c in np.clip(np.asarray(pcmd, float), -100, 100))
        return (
            pitch / 100.0 * self.p.max_speed,
            roll / 100.0 * self.p.max_speed,
            -yaw / 100.0 * math.radians(self.p.max_yaw_rate_deg),
        )

    def step(self, pcmd: np.ndarray, duration: float) -> DroneState:
        """Hold ``pcmd`` = (roll, pitch, yaw) percentages for ``duration`` simulated seconds."""
        vf_t, vr_t, wz_t = self.targets(pcmd)
        n = max(1, int(round(duration / self.p.dt)))
        dt = duration / n
        s, p = self.s, self.p
        a_v = 1.0 if p.tau_velocity == 0 else 1.0 - math.exp(-dt / p.tau_velocity)
        a_w = 1.0 if p.tau_yaw == 0 else 1.0 - math.exp(-dt / p.tau_yaw)
        for _ in range(n):
            s.v_forward += a_v * (vf_t - s.v_forward)
            s.v_right += a_v * (vr_t - s.v_right)
            s.yaw_rate += a_w * (wz_t - s.yaw_rate)
            if p.noise_std > 0:
                nf, nr = self.rng.normal(0.0, p.noise_std * math.sqrt(dt), 2)
                s.v_forward += nf
                s.v_right += nr
            if p.wind_std > 0:
                k = math.exp(-dt / p.wind_tau)
                s.wind = k * s.wind + math.sqrt(1 - k * k) * p.wind_std * self.rng.normal(size=2)
            c, si = math.cos(s.yaw), math.sin(s.yaw)
            # forward = (cos, sin), right = (sin, -cos) in world xy
            vx = s.v_forward * c + s.v_right * si + s.wind[0]
            vy = s.v_forward * si - s.v_right * c + s.wind[1]
            s.x += vx * dt
            s.y += vy * dt
            self.distance += math.hypot(vx, vy) * dt
            s.yaw = math.atan2(math.sin(s.yaw + s.yaw_rate * dt), math.cos(s.yaw + s.yaw_rate * dt))
            s.t += dt
        s.z = p.altitude
        return s
