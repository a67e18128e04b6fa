"""One validation layer for every job's configuration, checked before any work starts.

The configuration is checked against a declarative table (:data:`RULES`): a dotted key (``*``
matches any one key, e.g. ``sim.poses.*.x``) → a :class:`Rule` saying the type, the range, whether
the value must be finite, its choices or its list length. Keys the table does not name are not
checked (groups added elsewhere stay valid), and a rule whose key is absent from a job's config
is skipped, so one table serves every job. Relations between keys (``camera.far`` > ``near``,
poses known to the sim) are the functions in :data:`CHECKS`.

To extend: add rows to :data:`RULES` (or call :func:`register` from the module that owns the
keys) and functions to :data:`CHECKS`. :func:`validate_config` raises one
:class:`~nser.core.errors.ConfigError` that names every bad key, its value and what is allowed.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from nser.core.errors import ConfigError
from nser.geometry.heading import KEYPOINT_ORDERS
from nser.geometry.split import PART_LABELS
from nser.sim.textures import CARPET_STYLES
from nser.sim.trajectories import TRAJECTORIES
from nser.sim.twin import GIMBAL_RANGE_DEG, QUALITIES, RENDERERS

Choices = tuple | Callable[[], Sequence]


@dataclass(frozen=True)
class Rule:
    """What one key may hold. ``kind``: int, float, str, bool or list (a tuple: any of them)."""

    kind: str | tuple[str, ...]
    lo: float | None = None  # bounds of a number (and of each item of a list of numbers)
    hi: float | None = None
    lo_open: bool = False  # lo excluded (a value must be > lo)
    hi_open: bool = False
    nullable: bool = False  # null allowed (the job then has its own default or message)
    choices: Choices | None = None
    length: int | None = None  # exact list length
    min_len: int | None = None  # minimum list length (1: not empty)
    item: Rule | None = None  # rule of each item of a list
    what: str = ""  # a few words on the meaning, for the message

    def allowed(self) -> str:
        """What the rule allows, in words."""
        kinds = (self.kind,) if isinstance(self.kind, str) else self.kind
        names = {
            "int": "an integer",
            "float": "a finite number",
            "str": "a string",
            "bool": "true or false",
            "list": "a list",
        }
        text = " or ".join(names[k] for k in kinds)
        if self.choices is not None:
            text = f"one of {sorted(map(str, _choices(self.choices)))}"
        if self.lo is not None or self.hi is not None:
            text += " " + _interval(self)
        if self.length is not None:
            text += f" of {self.length} items"
        elif self.min_len:
            text += f" of at least {self.min_len} item{'s' * (self.min_len > 1)}"
        if self.item is not None:
            text += f", each {self.item.allowed()}"
        if self.nullable:
            text += " (or null)"
        return text + (f" ({self.what})" if self.what else "")


def _choices(c: Choices) -> Sequence:
    return c() if callable(c) else c


def _interval(r: Rule) -> str:
    if r.lo is not None and r.hi is not None:
        return f"in {'(' if r.lo_open else '['}{r.lo:g}, {r.hi:g}{')' if r.hi_open else ']'}"
    if r.lo is not None:
        return f"{'>' if r.lo_open else '>='} {r.lo:g}"
    return f"{'<' if r.hi_open else '<='} {r.hi:g}"


def Int(lo: float | None = None, hi: float | None = None, **kw: Any) -> Rule:  # noqa: N802
    return Rule("int", lo, hi, **kw)


def Real(  # noqa: N802
    lo: float | None = None, hi: float | None = None, *, gt: float | None = None, **kw: Any
) -> Rule:
    """A finite number; ``gt=x``: strictly greater than x."""
    if gt is not None:
        return Rule("float", gt, hi, lo_open=True, **kw)
    return Rule("float", lo, hi, **kw)


def Choice(choices: Choices, **kw: Any) -> Rule:  # noqa: N802
    return Rule("str", choices=choices, **kw)


def ListOf(item: Rule, length: int | None = None, min_len: int | None = 1, **kw: Any) -> Rule:  # noqa: N802
    return Rule("list", item=item, length=length, min_len=min_len, **kw)


BOOL = Rule("bool")
STR = Rule("str")


GIMBAL = Real(*GIMBAL_RANGE_DEG, what="gimbal tilt below the horizon, degrees")
POSITIVE = Real(gt=0)
NON_NEGATIVE = Real(0)
COUNT = Int(0)
POSITIVE_INT = Int(1)
COORD = Real(-100.0, 100.0, what="metres")
ANGLE = Real(-3600.0, 3600.0, what="degrees")
PCMD = Real(0, 100, what="PCMD %")

RULES: dict[str, Rule] = {
    # camera
    "camera.width": Int(8, 8192, what="pixels"),
    "camera.height": Int(8, 8192, what="pixels"),
    "camera.hfov_deg": Real(0, 180, lo_open=True, hi_open=True, what="horizontal field of view"),
    "camera.gimbal_deg": GIMBAL,
    "camera.near": POSITIVE,
    "camera.far": POSITIVE,
    # sim
    "sim.renderer": Choice(RENDERERS),
    "sim.quality": Choice(QUALITIES),
    "sim.part_labels": Choice(PART_LABELS),
    "sim.seed": Int(),
    "sim.distractors": Int(0, 100),
    "sim.camera_offset": ListOf(Real(-10, 10), length=3),
    "sim.car.scale": Real(gt=0, hi=100),
    "sim.car.yaw_deg": ANGLE,
    "sim.car.urdf": STR,
    "sim.carpet.style": Choice(CARPET_STYLES),
    "sim.carpet.seed": Int(),
    "sim.room.carpet_size": ListOf(Real(gt=0, hi=1000), length=2),
    "sim.room.size": ListOf(Real(gt=0, hi=1000), length=2),
    "sim.room.height": Real(gt=0, hi=1000),
    "sim.qualities.*.supersample": Int(1, 8),
    "sim.qualities.*.texture_ppm": Real(gt=0, hi=10000),
    "sim.poses.*.x": COORD,
    "sim.poses.*.y": COORD,
    "sim.poses.*.yaw_deg": ANGLE,
    "sim.goal.x": COORD,
    "sim.goal.y": COORD,
    "sim.goal.yaw_deg": ANGLE,
    "sim.jitter.pos_std": NON_NEGATIVE,
    "sim.jitter.yaw_std_deg": NON_NEGATIVE,
    # drone
    "drone.max_speed": POSITIVE,
    "drone.max_yaw_rate_deg": POSITIVE,
    "drone.tau_velocity": NON_NEGATIVE,
    "drone.tau_yaw": NON_NEGATIVE,
    "drone.dt": Real(gt=0, hi=1.0, what="physics step, s"),
    "drone.altitude": Real(gt=0, hi=100),
    "drone.wind_std": NON_NEGATIVE,
    "drone.wind_tau": POSITIVE,
    "drone.noise_std": NON_NEGATIVE,
    "drone.gain": POSITIVE,
    "drone.yaw_gain": POSITIVE,
    # flight loop: a non-positive period or duration, or a non-finite timeout, never ends a flight
    "flight.gimbal_deg": GIMBAL,
    "flight.frame_period_s": Real(gt=0, hi=10, what="seconds between processed frames"),
    "flight.command_duration_s": Real(gt=0, hi=10, what="seconds a command lasts"),
    "flight.termination.timeout_s": Real(gt=0, hi=86400, what="seconds"),
    "flight.termination.window": Int(1, 1000),
    "flight.termination.soft_px": NON_NEGATIVE,
    "flight.termination.hard_px": NON_NEGATIVE,
    "flight.termination.hold_s": NON_NEGATIVE,
    "flight.termination.student_cmd_abs": Int(0, 100),
    "flight.termination.lost_timeout_s": Real(gt=0, hi=86400, what="seconds"),
    "flight.wall_timeout_s": Real(gt=0, what="wall-clock ceiling of one flight, s"),
    "flight.monitor_goal": Choice(("controller", "truth")),
    # controller (the teacher's IBVS law and command conversion; zero gains are allowed)
    "controller.keypoint_order": Choice(KEYPOINT_ORDERS),
    "goal.heading_deg": Real(-3600.0, 3600.0, what="degrees", nullable=True),
    "controller.ibvs.mode": Choice(("reduced", "classical")),
    "controller.ibvs.depth_model": Choice(("ground_plane", "constant")),
    "controller.ibvs.z0": POSITIVE,
    "controller.ibvs.gains.far": ListOf(Real(0, 100), length=3),
    "controller.ibvs.gains.near": ListOf(Real(0, 100), length=3),
    "controller.ibvs.gains.switch_px": NON_NEGATIVE,
    "controller.commands.max_speed": POSITIVE,
    "controller.commands.max_yaw_rate_deg": POSITIVE,
    "controller.commands.yaw_dead_zone": PCMD,
    "controller.commands.rounding": Choice(("symmetric", "ceil")),
    "controller.commands.bounds": ListOf(PCMD, length=3, nullable=True),
    "controller.precision": Choice(("fp32", "bf16", "auto")),
    "controller.quantize": Choice(("error_feedback", "round")),
    "controller.conv": Choice(("direct", "winograd")),
    "controller.checkpoint": Rule("str", nullable=True),
    # perception
    "perception.name": Choice(("oracle", "learned")),
    "perception.min_car_pixels": Int(0),
    "perception.imgsz": Int(32, 8192),
    "perception.conf": Real(0, 1),
    "perception.yolo_weights": Rule("str", nullable=True),
    "perception.splitter_checkpoint": Rule("str", nullable=True),
    "perception.splitter_mode": Choice(("full", "roi"), nullable=True),
    "perception.mask_source": Choice(("yolo", "truth")),
    "perception.mask_refine.radius": Int(0, 100),
    "perception.mask_refine.eps": Real(gt=0),
    "perception.mask_refine.checkpoint": Rule("str", nullable=True),
    "perception.footprint.area_m2": Real(gt=0, hi=1000, nullable=True, what="m² of ground"),
    "perception.footprint.sigma": Real(gt=0, hi=10),
    # generate
    "generate.name": STR,
    "generate.seed": Int(0),
    "generate.train_runs": COUNT,
    "generate.val_runs": COUNT,
    "generate.frames_per_run": POSITIVE_INT,
    "generate.record_every": POSITIVE_INT,
    "generate.gimbals": ListOf(GIMBAL),
    "generate.val_gimbal": GIMBAL,
    "generate.qualities": ListOf(Choice(QUALITIES)),
    "generate.trajectory": Choice(TRAJECTORIES),
    "generate.randomize_carpet": BOOL,
    "generate.distractors": Int(0, 100),
    "generate.image_format": Choice(("jpg", "png")),
    "generate.jpeg_quality": Int(1, 100),
    "generate.table_format": Choice(("csv", "parquet")),
    "generate.workers": Int(1, 256),
    "generate.progress": BOOL,
    "generate.teacher.runs_per_pose": POSITIVE_INT,
    "generate.teacher.val_runs_per_pose": COUNT,
    "generate.teacher.poses": ListOf(STR),
    "generate.teacher.gimbals": ListOf(GIMBAL),
    "generate.teacher.qualities": ListOf(Choice(QUALITIES)),
    "generate.teacher.record_every": POSITIVE_INT,
    "generate.teacher.disturbance.std": ListOf(Real(0, 100), length=3),
    "generate.teacher.disturbance.hold_steps": POSITIVE_INT,
    "generate.teacher.dagger.beta": Real(0, 1),
    "generate.teacher.dagger.hold_steps": POSITIVE_INT,
    "dagger.rounds": COUNT,
    "dagger.runs_per_pose": POSITIVE_INT,
    "dagger.val_runs_per_pose": COUNT,
    "dagger.beta": Real(0, 1),
    "dagger.hold_steps": POSITIVE_INT,
    "dagger.gimbals": ListOf(GIMBAL),
    "dagger.seed": COUNT,
    "dagger.sim": Rule("str", nullable=True),
    # label
    "label.name": STR,
    "label.source": Rule(("str", "list"), nullable=True, min_len=1, item=STR),
    "label.progress": BOOL,
    "goal.file": Rule("str", nullable=True),
    # evaluate
    "eval.runs_per_pose": Int(1, 100000),
    "eval.poses": ListOf(STR, what="start poses of sim.poses"),
    "eval.seed": Int(0),
    "eval.workers": Int(1, 256),
    "eval.video": BOOL,
    "eval.progress": BOOL,
    "eval.run_offset": Int(0),
    "eval.from_checkpoint_run": BOOL,
    "eval.max_frames": POSITIVE_INT,
    "ckpt": Rule("str", nullable=True),
    # fly
    "fly.pose": STR,
    "fly.seed": Int(0),
    "fly.video": BOOL,
    "fly.capture_only": BOOL,
    # annotate
    "annotate.source": Rule("str", nullable=True),
    "annotate.front_point": ListOf(Real(-1e6, 1e6, what="pixels"), length=2, nullable=True),
    "annotate.points_file": Rule("str", nullable=True),
    "annotate.overwrite": BOOL,
    "annotate.host": STR,
    "annotate.port": Int(0, 65535),
    # train
    "seed": Int(0),
    "init_checkpoint": Rule("str", nullable=True),
    "trainer.max_epochs": Int(1),
    "trainer.devices": Rule(("int", "str", "list")),
    "trainer.num_nodes": POSITIVE_INT,
    "trainer.log_every_n_steps": POSITIVE_INT,
    "data.batch_size": POSITIVE_INT,
    "data.num_workers": Int(0, 256),
    "data.frame_stride": POSITIVE_INT,
    "data.val_fraction": Real(0, 1, hi_open=True),
    "data.copies": POSITIVE_INT,
    "data.hflip": Real(0, 1),
    "data.image_size": Int(8, 8192),
    "data.extra_stride": POSITIVE_INT,
    "data.labels": ListOf(STR),
    "model.lr": Real(gt=0, hi=10),
    "model.weight_decay": NON_NEGATIVE,
    "model.dropout": Real(0, 1, hi_open=True),
    "model.heading_input": BOOL,
    "early_stopping.patience": Int(0),
    "yolo.epochs": POSITIVE_INT,
    "yolo.batch": POSITIVE_INT,
    "yolo.imgsz": Int(32, 8192),
    "yolo.workers": Int(0, 256),
    "yolo.cut_tiles": Real(0, 1),
    # benchmark / export
    "benchmark.trials": POSITIVE_INT,
    "benchmark.warmup": Int(0),
    "benchmark.frames": Int(1, nullable=True),
    "export.opset": Int(7, 100),
    "export.tolerance": Real(gt=0),
}

Check = Callable[[Mapping[str, Any]], Iterator[str]]


def _get(cfg: Mapping, dotted: str) -> Any:
    d: Any = cfg
    for k in dotted.split("."):
        if not isinstance(d, Mapping) or k not in d:
            return _ABSENT
        d = d[k]
    return d


_ABSENT = object()


def _check_far_near(cfg: Mapping) -> Iterator[str]:
    near, far = _get(cfg, "camera.near"), _get(cfg, "camera.far")
    if _is_num(near) and _is_num(far) and not far > near:
        yield f"camera.far={far!r} must be greater than camera.near={near!r}"


def _check_val_runs(cfg: Mapping) -> Iterator[str]:
    for p in ("generate.teacher", "dagger"):
        n, v = _get(cfg, f"{p}.runs_per_pose"), _get(cfg, f"{p}.val_runs_per_pose")
        if _is_int(n) and _is_int(v) and v > n:
            yield f"{p}.val_runs_per_pose={v} must be at most {p}.runs_per_pose={n}"


def _check_poses(cfg: Mapping) -> Iterator[str]:
    known = _get(cfg, "sim.poses")
    if not isinstance(known, Mapping):
        return
    for key in ("eval.poses", "generate.teacher.poses"):
        poses = _get(cfg, key)
        if not isinstance(poses, list):
            continue
        unknown = [p for p in poses if p not in known]
        if unknown:
            yield f"{key} has unknown poses {unknown}; known poses: {', '.join(known)}"
        elif len(set(map(str, poses))) != len(poses):
            yield f"{key}={poses} names a pose twice; list each pose once"


def _check_dynamics(cfg: Mapping) -> Iterator[str]:
    """``flight.latency`` and the ``drone.randomize`` ranges, by their owners' own parsers."""
    from nser.flight.latency import LatencyConfig
    from nser.sim.drone import parse_ranges

    for key, parse in (
        ("flight.latency", LatencyConfig.from_config),
        ("drone.randomize", parse_ranges),
    ):
        value = _get(cfg, key)
        if value is _ABSENT or value is None:
            continue
        try:
            parse(value)
        except ConfigError as exc:
            yield str(exc).rstrip(".")


