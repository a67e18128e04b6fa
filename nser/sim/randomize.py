"""Scene randomisation of the twin (``sim.randomize``, ``sim=twin_random``): one draw per twin.

What a twin's scene looks like — its floor, light, distractors and the target's colour, and
which of several target meshes it shows — is drawn here from the twin's seeds; the per-frame
sensor effects live in :mod:`nser.sim.appearance`. A twin is built per run when its carpet
seed changes (``generate.randomize_carpet=true``), so each run gets its own scene.

Ranges are ``[lo, hi]`` pairs (uniform; integers inclusive). Keys (all optional):

- ``floor``: the floor sources to draw from: ``procedural`` (the carpet styles), ``cars`` (a
  busy rug printed with cartoon cars, :func:`nser.sim.textures.rug_photo`), ``images`` (one of
  ``floor_images``); ``cars_tile_m``, ``image_tile_m``: metres one copy covers;
- ``light``: ``azimuth_deg``, ``elevation_deg`` (direction toward the light), ``ambient``,
  ``diffuse``, ``tint`` (three [lo, hi] ranges: the light's colour per channel);
- ``distractors`` (primitive objects), ``distractor_cars`` (toy cars in random colours: hard
  negatives that are not the target), ``distractor_scale`` (their size relative to the target);
- ``floor_mats`` (flat mats and rugs laid on the floor, most of them dark:
  :func:`nser.sim.textures.lay_mats`), ``mat_side_m`` (their sides in metres);
- ``target_hue_deg``, ``target_brightness``: the target's colour within bounds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nser.core.errors import ConfigError
from nser.sim.textures import CARPET_STYLES, MAT_SIDE_M

FLOOR_SOURCES = ("procedural", "cars", "images")


@dataclass(frozen=True)
class SceneDraw:
    """One twin's drawn scene."""

    floor: str = "procedural"
    carpet_style: str = "persian"
    carpet_seed: int = 0
    floor_tile_m: float | None = None
    floor_image: int = 0
    rug_cars: int = 14
    light: dict[str, Any] = field(default_factory=dict)
    distractors: int = 0
    distractor_cars: int = 0
    distractor_scale: tuple[float, float] = (0.7, 1.3)
    target_hue_deg: float = 0.0
    target_brightness: float = 1.0
    target_index: int = 0
    seed: int = 0
    floor_mats: int = 0
    mat_side_m: tuple[float, float] = MAT_SIDE_M


def _range(rnd: Mapping[str, Any], key: str, default: tuple[float, float]) -> tuple[float, float]:
    v = rnd.get(key, default)
    try:
        lo, hi = (float(x) for x in v)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"sim.randomize.{key}={v!r} must be a [lo, hi] pair.") from exc
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise ConfigError(f"sim.randomize.{key}={list(v)!r} must be finite with lo <= hi.")
    return lo, hi


def draw_scene(
    rnd: Mapping[str, Any], seeds: tuple[int, ...], n_images: int, n_targets: int
) -> SceneDraw:
    """Draw one scene from ``rnd`` (``sim.randomize``) with a generator seeded by ``seeds``."""
    rng = np.random.default_rng([abs(int(s)) for s in seeds] + [7919])
    sources = [str(s) for s in rnd.get("floor", ["procedural"])]
    for s in sources:
        if s not in FLOOR_SOURCES:
            raise ConfigError(f"sim.randomize.floor has {s!r}; choose among {list(FLOOR_SOURCES)}.")
    if n_images == 0:
        sources = [s for s in sources if s != "images"]
        if not sources:
            raise ConfigError(
                "sim.randomize.floor=[images] but no sim.randomize.floor_images are given."
            )
    floor = str(rng.choice(sources))
    tile = None
    if floor == "cars":
        tile = float(rng.uniform(*_range(rnd, "cars_tile_m", (0.8, 2.0))))
    elif floor == "images":
        tile = float(rng.uniform(*_range(rnd, "image_tile_m", (1.0, 2.5))))
    lt = rnd.get("light") or {}
    az = math.radians(rng.uniform(*_range(lt, "azimuth_deg", (0.0, 360.0))))
    el = math.radians(rng.uniform(*_range(lt, "elevation_deg", (50.0, 90.0))))
    direction = [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
    tints = lt.get("tint", [[1.0, 1.0]] * 3)
    if len(tints) != 3:
        raise ConfigError("sim.randomize.light.tint must hold three [lo, hi] ranges (R, G, B).")
    light = {
        "direction": direction,
        "position": [2.6 * d / max(direction[2], 0.3) for d in direction[:2]] + [2.8],
        "ambient": float(rng.uniform(*_range(lt, "ambient", (0.55, 0.55)))),
        "diffuse": float(rng.uniform(*_range(lt, "diffuse", (0.4, 0.4)))),
        "tint": [float(rng.uniform(*_range({"t": t}, "t", (1.0, 1.0)))) for t in tints],
    }
    d_lo, d_hi = _range(rnd, "distractors", (0, 0))
    c_lo, c_hi = _range(rnd, "distractor_cars", (0, 0))
    m_lo, m_hi = _range(rnd, "floor_mats", (0, 0))
    return SceneDraw(
        floor=floor,
        carpet_style=str(rng.choice(CARPET_STYLES)),
        carpet_seed=int(rng.integers(0, 100_000)),
        floor_tile_m=tile,
        floor_image=int(rng.integers(0, max(n_images, 1))),
        rug_cars=int(rng.integers(8, 25)),
        light=light,
        distractors=int(rng.integers(int(d_lo), int(d_hi) + 1)),
        distractor_cars=int(rng.integers(int(c_lo), int(c_hi) + 1)),
        distractor_scale=_range(rnd, "distractor_scale", (0.7, 1.3)),
        target_hue_deg=float(rng.uniform(*_range(rnd, "target_hue_deg", (0.0, 0.0)))),
        target_brightness=float(rng.uniform(*_range(rnd, "target_brightness", (1.0, 1.0)))),
        target_index=int(rng.integers(0, max(n_targets, 1))),
        seed=int(rng.integers(0, 2**31 - 1)),
        # drawn last, so the fields above stay what they were before mats existed
        floor_mats=int(rng.integers(int(m_lo), int(m_hi) + 1)),
        mat_side_m=_range(rnd, "mat_side_m", MAT_SIDE_M),
    )
