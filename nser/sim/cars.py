"""A family of procedural training cars for ``sim=twin_random`` (one drawn per twin).

Perception trained on one car learns that car: the splitter trained on the racecar alone calls
almost every pixel of an unseen hatchback "front". Cars differ in their proportions and colours
but share the cues that tell front from back: a hood ahead of the windscreen, the cabin's bulk
toward the rear, headlights and a bumper or grille at the front, red tail lights at the back. The
generator draws those within the ranges of real cars (sedan, hatchback, estate, SUV, pickup,
sports car, van; see :data:`KINDS`), built from side-profile prisms (the body and the cabin),
wheels, lights and trim, with random paint, roof and trim colours. With ``--exposed P`` a share P
of the cars stands *exposed*: a raised body whose sides slope in under a sill, with bigger tyres
standing out of it, so training sees the floor under a car and tyres beside it, as a toy car or
a real one shows them from above. The shipped family has P = 0.6 (30 of 48 exposed): measured in
``docs/results.md``, with ``sim=twin_random``'s floor mats it gives the YOLO that best finds and
outlines the held-out car; without the mats it took dark floor mats for cars.

``python -m nser.sim.cars [DIR] [--n N] [--exposed P]`` (default ``data/training_cars``, 48 cars,
P = 0.6) writes
``car_NN.glb`` (front along the mesh's ``+x``, up ``+z``, metres) and ``cars.yaml``, the
``sim.target.mesh`` list that ``conf/sim/twin_random.yaml`` uses; the same bytes each time.
The cross-scene held-out car (:mod:`nser.sim.heldout`, built from ellipsoids) is not of this
family.
"""

from __future__ import annotations

import colorsys
import sys
from pathlib import Path
from typing import Any

import numpy as np

from nser.core.io import atomic_write_bytes, atomic_write_text

DEFAULT_DIR = "data/training_cars"
DEFAULT_N = 48
# kind: (length m, width/length, beltline/length, cabin rise/length, cabin start, cabin end) —
# cabin start/end are x/length from the centre (front +), the windscreen base and the rear base
KINDS: dict[str, tuple[tuple[float, float], ...]] = {
    "sedan": ((0.28, 0.40), (0.38, 0.44), (0.14, 0.18), (0.11, 0.15), (0.12, 0.22), (-0.30, -0.22)),
    "hatchback": (
        (0.24, 0.33),
        (0.40, 0.46),
        (0.15, 0.19),
        (0.13, 0.17),
        (0.16, 0.26),
        (-0.47, -0.40),
    ),
    "estate": (
        (0.30, 0.40),
        (0.38, 0.43),
        (0.14, 0.17),
        (0.12, 0.15),
        (0.10, 0.18),
        (-0.47, -0.42),
    ),
    "suv": ((0.28, 0.40), (0.40, 0.47), (0.20, 0.25), (0.14, 0.18), (0.12, 0.20), (-0.46, -0.40)),
    "pickup": ((0.32, 0.42), (0.38, 0.44), (0.18, 0.23), (0.14, 0.18), (0.14, 0.24), (-0.10, 0.00)),
    "sports": (
        (0.28, 0.38),
        (0.43, 0.50),
        (0.11, 0.14),
        (0.08, 0.11),
        (0.02, 0.12),
        (-0.28, -0.16),
    ),
    "van": ((0.30, 0.42), (0.40, 0.46), (0.20, 0.25), (0.18, 0.22), (0.30, 0.38), (-0.49, -0.45)),
}
GLASS = (35, 45, 60)
# default share of cars whose tyres stand out of a raised, undercut body (the floor shows under
# it and the tyres beside it); the others sit flush on hidden wheels (docs/results.md: 0.6 with
# sim=twin_random's floor mats finds and outlines the held-out car best)
EXPOSED_P = 0.6


def _rgb(h: float, s: float, v: float) -> tuple[int, int, int]:
    r, g, b = colorsys.hsv_to_rgb(h % 1.0, s, v)
    return int(255 * r), int(255 * g), int(255 * b)


def _prism(
    profile: np.ndarray,
    width: float,
    rgb: tuple[int, int, int],
    undercut: tuple[float, float] | None = None,
) -> Any:
    """A convex side profile (x, z points) extruded ±width/2 along y.

    ``undercut=(sill_z, bottom_width)``: the profile's lowest points move up to ``sill_z`` at the
    full width and stay at the bottom only ``bottom_width`` wide, so the sides slope in under the
    sill as a real car's do (the floor under the body shows from above).
    """
    import trimesh

    rows = [(profile, width)]
    if undercut is not None:
        sill_z, bottom_w = undercut
        low = profile[:, 1] <= profile[:, 1].min() + 1e-9
        raised = profile.copy()
        raised[low, 1] = sill_z
        rows = [(raised, width), (profile[low], bottom_w)]
    pts = np.concatenate(
        [
            np.c_[prof[:, 0], np.full(len(prof), side * w / 2), prof[:, 1]]
            for prof, w in rows
            for side in (-1, 1)
        ]
    )
    m = trimesh.convex.convex_hull(pts)
    m.visual.face_colors = [*rgb, 255]
    return m


