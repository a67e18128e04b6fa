"""Procedural, seeded textures for the carpet, the floor and the walls.

No carpet texture ships with pybullet, and the real room's carpet is not public: we generate
several styles (this also serves domain randomisation). Textures are uint8 RGB arrays whose
rows run along the surface's second axis; ``pixels_per_m`` sets the texture detail.
"""

from __future__ import annotations

import cv2
import numpy as np

CARPET_STYLES = ("shag", "persian", "stripes", "checker")
MAT_SIDE_M = (0.2, 0.9)  # a floor mat's sides, metres, where sim.randomize.mat_side_m is unset


def _noise(rng: np.random.Generator, h: int, w: int, scale: float) -> np.ndarray:
    """Smooth value noise in [0, 1]: white noise blurred at ``scale`` pixels."""
    n = rng.random((h, w), dtype=np.float32)
    k = max(1, int(scale) | 1)
    n = cv2.GaussianBlur(n, (k * 3 | 1, k * 3 | 1), scale)
    n -= n.min()
    return n / max(float(n.max()), 1e-6)


def _palette(rng: np.random.Generator) -> np.ndarray:
    """A base colour and an accent colour (RGB floats 0..255), muted like real carpets."""
    hue = rng.uniform(0, 180)
    base = cv2.cvtColor(
        np.uint8([[[hue, rng.uniform(60, 160), rng.uniform(70, 150)]]]), cv2.COLOR_HSV2RGB
    )
    hue2 = (hue + rng.uniform(40, 140)) % 180
    acc = cv2.cvtColor(
        np.uint8([[[hue2, rng.uniform(80, 200), rng.uniform(120, 220)]]]), cv2.COLOR_HSV2RGB
    )
    return np.stack([base[0, 0], acc[0, 0]]).astype(np.float32)


