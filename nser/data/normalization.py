"""Student label normalisation: PCMD integer percentages ↔ [−1, 1] (paper Table 1).

The student ends in tanh, so the teacher's commands are mapped affinely per axis from
``[lo, hi]`` onto ``[−1, 1]`` (values outside are clipped) and mapped back at inference.
Axes are ordered (roll, pitch, yaw) = the paper's (vx, vy, wz) (docs/design.md).

The bounds travel with a trained student (its checkpoint hyper-parameters), so a checkpoint
de-normalises by itself; a student must never be run with bounds other than its own.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from nser.core.errors import ConfigError, DataError

PCMD_LIMIT = 100  # Anafi PCMD values are integer percentages in [−100, 100]
AXES = ("roll", "pitch", "yaw")  # PCMD names, the order of every (3,) command vector
PAPER_AXES = ("vx", "vy", "wz")  # the same axes as the paper names them (Table 1)

# Paper Table 1: min/max of the teacher's commands over the NSER-IBVS evaluation runs.
PRESETS: dict[str, tuple[tuple[int, int, int], tuple[int, int, int]]] = {
    "sim": ((-24, -9, -27), (16, 9, 40)),
    "real": ((-30, -30, -40), (30, 30, 40)),
}


@dataclass(frozen=True)
class CommandBounds:
    """Per-axis (roll, pitch, yaw) bounds ``lo < hi`` of the label range, in PCMD percent."""

    lo: np.ndarray
    hi: np.ndarray

    def __post_init__(self) -> None:
        lo = np.asarray(self.lo, dtype=np.float64).reshape(-1).copy()
        hi = np.asarray(self.hi, dtype=np.float64).reshape(-1).copy()
        if lo.shape != (3,) or hi.shape != (3,):
            raise ConfigError(
                f"command bounds lo={self.lo!r}, hi={self.hi!r}: each must hold 3 values "
                f"({', '.join(AXES)})."
            )
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ConfigError(f"command bounds lo={lo.tolist()}, hi={hi.tolist()} must be finite.")
        if np.any(hi <= lo):
            bad = [AXES[i] for i in np.flatnonzero(hi <= lo)]
            raise ConfigError(
                f"command bounds lo={lo.tolist()}, hi={hi.tolist()}: hi must exceed lo on every "
                f"axis (not on {bad})."
            )
        if np.any(np.abs(lo) > PCMD_LIMIT) or np.any(np.abs(hi) > PCMD_LIMIT):
            raise ConfigError(
                f"command bounds lo={lo.tolist()}, hi={hi.tolist()} must lie in "
                f"[-{PCMD_LIMIT}, {PCMD_LIMIT}] (PCMD percent)."
            )
        lo.setflags(write=False)
        hi.setflags(write=False)
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    # --- constructors -------------------------------------------------------------------------
    @classmethod
    def preset(cls, name: str) -> CommandBounds:
        """Paper Table 1: ``sim`` (digital twin) or ``real`` (real-world flights)."""
        if name not in PRESETS:
            raise ConfigError(
                f"command bounds preset {name!r} is unknown; choose one of {sorted(PRESETS)} "
                "or 'computed' (min/max of the labels)."
            )
        lo, hi = PRESETS[name]
        return cls(np.array(lo), np.array(hi))

    @classmethod
    def from_commands(cls, cmds: ArrayLike, margin: float = 0.0) -> CommandBounds:
        """The computed table: per-axis min/max of integer commands (N, 3), widened by ``margin``.

        An axis where every label is equal (e.g. yaw always 0 in a short data set) would make
        the affine map divide by zero; it is widened to ``value ± 1`` instead.
        """
        c = np.asarray(cmds, dtype=np.float64)
        if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] == 0:
            raise DataError(
                f"cannot compute command bounds from an array of shape {c.shape}: expected "
                f"(N >= 1, 3) commands ({', '.join(AXES)})."
            )
        if not np.all(np.isfinite(c)):
            raise DataError("cannot compute command bounds: the commands hold NaN or inf values.")
        lo = np.floor(c.min(axis=0) - margin)
        hi = np.ceil(c.max(axis=0) + margin)
        flat = hi <= lo
        lo[flat] -= 1.0
        hi[flat] += 1.0
        return cls(np.clip(lo, -PCMD_LIMIT, PCMD_LIMIT), np.clip(hi, -PCMD_LIMIT, PCMD_LIMIT))

    @classmethod
    def from_dict(cls, d: Mapping) -> CommandBounds:
        """From ``{"lo": [roll, pitch, yaw], "hi": [...]}`` (the form stored in checkpoints)."""
        if not isinstance(d, Mapping) or "lo" not in d or "hi" not in d:
            raise ConfigError(
                f"command bounds {d!r} must be a mapping with keys 'lo' and 'hi' "
                f"(3 values each: {', '.join(AXES)}), or a preset name {sorted(PRESETS)}."
            )
        return cls(np.asarray(list(d["lo"])), np.asarray(list(d["hi"])))

    @classmethod
    def load(cls, path: str | os.PathLike) -> CommandBounds:
        path = Path(path)
        if not path.is_file():
            raise DataError(f"command bounds file {path} does not exist.")
        try:
            return cls.from_dict(json.loads(path.read_text()))
        except json.JSONDecodeError as e:
            raise DataError(f"command bounds file {path} is not valid JSON: {e}.") from e

    # --- serialisation ------------------------------------------------------------------------
    def to_dict(self) -> dict[str, list[float]]:
        """Plain lists (YAML/JSON/checkpoint-safe)."""
        return {"lo": [float(v) for v in self.lo], "hi": [float(v) for v in self.hi]}

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    def save(self, path: str | os.PathLike) -> Path:
        from nser.core.io import write_json

        return write_json(path, self.to_dict())

    def table(self) -> dict[str, tuple[float, float]]:
        """``{"vx": (min, max), ...}`` in the paper's names, for reports (Table 1 layout)."""
        return {
            n: (float(a), float(b)) for n, a, b in zip(PAPER_AXES, self.lo, self.hi, strict=True)
        }

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CommandBounds):
            return NotImplemented
        return bool(np.array_equal(self.lo, other.lo) and np.array_equal(self.hi, other.hi))

    def __hash__(self) -> int:
        return hash((tuple(self.lo), tuple(self.hi)))

    def __repr__(self) -> str:
        return f"CommandBounds(lo={self.lo.tolist()}, hi={self.hi.tolist()})"


