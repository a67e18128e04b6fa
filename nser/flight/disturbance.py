"""Command disturbances for data collection (DART: Laskey et al., CoRL 2017).

A student trained only on the teacher's own trajectories sees few of the states its own small
errors lead to, and its errors compound in closed loop (covariate shift). Flying the teacher
with noise *added to the executed command* — while recording the teacher's clean command as
the label — puts the recorded frames around the teacher's path, where the student will fly.

The noise is piecewise constant (a fresh Gaussian draw every ``hold_steps`` control steps):
white noise at 15 Hz would be filtered out by the drone's ≈ 0.3 s response and barely move it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from nser.core.errors import ConfigError
from nser.data.normalization import PCMD_LIMIT


@dataclass(frozen=True)
class DisturbanceConfig:
    std: tuple[float, float, float] = (0.0, 0.0, 0.0)  # PCMD % per axis (roll, pitch, yaw)
    hold_steps: int = 5  # control steps each draw lasts (5 = 0.33 s at 15 Hz)

    @property
    def active(self) -> bool:
        return any(s > 0 for s in self.std)

    @classmethod
    def from_config(cls, c: Mapping[str, Any] | None) -> DisturbanceConfig:
        if not c:
            return cls()
        std = tuple(float(v) for v in c.get("std", (0, 0, 0)))
        hold = c.get("hold_steps", 5)
        if len(std) != 3 or any(not np.isfinite(s) or s < 0 for s in std):
            raise ConfigError(
                f"disturbance.std={list(std)} must be 3 numbers >= 0 (PCMD % for roll, pitch, yaw)."
            )
        if not (isinstance(hold, int) and hold >= 1):
            raise ConfigError(f"disturbance.hold_steps={hold!r} must be an integer >= 1.")
        return cls(std, hold)  # type: ignore[arg-type]


class CommandDisturbance:
    """``pcmd → pcmd + noise`` (integer, clamped to ±PCMD_LIMIT); reproducible from ``seed``."""

    def __init__(self, cfg: DisturbanceConfig, seed: int) -> None:
        self.cfg = cfg
        self.rng = np.random.default_rng(seed)
        self.step = 0
        self.noise = np.zeros(3)

    def __call__(self, pcmd: Sequence[int] | np.ndarray) -> np.ndarray:
        if self.step % self.cfg.hold_steps == 0:
            self.noise = self.rng.normal(0.0, self.cfg.std)
        self.step += 1
        sent = np.rint(np.asarray(pcmd, dtype=float) + self.noise)
        return np.clip(sent, -PCMD_LIMIT, PCMD_LIMIT).astype(np.int64)