def carpet_texture(
    style: str, seed: int, size_m: tuple[float, float] = (5.0, 4.0), pixels_per_m: float = 160.0
) -> np.ndarray:
    """A carpet of ``size_m`` (x, y) metres; row index runs along y, column index along x."""
    if style not in CARPET_STYLES:
        from nser.core.errors import ConfigError

        raise ConfigError(
            f"sim.carpet.style={style!r} is unknown; choose one of {list(CARPET_STYLES)}."
        )
    rng = np.random.default_rng(seed)
    w, h = int(round(size_m[0] * pixels_per_m)), int(round(size_m[1] * pixels_per_m))
    base, acc = _palette(rng)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    u, v = xx / w, yy / h
    if style == "shag":
        t = 0.6 * _noise(rng, h, w, 6) + 0.4 * _noise(rng, h, w, 1.2)
        pattern = (t > 0.55).astype(np.float32) * 0.35 + 0.15 * t
    elif style == "persian":
        border = ((np.minimum.reduce([u, v, 1 - u, 1 - v])) < 0.08).astype(np.float32)
        inner = ((np.minimum.reduce([u, v, 1 - u, 1 - v])) < 0.11).astype(np.float32) - border
        cu, cv = (u - 0.5) * size_m[0], (v - 0.5) * size_m[1]
        diamonds = np.abs(np.sin(cu * 4.0 + cv * 4.0) * np.sin(cu * 4.0 - cv * 4.0)) > 0.55
        medallion = (np.abs(cu) / 1.4 + np.abs(cv) / 1.0) < 1.0
        pattern = np.clip(border + 0.6 * inner + 0.5 * (diamonds & medallion), 0, 1).astype(
            np.float32
        )
    elif style == "stripes":
        period = rng.uniform(0.15, 0.4)
        pattern = (np.sin(2 * np.pi * (xx / pixels_per_m) / period) > 0.3).astype(np.float32) * 0.8
    else:  # checker
        cell = rng.uniform(0.25, 0.6) * pixels_per_m
        pattern = (((xx // cell) + (yy // cell)) % 2).astype(np.float32) * 0.7
    fibre = _noise(rng, h, w, 0.8)
    img = base[None, None] * (1 - pattern[..., None]) + acc[None, None] * pattern[..., None]
    img *= 0.85 + 0.3 * fibre[..., None]
    return np.clip(img, 0, 255).astype(np.uint8)


def floor_texture(seed: int, tile_m: float = 2.0, pixels_per_m: float = 80.0) -> np.ndarray:
    """A tileable grey concrete floor (the bunker-like room around the carpet)."""
    rng = np.random.default_rng(seed + 1)
    n = int(round(tile_m * pixels_per_m))
    t = 0.5 * _noise(rng, n, n, 10) + 0.5 * _noise(rng, n, n, 1.5)
    grey = rng.uniform(95, 140)
    img = np.repeat((grey * (0.8 + 0.4 * t))[..., None], 3, axis=2)
    img[..., 2] *= rng.uniform(0.95, 1.05)
    return np.clip(img, 0, 255).astype(np.uint8)


def wall_texture(seed: int, tile_m: float = 2.0, pixels_per_m: float = 60.0) -> np.ndarray:
    """A tileable painted wall with faint noise and a darker skirting band at the bottom."""
    rng = np.random.default_rng(seed + 2)
    n = int(round(tile_m * pixels_per_m))
    t = _noise(rng, n, n, 4)
    col = np.array(
        [rng.uniform(170, 220), rng.uniform(170, 215), rng.uniform(160, 210)], np.float32
    )
    img = col[None, None] * (0.92 + 0.12 * t[..., None])
    return np.clip(img, 0, 255).astype(np.uint8)


def load_image(key: str, path: str) -> np.ndarray:
    """An image file as uint8 RGB; a missing or unreadable file is a ConfigError naming ``key``."""
    from pathlib import Path

    from nser.core.errors import ConfigError

    p = Path(str(path)).expanduser()
    img = cv2.imread(str(p), cv2.IMREAD_COLOR) if p.is_file() else None
    if img is None or img.size == 0:
        why = "does not exist" if not p.is_file() else "is not an image OpenCV can read"
        raise ConfigError(f"{key}={str(path)!r} {why}; give the path of a PNG or JPEG photo.")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def tiled_texture(
    img: np.ndarray, size_m: tuple[float, float], pixels_per_m: float, tile_m: float | None
) -> np.ndarray:
    """A texture of ``size_m`` (x, y) metres covered by copies of ``img``, ``tile_m`` m wide each.

    The image's columns run along x and its rows along y at its own aspect ratio; ``tile_m=None``
    stretches one copy over the whole surface (a photo of the whole carpet).
    """
    w, h = (
        max(1, int(round(size_m[0] * pixels_per_m))),
        max(1, int(round(size_m[1] * pixels_per_m))),
    )
    if tile_m is None:
        interp = cv2.INTER_AREA if img.shape[1] > w else cv2.INTER_LINEAR
        return cv2.resize(img, (w, h), interpolation=interp)
    tw = max(1, int(round(float(tile_m) * pixels_per_m)))
    th = max(1, int(round(tw * img.shape[0] / img.shape[1])))
    interp = cv2.INTER_AREA if img.shape[1] > tw else cv2.INTER_LINEAR
    tile = cv2.resize(img, (tw, th), interpolation=interp)
    reps = (-(-h // th), -(-w // tw), 1)
    return np.tile(tile, reps)[:h, :w]


def cartoon_car(
    img: np.ndarray, centre: tuple[float, float], length: float, angle: float, colour
) -> None:
    """Draw a top-view cartoon car (body, cabin, four wheels) into ``img`` in place."""
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s], [s, c]])

    def poly(pts):
        p = (np.asarray(pts, float) * length) @ rot.T + centre
        return np.round(p).astype(np.int32)

    dark = tuple(int(v * 0.45) for v in colour)
    for wx in (-0.3, 0.3):
        for wy in (-0.27, 0.27):
            cv2.fillConvexPoly(
                img,
                poly(
                    [
                        [wx - 0.1, wy - 0.06],
                        [wx + 0.1, wy - 0.06],
                        [wx + 0.1, wy + 0.06],
                        [wx - 0.1, wy + 0.06],
                    ]
                ),
                (25, 25, 25),
            )
    cv2.fillConvexPoly(
        img,
        poly([[-0.5, -0.22], [0.42, -0.22], [0.5, 0.0], [0.42, 0.22], [-0.5, 0.22]]),
        tuple(int(v) for v in colour),
    )
    cv2.fillConvexPoly(
        img, poly([[-0.25, -0.16], [0.12, -0.16], [0.12, 0.16], [-0.25, 0.16]]), dark
    )
    cv2.fillConvexPoly(
        img, poly([[0.12, -0.15], [0.22, -0.12], [0.22, 0.12], [0.12, 0.15]]), (170, 210, 235)
    )


def rug_photo(size: int = 512, seed: int = 0, cars: int = 14) -> np.ndarray:
    """A top view (RGB uint8) of a play rug printed with cartoon cars: a busy floor whose
    prints look like the target (hard distractors, like the paper's carpet), with uneven
    lighting and noise like a photo. Used as a floor by ``sim=twin_random`` and as the example
    floor photo (:mod:`nser.sim.examples`)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    weave = 0.5 + 0.25 * np.sin(xx * 1.3) * np.sin(yy * 1.3)
    base = np.array([205, 185, 150], np.float32)[None, None] * (0.9 + 0.1 * weave[..., None])
    img = base.astype(np.uint8).copy()
    roads = rng.integers(0, size, 2)
    cv2.line(img, (0, int(roads[0])), (size, int(roads[0])), (120, 120, 125), size // 14)
    cv2.line(img, (int(roads[1]), 0), (int(roads[1]), size), (120, 120, 125), size // 14)
    for _ in range(cars):
        hue = rng.uniform(0, 180)
        col = cv2.cvtColor(
            np.uint8([[[hue, rng.uniform(120, 255), rng.uniform(130, 240)]]]), cv2.COLOR_HSV2RGB
        )[0, 0]
        cartoon_car(
            img,
            tuple(rng.uniform(0, size, 2)),
            rng.uniform(0.08, 0.16) * size,
            rng.uniform(0, 2 * np.pi),
            col,
        )
    light = 0.85 + 0.3 * (xx / size) * (1 - 0.5 * yy / size)  # uneven lighting of a real photo
    out = img.astype(np.float32) * light[..., None] + rng.normal(0, 4, img.shape)
    return np.clip(out, 0, 255).astype(np.uint8)


def lay_mats(
    img: np.ndarray,
    rng: np.random.Generator,
    n: int,
    pixels_per_m: float,
    side_m: tuple[float, float] = MAT_SIDE_M,
) -> np.ndarray:
    """``img`` with ``n`` flat mats laid on it: rotated rectangles of ``side_m`` metres a side,
    most of them dark and plain, some coloured or with a border band and woven texture.

    Why: a black car seen from above is a dark blob; with only cars dark and compact among the
    training floors, a segmenter learns "dark patch = car" and takes a room's door mats and rugs
    for the target. Flat mats teach it that the car is the thing with relief and wheels.
    """
    out = img.astype(np.float32)
    h, w = out.shape[:2]
    for _ in range(int(n)):
        a, b = (rng.uniform(*side_m, 2) * pixels_per_m).tolist()
        centre = (float(rng.uniform(0, w)), float(rng.uniform(0, h)))
        if rng.random() < 0.65:  # dark: black, charcoal, navy, brown
            hue, sat, val = rng.uniform(0, 180), rng.uniform(0, 110), rng.uniform(20, 85)
        else:
            hue, sat, val = rng.uniform(0, 180), rng.uniform(40, 200), rng.uniform(60, 200)
        col = cv2.cvtColor(np.uint8([[[hue, sat, val]]]), cv2.COLOR_HSV2RGB)[0, 0].astype(float)
        angle = float(rng.uniform(0, 180))
        box = cv2.boxPoints((centre, (a, b), angle))
        mask = np.zeros((h, w), np.uint8)
        cv2.fillPoly(mask, [np.round(box * 8).astype(np.int32)], 255, cv2.LINE_AA, shift=3)
        if not mask.any():
            continue
        tone = np.ones((h, w), np.float32)
        if rng.random() < 0.5:  # woven or tufted surface
            tone = 0.85 + 0.3 * _noise(rng, h, w, float(rng.uniform(0.8, 3.0)))
        if rng.random() < 0.35:  # a border band in another shade
            inner = np.zeros_like(mask)
            k = float(rng.uniform(0.65, 0.85))
            ibox = cv2.boxPoints((centre, (a * k, b * k), angle))
            cv2.fillPoly(inner, [np.round(ibox).astype(np.int32)], 1)
            tone = tone * np.where(inner > 0, 1.0, float(rng.uniform(0.5, 1.6)))
        m = mask > 0
        alpha = (mask[m].astype(np.float32) / 255.0)[:, None]  # anti-aliased edges
        mat = (col[None] * tone[m][:, None]).clip(0, 255)
        out[m] = alpha * mat + (1 - alpha) * out[m]
    return np.clip(out, 0, 255).astype(np.uint8)
