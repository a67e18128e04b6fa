"""Command latency of twin flights: the command of a frame acts late, in simulated time.

On a real drone a command reaches the motors after the controller's processing time plus the
link's delay, and the previous command keeps acting meanwhile. In the twin, simulated time does
not advance while the controller thinks, so a slow controller would look perfect there;
``flight.latency`` puts the delay back:

- ``none``: the command acts at once (the twin's classic behaviour);
- ``measured``: after the wall-clock time the controller took for that frame (the loop measures
  it per frame); wall-clock based, so these flights are not reproducible to the byte;
- ``fixed``: after ``ms`` milliseconds, or, with ``ms_range: [lo, hi]``, after a delay drawn once
  per run from the run's seed (domain randomisation); reproducible.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from nser.core.errors import ConfigError, check_choice

MODES = ("none", "measured", "fixed")
LATENCY_STREAM = 0x1A7  # the seed stream of the per-run latency draw


def _ms(key: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not math.isfinite(v) or v < 0:
        raise ConfigError(f"{key}={value!r} must be a finite number of milliseconds >= 0.")
    return v


@dataclass(frozen=True)
class LatencyConfig:
    mode: str = "none"
    ms: float = 0.0
    ms_range: tuple[float, float] | None = None

    @classmethod
    def from_config(cls, c: Mapping[str, Any] | None) -> LatencyConfig:
        """``flight.latency`` validated; a bad value is a ConfigError naming its key."""
        if not c:
            return cls()
        mode = str(c.get("mode", "none"))
        check_choice("flight.latency.mode", mode, MODES)
        ms = _ms("flight.latency.ms", c.get("ms", 0.0) or 0.0)
        rng = c.get("ms_range")
        if rng is not None:
            if isinstance(rng, str | bytes) or not hasattr(rng, "__len__") or len(rng) != 2:
                raise ConfigError(
                    f"flight.latency.ms_range={rng!r} must be [lo, hi] in milliseconds (or null)."
                )
            lo, hi = (_ms("flight.latency.ms_range", v) for v in rng)
            if lo > hi:
                raise ConfigError(
                    f"flight.latency.ms_range={list(rng)} has lo > hi; write it as [lo, hi]."
                )
            rng = (lo, hi)
        if ms > 0 and rng is not None:
            raise ConfigError(
                f"flight.latency.ms={ms:g} and flight.latency.ms_range={list(rng)} are both given; "
                "keep one (ms: one delay for every run; ms_range: a delay drawn per run)."
            )
        if mode != "fixed" and (ms > 0 or rng is not None):
            given = f"ms={ms:g}" if rng is None else f"ms_range={list(rng)}"
            raise ConfigError(
                f"flight.latency.{given} is given but flight.latency.mode={mode} does not use it; "
                "add flight.latency.mode=fixed, or drop it (flight.latency.ms_range=null)."
            )
        return cls(mode, ms, rng)

    def run_ms(self, seed: int) -> float | None:
        """The fixed delay of one run in ms (drawn from ``ms_range`` with the run's seed), or
        None where the delay is measured per frame or there is none."""
        if self.mode != "fixed":
            return None
        if self.ms_range is None:
            return self.ms
        lo, hi = self.ms_range
        return float(np.random.default_rng([int(seed) % 2**63, LATENCY_STREAM]).uniform(lo, hi))

    def delay_s(self, run_ms: float | None, controller_s: float) -> float:
        """The delay (s) of one frame's command: the run's fixed delay or the measured time."""
        if self.mode == "measured":
            return float(controller_s)
        return 0.0 if run_ms is None else run_ms / 1000.0


LATENCY_KEYS = ("ctrl_ms_median", "ctrl_ms_p95", "delay_ms_mean")


def latency_summary(rows: Any) -> dict[str, float]:
    """The controller's latency in the loop over the frames of ``rows`` (a flight log, or the
    logs of a suite concatenated): median and 95th percentile of the per-frame wall-clock
    ``ctrl_ms``, and the mean delay the commands got (``delay_ms``); NaN where the log has no
    such column (flights logged before latency was recorded)."""
    out: dict[str, Any] = {"frames": int(len(rows["ctrl_ms"])) if "ctrl_ms" in rows else 0}
    for key, col, stat in (
        ("ctrl_ms_median", "ctrl_ms", np.median),
        ("ctrl_ms_p95", "ctrl_ms", lambda v: np.percentile(v, 95)),
        ("delay_ms_mean", "delay_ms", np.mean),
    ):
        v = np.asarray(rows[col], float) if col in rows else np.zeros(0)
        v = v[np.isfinite(v)]
        out[key] = float(stat(v)) if v.size else math.nan
    return out


def suite_latency(logs: Mapping[str, Sequence[Any]]) -> dict[str, Any]:
    """:func:`latency_summary` over all frames of an evaluation and per pose (``logs``: pose →
    its flights' logs, DataFrames). Wall-clock figures: kept out of ``metrics.json``, which is
    a function of config and seed."""
    import pandas as pd

    def pooled(dfs: Sequence[Any]) -> dict[str, Any]:
        cols = [df[[c for c in ("ctrl_ms", "delay_ms") if c in df]] for df in dfs]
        return latency_summary(pd.concat(cols, ignore_index=True) if cols else pd.DataFrame())

    return {
        "clock": "wall (ctrl_ms: the controller's time per frame, measured; not reproducible)",
        "all": pooled([df for dfs in logs.values() for df in dfs]),
        "poses": {pose: pooled(dfs) for pose, dfs in logs.items()},
    }
