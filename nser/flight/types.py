"""What every controller gives the flight loop, and what the loop asks of a controller.

One home for :class:`Decision` (a controller's output for one frame), the
:class:`TerminationRule` a controller flies under and the :class:`Controller` protocol, so the
teacher, the student and the loop depend on this module and not on each other.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from nser.ibvs.termination import Termination, TerminationConfig

if TYPE_CHECKING:
    from nser.ibvs.law import ControlStep
    from nser.perception.base import Observation


@dataclass
class Decision:
    """What a controller decided for one frame (logged by the loop).

    When ``valid`` is False the loop does not fly ``pcmd`` as a tracking command (the target is
    lost or the output is not finite); ``error``/``error_norm`` are None rather than a fake 0.
    """

    pcmd: np.ndarray  # int (3,) roll, pitch, yaw %
    v: np.ndarray  # law output (vx, vy, wz) or the student's de-normalised output
    keypoints: np.ndarray | None
    error: np.ndarray | None
    error_norm: float | None
    cond: float | None
    valid: bool
    reason: str = "ok"
    served: str | None = None  # the tracking window's path for this frame, where there is one

    @classmethod
    def from_step(
        cls, step: ControlStep, keypoints: np.ndarray | None, served: str | None = None
    ) -> Decision:
        """The decision of an IBVS law step on these keypoints (fields by name, never by order)."""
        return cls(
            served=served,
            pcmd=step.pcmd,
            v=step.v,
            keypoints=keypoints,
            error=step.error,
            error_norm=step.error_norm,
            cond=step.cond,
            valid=step.valid,
            reason=step.reason,
        )


@dataclass(frozen=True)
class TerminationRule:
    """How a controller's flights end: one of the paper's rules, judged on whose view.

    ``name`` is the rule of :class:`~nser.ibvs.termination.Termination` (``teacher``: the soft
    and hard image-error conditions; ``student``: small commands held). With ``own_view`` the
    rule judges the controller's own image error and its own sight of the target (the teacher
    perceives); without, the monitor's: the student has no perception, so in the twin the oracle
    monitor tells the error and whether the car is still in the frame.
    """

    name: str
    own_view: bool

    def start(self, cfg: TerminationConfig, width: int) -> Termination:
        """A fresh termination state for one flight (pixel thresholds scaled to ``width``)."""
        return Termination(cfg, self.name, width)

    def judged(
        self, d: Decision, error_px: float | None, seen: bool | None
    ) -> tuple[float | None, bool]:
        """The (error norm, target found) the rule judges this frame by; ``error_px`` is the
        measured error (the monitor's, else the controller's keypoints'), ``seen`` whether the
        monitor sees the target (None without a monitor: the decision's validity stands in)."""
        if self.own_view:
            return d.error_norm, d.valid
        return error_px, d.valid if seen is None else seen


TEACHER_TERMINATION = TerminationRule("teacher", own_view=True)
STUDENT_TERMINATION = TerminationRule("student", own_view=False)


class Controller(Protocol):
    """A frame → PCMD policy the flight loop can fly.

    ``termination`` is the rule that ends its flights (:class:`TerminationRule`); ``needs_rgb``
    says whether the backend must render colour for it.
    """

    termination: TerminationRule
    needs_rgb: bool

    def reset(self) -> None: ...

    def __call__(self, obs: Observation) -> Decision: ...
