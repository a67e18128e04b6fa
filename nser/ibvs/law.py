"""IBVS control laws v = λ·L⁺·(s* − s) and the teacher's controller (features → PCMD).

``s`` is the 8-vector (u1, v1, …, u4, v4) of the current ordered keypoints, ``s*`` the goal's.
The reduced law (the paper's) solves for (vx, vy, ωz) only; the classical law solves the full
6-DOF screw and executes its (vx, vy, ωz) components, for comparison. λ is diagonal, applied
after the pseudo-inverse, and switches from "far" to "near" gains close to the goal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from nser.geometry.camera import Intrinsics, pixel_scale
from nser.ibvs.commands import CommandConfig, to_pcmd
from nser.ibvs.interaction import (
    DEFAULT_Z0,
    DEPTH_MODELS,
    full_interaction,
    point_depths,
    reduced_interaction,
)

# The authors' gains (vx, vy, ωz), and the error norm (px at 640 px width) below which the
# near gains apply.
FAR_GAINS = (0.75, 0.75, 0.345)
NEAR_GAINS = (0.5, 0.5, 0.1)
SWITCH_PX = 60.0

# Singular values below PINV_RCOND·σ_max are dropped: degenerate or collinear point sets then give
# a finite least-norm command instead of exploding along the unobservable direction.
PINV_RCOND = 1e-6
# cond(L) is reported capped here (a rank-deficient L has σ_min = 0): nothing returned is inf.
MAX_COND = 1e12

MODES = ("reduced", "classical")
# Columns of the 6-DOF screw (vx, vy, vz, ωx, ωy, ωz) that the drone executes.
EXECUTED = (0, 1, 5)


def _gain_triple(name: str, value: ArrayLike) -> tuple[float, float, float]:
    g = tuple(float(x) for x in np.asarray(value, dtype=float).reshape(-1))
    if len(g) != 3 or not all(math.isfinite(x) and x >= 0 for x in g):
        raise ValueError(f"{name}={value!r}: must be 3 finite gains >= 0 for (vx, vy, wz)")
    return g  # type: ignore[return-value]


@dataclass(frozen=True)
class GainSchedule:
    """λ for (vx, vy, ωz): ``near`` when ‖s* − s‖ < ``switch_px`` (stated at 640 px width)."""

    far: tuple[float, float, float] = FAR_GAINS
    near: tuple[float, float, float] = NEAR_GAINS
    switch_px: float = SWITCH_PX

    def __post_init__(self) -> None:
        object.__setattr__(self, "far", _gain_triple("far", self.far))
        object.__setattr__(self, "near", _gain_triple("near", self.near))
        if not (math.isfinite(self.switch_px) and self.switch_px >= 0):
            raise ValueError(f"switch_px={self.switch_px!r}: must be a finite number >= 0 (px)")

    def threshold(self, width: int) -> float:
        """The switch threshold in pixels at image ``width``."""
        return self.switch_px * pixel_scale(width)

    def select(self, error_norm: float, width: int) -> np.ndarray:
        """Gains (3,) for an error norm (px) at image ``width``."""
        return np.array(self.near if error_norm < self.threshold(width) else self.far)


def expand_gains(g3: ArrayLike) -> np.ndarray:
    """6-DOF gains from (λx, λy, λω): (λx, λy, λx, λω, λω, λω).

    λ is applied after L⁺, so the gains of the non-executed vz, ωx, ωy change nothing the drone
    does; they only scale the logged full screw (translation gain for vz, rotation gain for ωx, ωy).
    """
    gx, gy, gw = np.asarray(g3, dtype=float).reshape(3)
    return np.array([gx, gy, gx, gw, gw, gw])


@dataclass(frozen=True)
class IBVSOutput:
    """One law evaluation. ``v`` = (vx, vy, ωz) camera frame in m/s, m/s, rad/s."""

    v: np.ndarray
    error: np.ndarray  # s* − s (2N,), px
    error_norm: float  # ‖s* − s‖₂, px
    cond: float  # condition number of L, capped at MAX_COND
    gains: np.ndarray  # λ applied: (3,) reduced, (6,) classical
    v_full: np.ndarray | None = None  # classical only: the 6-DOF screw


def _features(points: ArrayLike, goal: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    g = np.asarray(goal, dtype=float).reshape(-1, 2)
    if p.shape != g.shape:
        raise ValueError(f"points {p.shape} and goal {g.shape} must have the same shape")
    return p, (g - p).reshape(-1)


def condition_number(L: np.ndarray) -> float:  # noqa: N803 - the paper's name
    """σ_max / σ_min of L, capped at :data:`MAX_COND` (never inf or NaN for a finite L)."""
    if not np.all(np.isfinite(L)):
        return MAX_COND
    s = np.linalg.svd(L, compute_uv=False)
    if s.size == 0 or s[0] <= 0:
        return MAX_COND
    return float(min(s[0] / max(s[-1], s[0] / MAX_COND), MAX_COND))


def _solve(L: np.ndarray, error: np.ndarray) -> np.ndarray:  # noqa: N803
    return np.linalg.pinv(L, rcond=PINV_RCOND) @ error


def reduced_ibvs(
    points: ArrayLike,
    goal: ArrayLike,
    intr: Intrinsics,
    *,
    depth_model: str = "constant",
    gains: GainSchedule | None = None,
    z0: float = DEFAULT_Z0,
    height: float | None = None,
    pitch_down: float | None = None,
) -> IBVSOutput:
    """The paper's law: (vx, vy, ωz) = λ·L⁺·(s* − s) with the 2N×3 reduced L."""
    gains = gains or GainSchedule()
    p, e = _features(points, goal)
    z = point_depths(p, intr, depth_model, z0=z0, height=height, pitch_down=pitch_down)
    L = reduced_interaction(p, intr, z)  # noqa: N806
    norm = float(np.linalg.norm(e))
    lam = gains.select(norm, intr.width)
    return IBVSOutput(lam * _solve(L, e), e, norm, condition_number(L), lam)


