"""Perception: frame → car mask, front/back parts and ordered keypoints.

``oracle`` reads the twin's exact ground truth; ``learned`` (YOLO11n-seg + mask splitter) works on
RGB frames. Both return :class:`~nser.perception.base.PerceptionResult`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from nser.core.errors import check_choice
from nser.geometry.camera import Intrinsics
from nser.perception.base import Observation, Perception, PerceptionResult

__all__ = ["Observation", "Perception", "PerceptionResult", "build_perception"]


def build_perception(cfg: Mapping[str, Any], intr: Intrinsics) -> Perception:
    """The ``perception`` config's perception (heavy models are imported only when chosen)."""
    name = str(cfg["name"])
    check_choice("perception", name, ("oracle", "learned"))
    if name == "oracle":
        from nser.perception.oracle import OraclePerception

        return OraclePerception(intr.width, float(cfg.get("min_car_pixels", 60)))
    from nser.perception.learned import LearnedPerception

    return LearnedPerception.from_config(cfg, intr)
