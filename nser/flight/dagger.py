"""DAgger data collection: the student flies, the teacher labels (Ross et al., AISTATS 2011).

A student trained on the teacher's flights (even with DART noise, :mod:`nser.flight.disturbance`)
still meets states of its own making that no teacher flight passed through, and where its
regression is poor it can stall: its commands fade below the student rule's threshold far from
the goal. DAgger flies the *mixture* policy ``β·teacher + (1 − β)·student`` and records the
teacher's command on every frame, so the next student is trained on the states the current one
leads to, labelled by the teacher that would have got out of them.

The mixture is drawn per block of ``hold_steps`` control steps (a coin with probability ``β``
for the teacher): a per-frame coin would average the two into one policy the drone's ≈ 0.3 s
response filters, and the student's own drift would not show. The flight ends on the teacher's
rule (its own view of the error), so a stalled student does not end the flight: the teacher's
blocks take it on to the goal.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from nser.core.errors import ConfigError
from nser.flight.types import Controller, Decision, TerminationRule
from nser.perception.base import Observation


@dataclass(frozen=True)
class DaggerConfig:
    student: str | None = None  # student checkpoint (.ckpt) that flies; None: DAgger off
    beta: float = 0.3  # probability that a block is flown by the teacher
    hold_steps: int = 5  # control steps a block lasts (5 = 0.33 s at 15 Hz)

    @property
    def active(self) -> bool:
        return bool(self.student)

    @classmethod
    def from_config(cls, c: Mapping[str, Any] | None) -> DaggerConfig:
        if not c:
            return cls()
        beta, hold = c.get("beta", 0.3), c.get("hold_steps", 5)
        if isinstance(beta, bool) or not isinstance(beta, int | float) or not 0 <= beta <= 1:
            raise ConfigError(
                f"dagger.beta={beta!r} must be a number in [0, 1] (the probability that the "
                "teacher flies a block; 0 = the student flies all of it)."
            )
        if isinstance(hold, bool) or not (isinstance(hold, int) and hold >= 1):
            raise ConfigError(f"dagger.hold_steps={hold!r} must be an integer >= 1.")
        student = c.get("student")
        return cls(str(student) if student else None, float(beta), int(hold))


class DaggerPilot:
    """The β-mixture of ``teacher`` and ``student`` as a controller of the flight loop.

    Its decision is the teacher's (what is recorded as the label and what the teacher's rule
    judges); :meth:`sent` is the command the drone flies (the flight loop's ``disturbance``
    hook), the student's or the teacher's by block. Reproducible from ``seed``.
    """

    needs_rgb = True

    def __init__(
        self, teacher: Controller, student: Controller, cfg: DaggerConfig, seed: int
    ) -> None:
        self.teacher, self.student, self.cfg, self.seed = teacher, student, cfg, int(seed)
        self.termination: TerminationRule = teacher.termination
        self.reset()

    def reset(self) -> None:
        self.teacher.reset()
        self.student.reset()
        self.rng = np.random.default_rng(self.seed)
        self.step = 0
        self.teacher_block = True
        self._sent = np.zeros(3, np.int64)
        self.student_steps = 0

    def __call__(self, obs: Observation) -> Decision:
        d = self.teacher(obs)
        s = self.student(obs)
        if self.step % self.cfg.hold_steps == 0:
            self.teacher_block = bool(self.rng.random() < self.cfg.beta)
        self.step += 1
        if self.teacher_block:
            # a lost target: the teacher's decision is a hover; fly it
            self._sent = np.asarray(d.pcmd, np.int64)
        else:
            self._sent = np.asarray(s.pcmd, np.int64)
            self.student_steps += 1
        return d

    def sent(self, _pcmd: np.ndarray) -> np.ndarray:
        """The command flown for the frame just decided (the loop's ``disturbance`` hook)."""
        return self._sent
