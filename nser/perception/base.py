"""What every backend observes and what every perception returns."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass
class Observation:
    """One processed frame from a backend.

    ``rgb`` is present when the backend rendered or streamed it; ``part`` (exact part map) and
    ``pose`` (drone pose) only where ground truth or telemetry exists (the twin, a recording).
    """

    t: float
    rgb: np.ndarray | None = None
    part: np.ndarray | None = None
    pose: dict[str, float] | None = None
    extra: dict = field(default_factory=dict)


@dataclass
class PerceptionResult:
    """Keypoints (4, 2) ordered front-first clockwise, or None when the target is not found."""

    keypoints: np.ndarray | None
    part: np.ndarray | None = None  # 0/1/2 map the keypoints came from
    rule: str | None = None  # which ordering rule was used (nser.geometry.obb.OrderRule)
    confidence: float | None = None
    served: str | None = None  # how the car mask was found (nser.perception.window.SERVED_PATHS)

    @property
    def found(self) -> bool:
        return self.keypoints is not None


class Perception(Protocol):
    """Frame → keypoints. ``needs_rgb`` tells the backend whether to render colour."""

    needs_rgb: bool

    def reset(self) -> None: ...

    def __call__(self, obs: Observation) -> PerceptionResult: ...