def resolve_bounds(
    spec: CommandBounds | Mapping | str | None, commands: ArrayLike | None = None
) -> CommandBounds:
    """A CommandBounds from a config value: an instance, a lo/hi mapping, a preset name, or
    ``"computed"`` (min/max of ``commands``, which must then be given)."""
    if isinstance(spec, CommandBounds):
        return spec
    if spec is None:
        spec = "sim"
    if isinstance(spec, str):
        if spec == "computed":
            if commands is None:
                raise ConfigError("bounds='computed' needs the label commands to compute them.")
            return CommandBounds.from_commands(commands)
        return CommandBounds.preset(spec)
    return CommandBounds.from_dict(spec)


def normalize(cmds: ArrayLike, bounds: CommandBounds) -> np.ndarray:
    """PCMD commands (..., 3) → [−1, 1]: lo → −1, hi → +1, values outside clipped. A new array."""
    c = np.asarray(cmds, dtype=np.float64)
    y = 2.0 * (c - bounds.lo) / (bounds.hi - bounds.lo) - 1.0
    return np.clip(y, -1.0, 1.0)


def denormalize(y: ArrayLike, bounds: CommandBounds) -> np.ndarray:
    """[−1, 1] (..., 3) → PCMD percent as floats (inputs outside [−1, 1] are clipped first)."""
    y = np.clip(np.asarray(y, dtype=np.float64), -1.0, 1.0)
    return bounds.lo + (y + 1.0) * 0.5 * (bounds.hi - bounds.lo)


def round_pcmd(x: ArrayLike) -> np.ndarray:
    """Symmetric rounding (half away from zero) and clamping to the PCMD range, as ints."""
    x = np.asarray(x, dtype=np.float64)
    r = np.sign(x) * np.floor(np.abs(x) + 0.5)
    return np.clip(r, -PCMD_LIMIT, PCMD_LIMIT).astype(np.int64)


def to_pcmd(y: ArrayLike, bounds: CommandBounds) -> np.ndarray:
    """Network output in [−1, 1] (..., 3) → integer PCMD commands (roll, pitch, yaw)."""
    return round_pcmd(denormalize(y, bounds))