def _box(ext, pos, rgb) -> Any:
    import trimesh

    m = trimesh.creation.box(np.asarray(ext, float))
    m.apply_translation(np.asarray(pos, float))
    m.visual.face_colors = [*rgb, 255]
    return m


def _disc(radius, width, pos, rgb, sections) -> Any:
    """A cylinder with its axis along y (a tyre or a hub cap), centred at ``pos``."""
    import trimesh

    m = trimesh.creation.cylinder(radius=radius, height=width, sections=sections)
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    m.apply_translation(np.asarray(pos, float))
    m.visual.face_colors = [*rgb, 255]
    return m


def procedural_car(
    seed: int, kind: str | None = None, exposed_p: float = EXPOSED_P
) -> tuple[Any, dict[str, Any]]:
    """One car of the family (front +x, up +z, metres), a ``trimesh.Scene``, and its draw.

    ``kind`` is one of :data:`KINDS` (``None``: drawn from the seed); ``exposed_p`` is the
    chance that the car stands exposed (its draw's ``stance``).
    """
    import trimesh

    rng = np.random.default_rng([int(seed), 104_729])
    # the stance has its own stream, so the flush cars keep every draw of the family before it
    stance_rng = np.random.default_rng([int(seed), 104_729, 1])
    exposed = bool(stance_rng.uniform() < exposed_p)
    kind = str(rng.choice(list(KINDS))) if kind is None else kind
    (length_r, width_r, belt_r, rise_r, front_r, back_r) = KINDS[kind]
    L = float(rng.uniform(*length_r))  # noqa: N806 - the car's length
    W = L * float(rng.uniform(*width_r))  # noqa: N806
    clear = L * float(rng.uniform(0.035, 0.06))
    if exposed:
        clear = L * float(stance_rng.uniform(0.06, 0.11))
    belt = clear + L * float(rng.uniform(*belt_r))
    roof = belt + L * float(rng.uniform(*rise_r))
    wheel_r = L * float(rng.uniform(0.075, 0.1))
    x_front, x_back = L / 2, -L / 2
    nose = L * float(rng.uniform(0.03, 0.09))  # bevel of the front, a lower nose
    nose_h = (belt - clear) * float(rng.uniform(0.45, 0.8))
    tail = L * float(rng.uniform(0.01, 0.05))
    body = np.array(
        [
            (x_back, clear),
            (x_front, clear),
            (x_front, clear + nose_h),
            (x_front - nose, belt),
            (x_back + tail, belt),
            (x_back, belt - (belt - clear) * 0.15),
        ]
    )
    h = float(rng.uniform(0, 1))
    paint = _rgb(h, rng.uniform(0.35, 1.0), rng.uniform(0.35, 1.0))
    if rng.uniform() < 0.15:  # white, grey or black paint
        g = int(rng.choice([230, 150, 40]))
        paint = (g, g, g)
    undercut = None
    if exposed:  # the sides slope in under a sill: the floor under the body shows from above
        sill = clear + min(nose_h * 0.9, (belt - clear) * float(stance_rng.uniform(0.25, 0.5)))
        undercut = (sill, W * float(stance_rng.uniform(0.6, 0.85)))
    parts = [_prism(body, W, paint, undercut)]
    # the cabin: windscreen base ahead of the rear base, roof between; glass sides
    x_ws = L * float(rng.uniform(*front_r))
    x_rw = max(L * float(rng.uniform(*back_r)), x_back + tail)
    span = x_ws - x_rw
    x_rf = x_ws - span * float(rng.uniform(0.22, 0.4))  # the roof's front edge
    x_rb = x_rw + span * float(
        rng.uniform(0.05, 0.25 if kind not in ("van", "suv", "estate") else 0.1)
    )
    cab_w = W * float(rng.uniform(0.78, 0.92))
    cabin = np.array([(x_rw, belt), (x_ws, belt), (x_rf, roof), (x_rb, roof)])
    parts.append(_prism(cabin, cab_w, GLASS))
    roof_rgb = paint if rng.uniform() < 0.6 else _rgb(h + rng.uniform(0.3, 0.7), 0.2, 0.95)
    parts.append(
        _box((x_rf - x_rb, cab_w * 0.96, L * 0.012), ((x_rf + x_rb) / 2, 0, roof), roof_rgb)
    )
    if kind == "pickup":  # the open bed behind the cabin: a dark floor and its side walls
        bed_len = x_rw - x_back - tail
        parts.append(
            _box((bed_len, W * 0.86, L * 0.01), ((x_rw + x_back) / 2, 0, belt), (40, 40, 40))
        )
    # front: headlights on the nose, a bumper or grille below them; back: red tail lights
    lamp = (255, 250, 225) if rng.uniform() < 0.7 else (255, 225, 120)
    lamp_w = W * float(rng.uniform(0.12, 0.22))
    lamp_z = clear + nose_h * float(rng.uniform(0.55, 0.85))
    for side in (-1, 1):
        y = side * (W / 2 - lamp_w / 2 - W * 0.04)
        parts.append(_box((L * 0.012, lamp_w, L * 0.025), (x_front + L * 0.004, y, lamp_z), lamp))
        parts.append(
            _box(
                (L * 0.012, lamp_w, L * 0.025),
                (x_back - L * 0.004, y, belt - L * 0.03),
                (200, 20, 25),
            )
        )
    trim = (25, 25, 28) if rng.uniform() < 0.6 else _rgb(rng.uniform(), 0.2, rng.uniform(0.6, 0.95))
    parts.append(_box((L * 0.02, W * 1.01, L * 0.03), (x_front, 0, clear + L * 0.015), trim))
    parts.append(_box((L * 0.02, W * 1.01, L * 0.03), (x_back, 0, clear + L * 0.015), trim))
    if rng.uniform() < 0.3:  # a racing stripe along the hood and roof
        stripe = _rgb(h + 0.5, rng.uniform(0, 0.3), 0.95)
        hood = x_front - nose - x_ws
        parts.append(
            _box(
                (hood, W * 0.18, L * 0.006),
                ((x_front - nose + x_ws) / 2, 0, belt + L * 0.003),
                stripe,
            )
        )
    if kind == "sports" and rng.uniform() < 0.6:  # a rear wing
        parts.append(
            _box((L * 0.06, W * 0.9, L * 0.01), (x_back + L * 0.05, 0, belt + L * 0.06), trim)
        )
    base = L * float(rng.uniform(0.56, 0.66)) / 2
    wheel_w, wheel_y = L * 0.06, W / 2 - L * 0.02
    hub = None
    if exposed:  # bigger tyres standing out of the body, seen from above beside it
        wheel_r = L * float(stance_rng.uniform(0.08, 0.115))
        wheel_w = L * float(stance_rng.uniform(0.05, 0.09))
        wheel_y = W / 2 + L * float(stance_rng.uniform(-0.01, 0.03))
        if stance_rng.uniform() < 0.5:
            hub = _rgb(
                stance_rng.uniform(), stance_rng.uniform(0, 0.3), stance_rng.uniform(0.5, 0.9)
            )
    for x in (base, -base):
        for side in (1, -1):
            parts.append(_disc(wheel_r, wheel_w, (x, side * wheel_y, wheel_r), (22, 22, 22), 20))
            if hub is not None:  # a hub cap on the tyre's outer face
                pos = (x, side * (wheel_y + wheel_w / 2), wheel_r)
                parts.append(_disc(wheel_r * 0.55, L * 0.006, pos, hub, 16))
    draw = {
        "kind": kind,
        "length_m": round(L, 4),
        "paint": list(paint),
        "stance": "exposed" if exposed else "flush",
    }
    return trimesh.Scene(parts), draw


