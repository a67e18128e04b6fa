"""Perception: frame → car mask, front/back parts and ordered keypoints.

``oracle`` reads the twin's exact ground truth; ``learned`` (YOLO11n-seg + mask splitter) works on
RGB frames. Both return :class:`~nser.perception.base.PerceptionResult`.
"""

from nser.perception.base import Observation, PerceptionResult

__all__ = ["Observation", "PerceptionResult"]
