"""What every controller gives the flight loop, and what the loop asks of a controller.

One home for :class:`Decision` (a controller's output for one frame) and the
:class:`Controller` protocol, so the teacher, the student and the loop depend on this module
and not on each other.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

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

    @classmethod
    def from_step(cls, step: ControlStep, keypoints: np.ndarray | None) -> Decision:
        """The decision of an IBVS law step on these keypoints (fields by name, never by order)."""
        return cls(
            pcmd=step.pcmd,
            v=step.v,
            keypoints=keypoints,
            error=step.error,
            error_norm=step.error_norm,
            cond=step.cond,
            valid=step.valid,
            reason=step.reason,
        )


class Controller(Protocol):
    """A frame → PCMD policy the flight loop can fly.

    ``termination_rule`` names the paper's rule that ends its flights (``teacher``: the soft and
    hard image-error conditions; ``student``: small commands held); ``needs_rgb`` says whether
    the backend must render colour for it.
    """

    termination_rule: str
    needs_rgb: bool

    def reset(self) -> None: ...

    def __call__(self, obs: Observation) -> Decision: ...