def _check_scene(cfg: Mapping) -> Iterator[str]:
    """The user's scene files (target mesh, floor/wall photos, calibration) by the twin's reader;
    only where such a file is named, so the default scene costs nothing here."""
    sim, camera = _get(cfg, "sim"), _get(cfg, "camera")
    if not (isinstance(sim, Mapping) and isinstance(camera, Mapping)):
        return
    named = [
        _get(cfg, k)
        for k in (
            "sim.target.mesh",
            "sim.floor.image",
            "sim.walls.image",
            "sim.randomize.floor_images",
            "camera.calibration",
        )
    ]
    if not any(v not in (_ABSENT, None, "", []) for v in named):
        return
    from nser.sim.twin import check_scene

    try:
        check_scene(sim, camera)
    except ConfigError as exc:
        yield str(exc).rstrip(".")


CHECKS: list[Check] = [
    _check_far_near,
    _check_val_runs,
    _check_poses,
    _check_dynamics,
    _check_scene,
]


def register(rules: Mapping[str, Rule] = (), checks: Sequence[Check] = ()) -> None:
    """Add rules and checks from the module that owns the keys (a key given twice: the last wins)."""
    RULES.update(dict(rules))
    CHECKS.extend(c for c in checks if c not in CHECKS)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _kind_ok(kind: str, v: Any) -> bool:
    if kind == "int":
        return _is_int(v) or (isinstance(v, float) and math.isfinite(v) and v.is_integer())
    if kind == "float":
        return _is_num(v) and math.isfinite(v)
    if kind == "str":
        return isinstance(v, str)
    if kind == "bool":
        return isinstance(v, bool)
    if kind == "list":
        return isinstance(v, list | tuple)
    raise ValueError(f"unknown rule kind {kind!r}")


