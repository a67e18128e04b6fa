"""Camera-side appearance effects, applied to each rendered frame (``sim.appearance``).

- fixed effects (``sim=twin_shifted``, the twin's stand-in for the real domain — honestly a
  stand-in: an appearance shift of the same room, not real data): sensor noise, blur, colour
  cast, a radial distortion the teacher does not know of (a known lens is
  ``camera.calibration``). Distortion warps the ground truth with the same map (nearest
  neighbour), so frames and part maps keep agreeing;
- randomised sensor effects per frame (``appearance.random``, ``sim=twin_random``): exposure,
  contrast and gamma, white balance, sensor noise, motion blur and JPEG quality, drawn with
  albumentations from the twin's seeded generator;
- the target's hue and brightness (:func:`recolor_target`), drawn once per twin.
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


def warp_labels(part: np.ndarray, cfg: Mapping[str, Any] | None) -> np.ndarray:
    """The part map under the configured distortion alone (frames rendered without colour)."""
    k1 = float((cfg or {}).get("distortion_k1", 0.0))
    if not k1:
        return part
    mx, my = _distortion_maps(part.shape[1], part.shape[0], k1)
    return cv2.remap(part, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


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


def recolor_target(
    rgb: np.ndarray, mask: np.ndarray, hue_shift_deg: float, brightness: float
) -> np.ndarray:
    """The target's pixels with their hue turned by ``hue_shift_deg`` and value scaled."""
    if not mask.any() or (hue_shift_deg == 0 and brightness == 1):
        return rgb
    px = rgb[mask].reshape(-1, 1, 3)
    hsv = cv2.cvtColor(px, cv2.COLOR_RGB2HSV).astype(np.float32)  # hue in 0..180
    hsv[..., 0] = (hsv[..., 0] + hue_shift_deg / 2.0) % 180.0
    hsv[..., 2] = np.clip(hsv[..., 2] * brightness, 0, 255)
    out = rgb.copy()
    out[mask] = cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2RGB).reshape(-1, 3)
    return out


def _pair(cfg: Mapping[str, Any], key: str, default: tuple[float, float]) -> tuple[float, float]:
    v = cfg.get(key, default)
    if isinstance(v, int | float):
        return (-float(v), float(v)) if key in ("brightness", "contrast") else (float(v), float(v))
    lo, hi = (float(x) for x in v)
    if lo > hi:
        from nser.core.errors import ConfigError

        raise ConfigError(f"sim.appearance.random.{key}={list(v)!r}: the low end exceeds the high.")
    return lo, hi


class SensorModel:
    """Per-frame randomised sensor effects (albumentations), seeded per twin.

    ``cfg`` (``sim.appearance.random``): ``brightness`` / ``contrast`` (± fraction),
    ``gamma`` ([lo, hi] in percent: exposure response), ``white_balance`` (± per-channel gain),
    ``noise_std`` ([lo, hi] grey levels), ``motion_blur`` ({p, limit}: kernel up to ``limit``
    px), ``jpeg_quality`` ([lo, hi]), each applied with its probability ``p_*`` (default 1).
    """

    def __init__(self, cfg: Mapping[str, Any], seed: int) -> None:
        import albumentations as A  # noqa: N812 - the library's usual name

        b, c = _pair(cfg, "brightness", (0.0, 0.0)), _pair(cfg, "contrast", (0.0, 0.0))
        g = _pair(cfg, "gamma", (100.0, 100.0))
        noise = _pair(cfg, "noise_std", (0.0, 0.0))
        blur = dict(cfg.get("motion_blur") or {})
        q = _pair(cfg, "jpeg_quality", (100.0, 100.0))
        self.wb = float(cfg.get("white_balance", 0.0))
        self.rng = np.random.default_rng(seed)
        steps = [
            A.RandomBrightnessContrast(brightness_limit=b, contrast_limit=c, p=1.0),
            A.RandomGamma(gamma_limit=(g[0], g[1]), p=1.0),
        ]
        if noise[1] > 0:
            steps.append(
                A.GaussNoise(
                    std_range=(noise[0] / 255.0, noise[1] / 255.0), per_channel=False, p=1.0
                )
            )
        limit = int(blur.get("limit", 0))
        if limit >= 3 and float(blur.get("p", 0.0)) > 0:
            steps.append(A.MotionBlur(blur_limit=(3, limit | 1), p=float(blur["p"])))
        if q[0] < 100:
            steps.append(A.ImageCompression(quality_range=(int(q[0]), int(q[1])), p=1.0))
        self.pipeline = A.Compose(steps, seed=int(seed))

    def __call__(self, rgb: np.ndarray, seed: int | None = None) -> np.ndarray:
        """Effects on one frame; ``seed`` (per frame) makes them independent of render order."""
        img = rgb
        if seed is not None:
            self.rng = np.random.default_rng(seed)
            self.pipeline.set_random_seed(int(seed) % (2**32))
        if self.wb > 0:  # white balance: a gain per channel
            gains = 1.0 + self.rng.uniform(-self.wb, self.wb, 3).astype(np.float32)
            img = np.clip(img.astype(np.float32) * gains, 0, 255).astype(np.uint8)
        return self.pipeline(image=img)["image"]
