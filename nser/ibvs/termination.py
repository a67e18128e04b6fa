"""The paper's termination rules, evaluated on processed frames (pure logic, no I/O).

- timeout: 75 s after tracking starts → land;
- soft (teacher): median of the last 5 error norms ≤ 80 px and the last 5 integer commands all 0,
  held 3 s;
- hard (teacher): median of the last 5 error norms ≤ 40 px, held 3 s;
- student: |each component of the last 5 commands| ≤ 1, held 3 s;
- lost: no target for ``lost_timeout_s`` (the hover never ends by itself otherwise).

Pixel thresholds are stated at 640 px width and scale with the image width. A frame without a
target breaks the teacher's windows (their timers restart), but the flight clock keeps running.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from nser.core.errors import check_choice
from nser.geometry.camera import pixel_scale

SUCCESS = ("hard", "soft", "student")
FAILURES = ("timeout", "lost", "error")
RULES = ("teacher", "student")


@dataclass(frozen=True)
class TerminationConfig:
    timeout_s: float = 75.0
    window: int = 5
    soft_px: float = 80.0
    hard_px: float = 40.0
    hold_s: float = 3.0
    student_cmd_abs: int = 1
    lost_timeout_s: float = 10.0


class Termination:
    """Feed it every processed frame; it returns a status string when the flight must end."""

    def __init__(self, cfg: TerminationConfig, rule: str, width: int) -> None:
        check_choice("flight.termination.rule", rule, RULES)
        self.cfg, self.rule = cfg, rule
        k = pixel_scale(width)
        self.soft_px, self.hard_px = cfg.soft_px * k, cfg.hard_px * k
        self.errors: deque[float | None] = deque(maxlen=cfg.window)
        self.cmds: deque[np.ndarray] = deque(maxlen=cfg.window)
        self.t0: float | None = None
        self._since: dict[str, float | None] = {"soft": None, "hard": None, "student": None}
        self._lost_since: float | None = None

    def _held(self, name: str, cond: bool, t: float) -> bool:
        if not cond:
            self._since[name] = None
            return False
        if self._since[name] is None:
            self._since[name] = t
        return t - self._since[name] >= self.cfg.hold_s - 1e-9

    def update(
        self, t: float, error_norm: float | None, pcmd: np.ndarray, found: bool = True
    ) -> str | None:
        if self.t0 is None:
            self.t0 = t
        self.errors.append(error_norm)
        self.cmds.append(np.asarray(pcmd, dtype=np.int64))
        full = len(self.errors) == self.cfg.window
        if self.rule == "teacher":
            ok = full and all(e is not None for e in self.errors)
            med = float(np.median([e for e in self.errors])) if ok else np.inf
            zero = full and all(not c.any() for c in self.cmds)
            if self._held("hard", ok and med <= self.hard_px, t):
                return "hard"
            if self._held("soft", ok and med <= self.soft_px and zero, t):
                return "soft"
        else:
            small = full and all(np.abs(c).max() <= self.cfg.student_cmd_abs for c in self.cmds)
            if self._held("student", small, t):
                return "student"
        if found:
            self._lost_since = None
        elif self._lost_since is None:
            self._lost_since = t
        if self._lost_since is not None and t - self._lost_since >= self.cfg.lost_timeout_s:
            return "lost"
        if t - self.t0 >= self.cfg.timeout_s:
            return "timeout"
        return None
