"""Camera-frame IBVS velocities ↔ Anafi piloting (PCMD) integer percentages (DESIGN §3).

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

# The authors' scale constants: 2 m/s and 60°/s at 100 %; their yaw dead zone and rounding.
AUTHORS_MAX_SPEED = 2.0
AUTHORS_MAX_YAW_RATE_DEG = 60.0
AUTHORS_YAW_DEAD_ZONE = 8.0
AUTHORS_ROUNDING = "ceil"
# Our default: the 8 % dead zone and ceil dead-lock front starts / bias one side (DESIGN §5).
DEFAULT_YAW_DEAD_ZONE = 4.0
DEFAULT_ROUNDING = "symmetric"


@dataclass(frozen=True)
class CommandConfig:
    """Scales, rounding, yaw dead zone (|yaw %| below it → 0) and per-axis clamps (roll, pitch, yaw)."""

    max_speed: float = AUTHORS_MAX_SPEED
    max_yaw_rate_deg: float = AUTHORS_MAX_YAW_RATE_DEG
    yaw_dead_zone: float = DEFAULT_YAW_DEAD_ZONE
    rounding: str = DEFAULT_ROUNDING
    bounds: tuple[int, int, int] = (PCMD_LIMIT, PCMD_LIMIT, PCMD_LIMIT)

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
        b = tuple(self.bounds)
        if len(b) != 3 or not all(
            isinstance(x, (int, np.integer)) and not isinstance(x, bool) and 0 <= x <= PCMD_LIMIT
            for x in b
        ):
            raise ValueError(
                f"bounds={self.bounds!r}: must be 3 integers (roll, pitch, yaw) in [0, {PCMD_LIMIT}]"
            )
        object.__setattr__(self, "bounds", tuple(int(x) for x in b))

    @classmethod
    def authors(cls) -> CommandConfig:
        """The authors' settings: yaw dead zone 8 %, ``ceil`` rounding."""
        return cls(yaw_dead_zone=AUTHORS_YAW_DEAD_ZONE, rounding=AUTHORS_ROUNDING)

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

    The dead zone applies to the rounded yaw (the integer that would be sent).
    """
    cfg = cfg or CommandConfig()
    x = np.asarray(v, dtype=float).reshape(-1)
    if x.shape != (3,) or not np.all(np.isfinite(x)):
        return np.zeros(3, dtype=np.int64)
    with np.errstate(over="ignore", invalid="ignore"):
        pct = x * cfg.scale
    bounds = np.asarray(cfg.bounds, dtype=float)
    pct = np.clip(np.nan_to_num(pct, nan=0.0), -bounds, bounds)  # clamp first: no overflow
    cmd = _round(pct, cfg.rounding)
    if abs(cmd[2]) < cfg.yaw_dead_zone:
        cmd[2] = 0.0
    return np.clip(cmd, -bounds, bounds).astype(np.int64)


def pcmd_to_velocity(pcmd: ArrayLike, cfg: CommandConfig | None = None) -> np.ndarray:
    """Camera-frame (vx, vy, ωz) in m/s, m/s, rad/s that a PCMD [roll, pitch, yaw] stands for."""
    cfg = cfg or CommandConfig()
    p = np.asarray(pcmd, dtype=float).reshape(-1)
    if p.shape != (3,):
        raise ValueError(f"pcmd must be [roll, pitch, yaw], got shape {np.shape(pcmd)}")
    return p / cfg.scale
