"""Camera-frame IBVS velocities ↔ Anafi piloting (PCMD) integer percentages (docs/design.md).

roll = 100·vx/max_speed (+ = right), pitch = −100·vy/max_speed (+ = forward; camera y points
down, i.e. backwards for a gimbal pitched down), yaw = 100·ωz/max_yaw_rate (+ = clockwise seen
from above: the optical axis points down, so +ωz about it turns the drone clockwise). Gaz is 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

PCMD_LIMIT = 100  # PCMD values are percentages in [−100, 100]
ROUNDING_MODES = ("symmetric", "ceil")
DEAD_ZONE_TESTS = ("rounded", "unrounded")  # which yaw the dead zone looks at
# Unclamped commands (bounds=None) stay far inside int64: a guard against overflow, not a clamp
# (|v| would have to exceed 10⁷ m/s to reach it).
_UNCLAMPED_GUARD = 1e9

# The authors' conversion (their ``TargetTrackerIBVS.calculate_movement``): 2 m/s and 60°/s at
# 100 %; roll and pitch ceiled; the yaw dead zone (8 %) tested on the unrounded yaw, which is
# then ceiled; roll/pitch forced to ±1 (the command's own sign) when 0.002 ≤ |v| ≤ 0.005 m/s;
# no clamp (the drone's ±100 % range is enforced where the command is sent).
AUTHORS_MAX_SPEED = 2.0
AUTHORS_MAX_YAW_RATE_DEG = 60.0
AUTHORS_YAW_DEAD_ZONE = 8.0
AUTHORS_ROUNDING = "ceil"
AUTHORS_DEAD_ZONE_TEST = "unrounded"
AUTHORS_SMALL_VELOCITY = (0.002, 0.005)  # m/s
# Our default: the 8 % dead zone and ceil dead-lock front starts / bias one side in the clean twin.
DEFAULT_YAW_DEAD_ZONE = 4.0
DEFAULT_ROUNDING = "symmetric"


@dataclass(frozen=True)
class CommandConfig:
    """How (vx, vy, ωz) becomes integer PCMD percentages, one field a rule.

    ``yaw_dead_zone``: |yaw %| below it → 0, tested on the rounded (``dead_zone_test="rounded"``)
    or the unrounded yaw (the authors'); ``small_velocity`` = (lo, hi) m/s: roll/pitch become ±1
    when lo ≤ |v| ≤ hi (the authors'; ``None``: no such rule); ``bounds``: per-axis clamps
    (roll, pitch, yaw), ``None`` for none (the authors').
    """

    max_speed: float = AUTHORS_MAX_SPEED
    max_yaw_rate_deg: float = AUTHORS_MAX_YAW_RATE_DEG
    yaw_dead_zone: float = DEFAULT_YAW_DEAD_ZONE
    rounding: str = DEFAULT_ROUNDING
    bounds: tuple[int, int, int] | None = (PCMD_LIMIT, PCMD_LIMIT, PCMD_LIMIT)
    dead_zone_test: str = "rounded"
    small_velocity: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for name in ("max_speed", "max_yaw_rate_deg"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}={value!r}: must be a finite number > 0")
        dz = self.yaw_dead_zone
        if not (isinstance(dz, (int, float)) and math.isfinite(dz) and 0 <= dz <= PCMD_LIMIT):
            raise ValueError(f"yaw_dead_zone={dz!r}: must be a number in [0, {PCMD_LIMIT}] (%)")
        if self.rounding not in ROUNDING_MODES:
            raise ValueError(f"rounding={self.rounding!r}: must be one of {ROUNDING_MODES}")
        if self.dead_zone_test not in DEAD_ZONE_TESTS:
            raise ValueError(
                f"dead_zone_test={self.dead_zone_test!r}: must be one of {DEAD_ZONE_TESTS}"
            )
        if self.bounds is not None:
            b = tuple(self.bounds)
            if len(b) != 3 or not all(
                isinstance(x, (int, np.integer))
                and not isinstance(x, bool)
                and 0 <= x <= PCMD_LIMIT
                for x in b
            ):
                raise ValueError(
                    f"bounds={self.bounds!r}: must be 3 integers (roll, pitch, yaw) in "
                    f"[0, {PCMD_LIMIT}], or null for no clamp"
                )
            object.__setattr__(self, "bounds", tuple(int(x) for x in b))
        if self.small_velocity is not None:
            sv = tuple(self.small_velocity)
            if not (
                len(sv) == 2
                and all(isinstance(x, (int, float)) and math.isfinite(x) for x in sv)
                and 0 < sv[0] <= sv[1]
            ):
                raise ValueError(
                    f"small_velocity={self.small_velocity!r}: must be [lo, hi] m/s with "
                    "0 < lo <= hi, or null for no small-velocity rule"
                )
            object.__setattr__(self, "small_velocity", (float(sv[0]), float(sv[1])))

    @classmethod
    def authors(cls) -> CommandConfig:
        """The authors' conversion, rule for rule (see the module constants)."""
        return cls(
            max_speed=AUTHORS_MAX_SPEED,
            max_yaw_rate_deg=AUTHORS_MAX_YAW_RATE_DEG,
            yaw_dead_zone=AUTHORS_YAW_DEAD_ZONE,
            rounding=AUTHORS_ROUNDING,
            bounds=None,
            dead_zone_test=AUTHORS_DEAD_ZONE_TEST,
            small_velocity=AUTHORS_SMALL_VELOCITY,
        )

    @property
    def scale(self) -> np.ndarray:
        """Percent per unit of (vx, vy, ωz), signs included: v → PCMD before rounding."""
        return np.array(
            [
                PCMD_LIMIT / self.max_speed,
                -PCMD_LIMIT / self.max_speed,
                PCMD_LIMIT / math.radians(self.max_yaw_rate_deg),
            ]
        )


def _round(x: np.ndarray, mode: str) -> np.ndarray:
    if mode == "ceil":
        return np.ceil(x)
    return np.sign(x) * np.floor(np.abs(x) + 0.5)  # half away from zero


def to_pcmd(v: ArrayLike, cfg: CommandConfig | None = None) -> np.ndarray:
    """Integer PCMD (3,) [roll, pitch, yaw] of camera-frame (vx, vy, ωz); zeros if non-finite.

    Order: scale → clamp (if bounds) → round → yaw dead zone (on the rounded or the unrounded
    yaw) → small-velocity rule (roll/pitch ±1, the sign of the command) → clamp (if bounds).
    """
    cfg = cfg or CommandConfig()
    x = np.asarray(v, dtype=float).reshape(-1)
    if x.shape != (3,) or not np.all(np.isfinite(x)):
        return np.zeros(3, dtype=np.int64)
    with np.errstate(over="ignore", invalid="ignore"):
        pct = np.nan_to_num(x * cfg.scale, nan=0.0)
    if cfg.bounds is None:
        bounds = np.full(3, _UNCLAMPED_GUARD)
    else:
        bounds = np.asarray(cfg.bounds, dtype=float)
    pct = np.clip(pct, -bounds, bounds)  # clamp first: no overflow
    cmd = _round(pct, cfg.rounding)
    yaw = cmd[2] if cfg.dead_zone_test == "rounded" else pct[2]
    if abs(yaw) < cfg.yaw_dead_zone:
        cmd[2] = 0.0
    if cfg.small_velocity is not None:
        lo, hi = cfg.small_velocity
        for i in (0, 1):
            if lo <= abs(x[i]) <= hi:
                cmd[i] = np.sign(pct[i])  # roll: sign(vx); pitch: −sign(vy)
    return np.clip(cmd, -bounds, bounds).astype(np.int64)


def pcmd_to_velocity(pcmd: ArrayLike, cfg: CommandConfig | None = None) -> np.ndarray:
    """Camera-frame (vx, vy, ωz) in m/s, m/s, rad/s that a PCMD [roll, pitch, yaw] stands for."""
    cfg = cfg or CommandConfig()
    p = np.asarray(pcmd, dtype=float).reshape(-1)
    if p.shape != (3,):
        raise ValueError(f"pcmd must be [roll, pitch, yaw], got shape {np.shape(pcmd)}")
    return p / cfg.scale