def check_value(rule: Rule, v: Any) -> bool:
    """True when ``v`` satisfies ``rule``."""
    if v is None:
        return rule.nullable
    kinds = (rule.kind,) if isinstance(rule.kind, str) else rule.kind
    kind = next((k for k in kinds if _kind_ok(k, v)), None)
    if kind is None:
        return False
    if kind == "list":
        if rule.length is not None and len(v) != rule.length:
            return False
        if rule.min_len is not None and len(v) < rule.min_len:
            return False
        return rule.item is None or all(check_value(rule.item, x) for x in v)
    if rule.choices is not None and str(v) not in map(str, _choices(rule.choices)):
        return False
    if kind in ("int", "float"):
        if rule.lo is not None and (v <= rule.lo if rule.lo_open else v < rule.lo):
            return False
        if rule.hi is not None and (v >= rule.hi if rule.hi_open else v > rule.hi):
            return False
    return True


def _expand(cfg: Mapping, pattern: str) -> Iterator[tuple[str, Any]]:
    """(dotted key, value) of every key matching ``pattern`` present in ``cfg``."""

    def walk(d: Any, parts: list[str], path: list[str]) -> Iterator[tuple[str, Any]]:
        if not parts:
            yield ".".join(path), d
            return
        if not isinstance(d, Mapping):
            return
        head, rest = parts[0], parts[1:]
        keys = list(d) if head == "*" else [head] if head in d else []
        for k in keys:
            yield from walk(d[k], rest, [*path, str(k)])

    yield from walk(cfg, pattern.split("."), [])


def _show(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 80 else text[:77] + "..."


def problems(cfg: Mapping[str, Any]) -> list[str]:
    """Every violation of :data:`RULES` and :data:`CHECKS` in a plain (resolved) config."""
    out = []
    for pattern, rule in RULES.items():
        for key, v in _expand(cfg, pattern):
            if v == "???":  # a mandatory value not given: the job says what to give
                continue
            if not check_value(rule, v):
                out.append(f"{key}={_show(v)} is not allowed; it must be {rule.allowed()}")
    for check in CHECKS:
        out.extend(check(cfg))
    return out


def validate_config(cfg: Any) -> None:
    """Raise one ConfigError naming every bad key (``cfg``: a DictConfig or a plain dict)."""
    if not isinstance(cfg, dict):
        from omegaconf import DictConfig, OmegaConf

        if isinstance(cfg, DictConfig):
            try:
                cfg = OmegaConf.to_container(cfg, resolve=True, throw_on_missing=False)
            except Exception as exc:  # noqa: BLE001 - an interpolation that does not resolve
                raise ConfigError(f"the configuration does not resolve: {exc}") from exc
    found = problems(cfg)
    if found:
        raise ConfigError(
            "; ".join(found) + ". Fix the value on the command line or in the config file."
        )