def classical_ibvs(
    points: ArrayLike,
    goal: ArrayLike,
    intr: Intrinsics,
    *,
    depth_model: str = "constant",
    gains: GainSchedule | None = None,
    z0: float = DEFAULT_Z0,
    height: float | None = None,
    pitch_down: float | None = None,
) -> IBVSOutput:
    """Classical law on the 2N×6 L; executes (vx, vy, ωz) = components [0, 1, 5] of λ6·L⁺·e."""
    gains = gains or GainSchedule()
    p, e = _features(points, goal)
    z = point_depths(p, intr, depth_model, z0=z0, height=height, pitch_down=pitch_down)
    L = full_interaction(p, intr, z)  # noqa: N806
    norm = float(np.linalg.norm(e))
    lam = expand_gains(gains.select(norm, intr.width))
    v6 = lam * _solve(L, e)
    return IBVSOutput(v6[list(EXECUTED)], e, norm, condition_number(L), lam, v_full=v6)


@dataclass(frozen=True)
class ControlStep:
    """One controller output. When ``valid`` is False the command is zero and ``error``,
    ``error_norm`` and ``cond`` are None (never a fake 0 px error that could end a flight)."""

    v: np.ndarray  # (vx, vy, ωz) from the law, camera frame
    pcmd: np.ndarray  # int (3,) [roll, pitch, yaw] %
    error: np.ndarray | None
    error_norm: float | None
    cond: float | None
    valid: bool
    reason: str = "ok"  # "ok" | "lost" (no points) | "non_finite"


def _zero_step(reason: str) -> ControlStep:
    return ControlStep(np.zeros(3), np.zeros(3, dtype=np.int64), None, None, None, False, reason)


@dataclass
class IBVSController:
    """Teacher controller: ordered keypoints → IBVS law → PCMD; never emits NaN or inf."""

    intr: Intrinsics
    goal: np.ndarray
    mode: str = "reduced"
    depth_model: str = "constant"
    gains: GainSchedule = field(default_factory=GainSchedule)
    command_cfg: CommandConfig = field(default_factory=CommandConfig)
    z0: float = DEFAULT_Z0
    height: float | None = None
    pitch_down: float | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode={self.mode!r}: must be one of {MODES}")
        if self.depth_model not in DEPTH_MODELS:
            raise ValueError(f"depth_model={self.depth_model!r}: must be one of {DEPTH_MODELS}")
        if self.depth_model == "ground_plane" and (self.height is None or self.pitch_down is None):
            raise ValueError(
                f"depth_model='ground_plane' needs height and pitch_down, got "
                f"height={self.height!r}, pitch_down={self.pitch_down!r}"
            )
        goal = np.asarray(self.goal, dtype=float)
        if goal.ndim != 2 or goal.shape[1] != 2 or len(goal) < 1 or not np.all(np.isfinite(goal)):
            raise ValueError(f"goal must be finite points (N, 2), got shape {goal.shape}")
        self.goal = goal.copy()
        self._law = reduced_ibvs if self.mode == "reduced" else classical_ibvs

    def compute(self, points: ArrayLike | None) -> ControlStep:
        """Command for the current ordered keypoints; ``None`` (target lost) → zero, invalid."""
        if points is None:
            return _zero_step("lost")
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        if p.shape != self.goal.shape:
            raise ValueError(f"points {p.shape} must match the goal's shape {self.goal.shape}")
        if not np.all(np.isfinite(p)):
            return _zero_step("non_finite")
        try:
            with np.errstate(all="ignore"):
                out = self._law(
                    p,
                    self.goal,
                    self.intr,
                    depth_model=self.depth_model,
                    gains=self.gains,
                    z0=self.z0,
                    height=self.height,
                    pitch_down=self.pitch_down,
                )
        except np.linalg.LinAlgError:
            return _zero_step("non_finite")
        finite = (
            np.all(np.isfinite(out.v))
            and np.all(np.isfinite(out.error))
            and math.isfinite(out.error_norm)
            and math.isfinite(out.cond)
        )
        if not finite:
            return _zero_step("non_finite")
        pcmd = to_pcmd(out.v, self.command_cfg)
        return ControlStep(out.v, pcmd, out.error, out.error_norm, out.cond, True)