def write_cars(
    folder: str | Path = DEFAULT_DIR, n: int = DEFAULT_N, exposed_p: float = EXPOSED_P
) -> dict[str, Path]:
    """Write ``n`` cars (seeds 0..n-1, the kinds in turn) and their ``cars.yaml`` list."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    kinds = list(KINDS)
    lines = [
        "# sim.target.mesh list of the procedural training cars (python -m nser.sim.cars);",
        "# paths relative to the working directory, front +x, up +z",
    ]
    out: dict[str, Path] = {}
    for i in range(n):
        scene, draw = procedural_car(i, kinds[i % len(kinds)], exposed_p)
        name = f"car_{i:02d}.glb"
        out[name] = atomic_write_bytes(folder / name, scene.export(file_type="glb"))
        note = draw["kind"] + (", exposed" if draw["stance"] == "exposed" else "")
        lines.append(f"- {{mesh: {folder / name}, length_m: {draw['length_m']}}}  # {note}")
    out["cars.yaml"] = atomic_write_text(folder / "cars.yaml", "\n".join(lines) + "\n")
    return out


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    usage = (
        "usage: python -m nser.sim.cars [DIR] [--n N] [--exposed P]   "
        f"(default {DEFAULT_DIR}, {DEFAULT_N} cars, P = {EXPOSED_P}: the share of exposed cars)"
    )
    opts: dict[str, float] = {"--n": DEFAULT_N, "--exposed": EXPOSED_P}
    for flag, kind in (("--n", int), ("--exposed", float)):
        if flag in args:
            i = args.index(flag)
            try:
                opts[flag] = kind(args[i + 1])
            except (IndexError, ValueError):
                print(usage)
                return 2
            del args[i : i + 2]
    n, exposed = int(opts["--n"]), float(opts["--exposed"])
    if len(args) > 1 or (args and args[0].startswith("-")) or not 1 <= n <= 999:
        print(usage)
        return 2
    if not 0.0 <= exposed <= 1.0:
        print(f"--exposed is the share of exposed cars, 0 to 1; got {exposed}.\n{usage}")
        return 2
    for name, p in write_cars(args[0] if args else DEFAULT_DIR, n, exposed).items():
        print(f"{name}: {p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
