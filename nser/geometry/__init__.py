"""Pure-numpy geometry: camera model, oriented boxes, keypoint order, IoU, ground-plane depth."""

from nser.geometry.camera import (
    REF_HEIGHT,
    REF_WIDTH,
    Intrinsics,
    camera_rotation,
    pixel_scale,
)

__all__ = ["REF_HEIGHT", "REF_WIDTH", "Intrinsics", "camera_rotation", "pixel_scale"]
