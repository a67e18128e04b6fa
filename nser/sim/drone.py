"""Kinematic quadrotor driven by Anafi PCMD percentages (docs/design.md).

Roll/pitch percentages set a body-frame velocity target (100 % ↔ ``max_speed``) reached through a
first-order lag; yaw percentage sets a yaw rate (100 % ↔ ``max_yaw_rate_deg``, + = clockwise seen
from above); altitude is held. Integration runs at a fixed step on simulated time. Optional wind
gusts (an Ornstein–Uhlenbeck world-frame velocity) and process noise.

``gain``/``yaw_gain`` scale the PCMD → velocity response (a real drone's response is not the
authors' scale constants exactly; the controllers keep their own model of the scale), and
``randomize`` lists per-run ranges for domain randomisation of the response: :func:`draw_dynamics`
draws them from the run's seed, so the controller meets a different drone every run.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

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
    gain: float = 1.0  # roll/pitch PCMD → velocity target, times max_speed
    yaw_gain: float = 1.0  # yaw PCMD → yaw-rate target, times max_yaw_rate_deg
    # per-run ranges {key: [lo, hi]} of RANDOMIZABLE keys, drawn uniformly by draw_dynamics
    randomize: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        for key in POSITIVE:
            check_value(f"drone.{key}", getattr(self, key), strict=True)
        for key in NON_NEGATIVE:
            check_value(f"drone.{key}", getattr(self, key), strict=False)
        self.randomize = parse_ranges(self.randomize)


POSITIVE = ("max_speed", "max_yaw_rate_deg", "dt", "altitude", "gain", "yaw_gain", "wind_tau")
NON_NEGATIVE = ("tau_velocity", "tau_yaw", "wind_std", "noise_std")
# what domain randomisation may vary: the response's lag and gain, and the wind gusts
RANDOMIZABLE = ("tau_velocity", "tau_yaw", "gain", "yaw_gain", "wind_std", "wind_tau")
# the seed stream of the per-run draws (the run's own stream, its start-pose jitter, is left as is)
DYNAMICS_STREAM = 0xD1


def check_value(key: str, value: Any, strict: bool) -> float:
    """``value`` as a finite float, > 0 (``strict``) or >= 0; else a ConfigError naming ``key``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not math.isfinite(v) or (v <= 0 if strict else v < 0):
        raise ConfigError(f"{key}={value!r} must be a finite number {'>' if strict else '>='} 0.")
    return v


def check_range(key: str, value: Any, strict: bool = False) -> tuple[float, float]:
    """``[lo, hi]`` with finite lo <= hi, both > 0 (``strict``) or >= 0; else a ConfigError."""
    if isinstance(value, str | bytes) or not hasattr(value, "__len__") or len(value) != 2:
        raise ConfigError(f"{key}={value!r} must be a range [lo, hi] of two numbers.")
    lo, hi = (check_value(key, v, strict) for v in value)
    if lo > hi:
        raise ConfigError(f"{key}={list(value)} has lo > hi; write it as [lo, hi] with lo <= hi.")
    return lo, hi


def parse_ranges(ranges: Mapping[str, Any] | None) -> dict[str, tuple[float, float]]:
    """Validated ``drone.randomize``: ``{key: (lo, hi)}`` for keys of :data:`RANDOMIZABLE`."""
    out: dict[str, tuple[float, float]] = {}
    for key, value in dict(ranges or {}).items():
        if key not in RANDOMIZABLE:
            raise ConfigError(
                f"drone.randomize.{key} cannot be randomised; choose among {', '.join(RANDOMIZABLE)}."
            )
        if value is not None:  # null switches one range off
            out[key] = check_range(f"drone.randomize.{key}", value, strict=key in POSITIVE)
    return out


def draw_dynamics(params: DroneParams, seed: int) -> tuple[DroneParams, dict[str, Any]]:
    """The drone of one run: each range of ``params.randomize`` drawn uniformly from the run's
    seed (its own stream, so the start-pose jitter is unchanged); returns the drawn parameters
    and the response they give (for the run's record)."""
    drawn: dict[str, float] = {}
    if params.randomize:
        rng = np.random.default_rng([int(seed) % 2**63, DYNAMICS_STREAM])
        # a fixed order (RANDOMIZABLE), so a draw does not depend on how the config lists them
        for key in RANDOMIZABLE:
            if key in params.randomize:
                lo, hi = params.randomize[key]
                drawn[key] = float(rng.uniform(lo, hi))
    p = replace(params, **drawn) if drawn else params
    record: dict[str, Any] = {k: float(getattr(p, k)) for k in RANDOMIZABLE}
    record["randomized"] = sorted(drawn)
    return p, record


def params_from_config(drone: Mapping[str, Any]) -> DroneParams:
    """:class:`DroneParams` from the ``drone`` config; an unknown key is a clear error."""
    known = {f.name for f in fields(DroneParams)}
    unknown = sorted(set(drone) - known)
    if unknown:
        raise ConfigError(
            f"drone: unknown key(s) {unknown}; known keys: {', '.join(sorted(known))}."
        )
    return DroneParams(**dict(drone))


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
        v, w = (
            self.p.gain * self.p.max_speed,
            self.p.yaw_gain * math.radians(self.p.max_yaw_rate_deg),
        )
        return pitch / 100.0 * v, roll / 100.0 * v, -yaw / 100.0 * w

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
