"""Camera-side appearance effects: sensor noise, blur, colour cast, radial lens distortion.

Used by ``sim=twin_shifted``, the twin's stand-in for the real domain (honestly a stand-in: an
appearance shift of the same room, not real data). Distortion warps the ground truth with the
same map (nearest neighbour), so frames and part maps keep agreeing.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import lru_cache
from typing import Any

import cv2
import numpy as np


@lru_cache(maxsize=8)
def _distortion_maps(w: int, h: int, k1: float) -> tuple[np.ndarray, np.ndarray]:
    """Remap grids of a barrel/pincushion distortion x_d = x·(1 + k1·r²) (r in half-widths)."""
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    cx, cy, s = (w - 1) / 2, (h - 1) / 2, w / 2
    x, y = (u - cx) / s, (v - cy) / s
    f = 1 + k1 * (x * x + y * y)
    return (x * f * s + cx).astype(np.float32), (y * f * s + cy).astype(np.float32)


def apply(
    rgb: np.ndarray, part: np.ndarray, cfg: Mapping[str, Any] | None, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Apply the configured effects to a frame and (geometry only) to its part map."""
    if not cfg:
        return rgb, part
    img = rgb.astype(np.float32)
    k1 = float(cfg.get("distortion_k1", 0.0))
    if k1:
        mx, my = _distortion_maps(img.shape[1], img.shape[0], k1)
        img = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        part = cv2.remap(
            part, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0
        )
    cast = cfg.get("color_cast")
    if cast:
        img *= np.asarray(cast, np.float32)[None, None]
    blur = float(cfg.get("blur_sigma", 0.0))
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    noise = float(cfg.get("noise_std", 0.0))
    if noise > 0:
        img += rng.normal(0.0, noise, img.shape).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8), part
