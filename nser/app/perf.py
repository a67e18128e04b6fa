"""Per-frame latency of the teacher and the student (the protocol of paper Table 4).

Every evaluator processes the same twin frames (the 8 start poses and the goal view at the
configured resolution, 640×360 by default): frame in, PCMD command out. After ``warmup`` passes
over the frames, ``trials`` passes are timed frame by frame with ``time.perf_counter`` (CUDA is
synchronised by the evaluators returning host arrays). Each evaluator runs in a fresh spawned
process by default, so the peak resident memory reported is its own and no evaluator warms a
cache for the next one.

Evaluators (``benchmark.evaluators``):

- ``teacher_full`` — the paper's path: YOLO11n-seg → mask splitter on the whole frame →
  oriented-box keypoints → reduced IBVS → PCMD.
- ``teacher_roi`` — the same with the splitter on a square crop around the mask (ours).
- ``teacher_oracle`` — keypoints from the twin's exact part map → IBVS (the analytic floor).
- ``student`` / ``student_fast`` — frame → CNN → de-normalised PCMD (torch eager).
- ``student_onnx`` / ``student_fast_onnx`` — the same network exported to ONNX, onnxruntime.
- ``student_winograd`` (``student_fast_winograd``) — torch fp32 with batch norm folded and the
  3×3 convolutions computed by Winograd F(4×4, 3×3) (:mod:`nser.deploy.winograd`).
- ``*_bf16`` (``teacher_full_bf16``, ``teacher_roi_bf16``, ``student_bf16``,
  ``student_fast_bf16``) — the same path under torch's bf16 autocast (the students also
  channels-last): fast on CPUs with native bf16 (AMX / AVX512-BF16), emulated and slow elsewhere.

Timing does not depend on the weights, so every network falls back to an untrained instance
built from its definition when no trained file is configured (``benchmark.weights.*``). An
untrained YOLO finds nothing above the 0.75 gate: the teacher then splits the frame's
ground-truth mask instead, so that the splitter, keypoints and IBVS still run on every frame
(``mask_fallbacks`` counts those frames; the YOLO forward pass and its post-processing are timed
either way).
"""

from __future__ import annotations

import os
import resource
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nser.core.errors import check_choice
from nser.report.paper import PAPER_TEACHER


@dataclass(frozen=True)
class Spec:
    """What an evaluator's name says:
    ``<base>[_window|_winograd][_onnx|_openvino][_bf16|_int8]``."""

    base: str  # teacher_full | teacher_roi | teacher_oracle | student | student_fast
    window: bool = False  # YOLO on the tracking window (teacher_roi)
    runtime: str = "torch"  # torch | onnx | openvino
    precision: str = "fp32"  # fp32 | bf16 | int8
    conv: str = "direct"  # direct | winograd (the students in torch fp32)

    @property
    def name(self) -> str:
        return (
            self.base
            + ("_window" if self.window else "")
            + ("" if self.conv == "direct" else f"_{self.conv}")
            + ("" if self.runtime == "torch" else f"_{self.runtime}")
            + ("" if self.precision == "fp32" else f"_{self.precision}")
        )


def _specs() -> list[Spec]:
    out = [Spec("teacher_full"), Spec("teacher_roi"), Spec("teacher_oracle")]
    for arch in ("student", "student_fast"):
        out += [Spec(arch), Spec(arch, runtime="onnx")]
    out += [Spec(b, precision="bf16") for b in ("teacher_full", "teacher_roi")]
    out += [Spec(a, precision="bf16") for a in ("student", "student_fast")]
    # the CPU runtimes and the tracking window (names after the historical ones)
    for base, window in (("teacher_full", False), ("teacher_roi", False), ("teacher_roi", True)):
        for rt, prec in (
            ("torch", "fp32"),
            ("torch", "bf16"),
            ("onnx", "fp32"),
            ("openvino", "fp32"),
            ("openvino", "bf16"),
        ):
            out.append(Spec(base, window, rt, prec))
    for arch in ("student", "student_fast"):
        for rt, prec in (
            ("onnx", "int8"),
            ("openvino", "fp32"),
            ("openvino", "bf16"),
            ("openvino", "int8"),
        ):
            out.append(Spec(arch, False, rt, prec))
        out.append(Spec(arch, conv="winograd"))
    seen: dict[str, Spec] = {}
    for sp in out:
        seen.setdefault(sp.name, sp)
    return list(seen.values())


SPECS = {sp.name: sp for sp in _specs()}
EVALUATORS = tuple(SPECS)
BF16 = "_bf16"  # suffix: the same evaluator in bf16 (torch autocast, OpenVINO's hint)


def latency_stats(times_s: list[float] | np.ndarray) -> dict[str, float]:
    """avg/std/median/min/max in ms and fps of per-frame times (seconds)."""
    t = np.asarray(times_s, float) * 1000.0
    return {
        "avg_ms": round(float(t.mean()), 3),
        "std_ms": round(float(t.std()), 3),
        "median_ms": round(float(np.median(t)), 3),
        "min_ms": round(float(t.min()), 3),
        "max_ms": round(float(t.max()), 3),
        "fps": round(1000.0 / float(t.mean()), 2),
        "n": int(t.size),
    }


@dataclass
class BenchFrame:
    """A rendered frame with its ground truth (for the oracle and the mask fallback)."""

    rgb: np.ndarray
    part: np.ndarray
    name: str


@dataclass
class Evaluator:
    name: str
    step: Callable[[BenchFrame], np.ndarray]  # one frame → PCMD (int (3,))
    params: int
    gflops: float
    info: dict[str, Any]


def render_frames(sim: Mapping, camera: Mapping, altitude: float, gimbal_deg: float, quality: str):
    """The benchmark frames: the 8 start poses (no jitter) and the goal view, plus the goal's
    exact keypoints for the IBVS law."""
    from nser.geometry.obb import keypoints_from_parts
    from nser.sim.poses import Pose2D
    from nser.sim.twin import Twin

    twin = Twin(sim, camera, quality=quality)
    try:
        twin.set_gimbal(gimbal_deg)
        named = [(n, Pose2D.from_cfg(p)) for n, p in sim["poses"].items()]
        named.append(("goal", Pose2D.from_cfg(sim["goal"])))
        frames = []
        for name, p in named:
            f = twin.render(p.x, p.y, altitude, p.yaw, rgb=True)
            frames.append(BenchFrame(f.rgb, f.part, name))
        intr = twin.intr
    finally:
        twin.close()
    goal = keypoints_from_parts(frames[-1].part)
    if goal is None:
        raise RuntimeError("the goal view shows no car: check sim.goal and the camera config")
    return frames, goal.points, intr


def calibration_frames(
    sim: Mapping,
    camera: Mapping,
    altitude: float,
    gimbal_deg: float,
    quality: str,
    n: int = 32,
    seed: int = 0,
) -> list[np.ndarray]:
    """RGB twin frames for int8 calibration: the start poses and the goal, jittered (seeded,
    σ 0.4 m and 20°), so the activations' ranges are those of flights and not of the timed frames."""
    from nser.sim.poses import Pose2D, jitter
    from nser.sim.twin import Twin

    poses = [Pose2D.from_cfg(p) for p in sim["poses"].values()] + [Pose2D.from_cfg(sim["goal"])]
    rng = np.random.default_rng(seed)
    twin = Twin(sim, camera, quality=quality)
    try:
        twin.set_gimbal(gimbal_deg)
        out = []
        for i in range(int(n)):
            p = jitter(poses[i % len(poses)], rng, 0.4, 20.0)
            out.append(twin.render(p.x, p.y, altitude, p.yaw, rgb=True).rgb)
    finally:
        twin.close()
    return out


def _count(model: Any, shape: tuple[int, ...]) -> float:
    from nser.models.student import count_flops

    return round(count_flops(model, shape) / 1e9, 3)


def _params(model: Any) -> int:
    from nser.models import count_parameters

    return count_parameters(model)


class _GateFallback:
    """YOLO segmenter that falls back to the current frame's true mask when it finds nothing
    (``gt``: the frame's, or the window's crop of it)."""

    def __init__(self, segmenter: Any) -> None:
        self.segmenter, self.gt, self.fallbacks = segmenter, None, 0

    def __call__(self, rgb: np.ndarray):
        from nser.perception.yolo import Segmentation

        seg = self.segmenter(rgb)
        if seg is None or not seg.mask.any():
            self.fallbacks += 1
            gt = self.gt if self.gt.shape == rgb.shape[:2] else self.crop(self.gt)
            return Segmentation(gt, 0.0, np.zeros((0, 2)))
        return seg

    crop: Callable[[np.ndarray], np.ndarray] = staticmethod(lambda gt: gt)


class _Fallbacks:
    """The fallback counts of a windowed segmenter's two networks, as one."""

    def __init__(self, *parts: _GateFallback) -> None:
        self.parts = parts

    @property
    def fallbacks(self) -> int:
        return sum(p.fallbacks for p in self.parts)


def _teacher(name: str, ctx: Mapping[str, Any], device: str) -> Evaluator:
    from nser.flight.controllers import TeacherController
    from nser.perception import build_perception
    from nser.perception.base import Observation

    spec = SPECS[name]
    w, intr = ctx["weights"], ctx["intr"]
    law_args = (intr, ctx["goal"], ctx["controller"], ctx["altitude"], ctx["gimbal_deg"])
    if spec.base == "teacher_oracle":
        ctrl = TeacherController(build_perception({"name": "oracle"}, intr), *law_args)

        def step(f: BenchFrame) -> np.ndarray:
            return ctrl(Observation(0.0, None, f.part)).pcmd

        return Evaluator(name, step, 0, 0.0, {"perception": "twin ground truth (oracle)"})

    from nser.models.splitter import SplitterModule
    from nser.perception.learned import LearnedPerception, build_segmenter
    from nser.perception.splitter import SplitterPredictor
    from nser.perception.window import mask_box, window_for
    from nser.perception.yolo import build_yolo, letterbox_hw

    mode = "full" if spec.base == "teacher_full" else "roi"
    imgsz = int(w.get("yolo_imgsz", 640))
    w_imgsz = int(w.get("window_imgsz") or imgsz // 2)
    seg_cfg = {
        "imgsz": imgsz,
        "device": "cpu" if device == "cpu" else "0",
        "runtime": spec.runtime,
        "precision": spec.precision,
        "window": {"enabled": spec.window, "imgsz": w_imgsz},
    }
    raw = build_segmenter(w.get("yolo"), seg_cfg, intr)
    if spec.window:
        raw.search, raw.track = _GateFallback(raw.search), _GateFallback(raw.track)
        fallback: Any = _Fallbacks(raw.search, raw.track)
        seg = raw
    else:
        seg = fallback = _GateFallback(raw)
    if w.get("splitter"):
        sp = SplitterPredictor(w["splitter"], device=device, mode=mode)
    else:
        sp = SplitterPredictor.from_module(SplitterModule(input_mode=mode), device, mode)
    if mode == "full":
        sp.full_size = None  # the paper's path: the splitter on the whole frame, at its resolution
    h, wd = intr.height, intr.width
    sp.set_runtime(spec.runtime, spec.precision, (h, wd))
    perception = LearnedPerception(seg, sp, intr.width)
    ctrl = TeacherController(perception, *law_args)

    def step(f: BenchFrame) -> np.ndarray:
        gt = f.part > 0
        if spec.window:
            # tracking: the last detection is this frame's car (at 15 Hz it moves a few pixels);
            # the untrained fallback then crops the true mask to the same window
            raw.box = mask_box(gt)
            win = window_for(raw.box, gt.shape, raw.side, raw.margin)
            raw.search.gt = raw.track.gt = gt
            raw.track.crop = (lambda m, win=win: win.crop(m)) if win else (lambda m: m)
        else:
            seg.gt = gt
        return ctrl(Observation(0.0, f.rgb)).pcmd

    yolo_net = build_yolo(w.get("yolo")).model  # torch's graph (the FLOPs of every runtime)
    yolo_hw = letterbox_hw((h, wd), imgsz)
    sp_side = (sp.roi_size, sp.roi_size) if sp.mode == "roi" else (sp.full_size or (h, wd))
    gf_yolo = _count(yolo_net, (1, 3, *yolo_hw))
    gf_split = _count(sp.module.net, (1, 4, *sp_side))
    info = {
        "yolo": str(w.get("yolo") or "untrained yolo11n-seg.yaml (timing only)"),
        "yolo_input": list(yolo_hw),
        "yolo_params": _params(yolo_net),
        "yolo_gflops": gf_yolo,
        "splitter": str(w.get("splitter") or "untrained MaskSplitter (timing only)"),
        "splitter_mode": sp.mode,
        "splitter_input": list(sp_side),
        "splitter_params": _params(sp.module.net),
        "splitter_gflops": gf_split,
        "runtime": spec.runtime,
        "precision": spec.precision,
        "_fallback": fallback,
    }
    gflops = gf_yolo + gf_split
    if spec.window:
        gf_win = _count(yolo_net, (1, 3, w_imgsz, w_imgsz))
        info.update(
            yolo_window_input=[w_imgsz, w_imgsz],
            yolo_window_side_px=raw.side,
            yolo_window_gflops=gf_win,
            _window=raw,
        )
        gflops = gf_win + gf_split  # the tracked frame's cost
    params = info["yolo_params"] + info["splitter_params"]
    return Evaluator(name, step, params, round(gflops, 3), info)


def _student(name: str, ctx: Mapping[str, Any], device: str, out: Path) -> Evaluator:
    from nser.flight.student_controller import load_student
    from nser.models.student import INPUT_SIZE, StudentModule

    arch = SPECS[name].base
    ckpt = ctx["weights"].get(arch)
    module = load_student(ckpt) if ckpt else StudentModule(arch=arch, bounds="sim")
    if module.hparams.arch != arch:
        raise ValueError(
            f"benchmark.weights.{arch}={ckpt} holds a {module.hparams.arch} checkpoint, not {arch}"
        )
    size = int(module.hparams.get("image_size", INPUT_SIZE))
    info = {"weights": str(ckpt or f"untrained {arch} (timing only)"), "input": [size, size]}
    params, gflops = _params(module.net), _count(module.net, (1, 3, size, size))
    spec = SPECS[name]
    if spec.runtime != "torch":
        from nser.deploy.onnx import OnnxStudent, export_student_onnx, quantize_student_int8

        path = export_student_onnx(module, out / f"{arch}.onnx")
        if spec.precision == "int8":
            frames = calibration_frames(
                ctx["sim"],
                ctx["camera"],
                ctx["altitude"],
                ctx["gimbal_deg"],
                ctx["quality"],
                n=int(ctx.get("calibration_frames", 64)),
            )
            path = quantize_student_int8(path, out / f"{arch}.int8.onnx", frames)
            info["calibration_frames"] = len(frames)
        runner = OnnxStudent(path, ctx.get("threads"), spec.runtime, spec.precision)
        info["onnx"] = str(path)
        info["runtime"] = {
            "onnx": "onnxruntime CPUExecutionProvider",
            "openvino": "OpenVINO CPU",
        }[spec.runtime] + f" ({spec.precision})"
        info["precision"] = spec.precision
    else:
        runner = module.to(device).eval()
        precision = runner.set_inference_precision(spec.precision, spec.conv)
        layout = ", channels-last" if precision == "bf16" else ""
        if spec.conv == "winograd":
            layout = ", batch norm folded, 3×3 convolutions by Winograd F(4×4, 3×3)"
        info["runtime"] = f"torch eager ({device}, {precision}{layout})"
        info["precision"] = precision

    kw = {}
    if getattr(module, "heading_input", False):  # told the heading: time it with one given
        from nser.geometry.heading import heading_input

        kw["heading"] = heading_input(0.0, 0.0)
        info["heading_input"] = True

    def step(f: BenchFrame) -> np.ndarray:
        return runner.predict_pcmd(f.rgb, **kw)

    return Evaluator(name, step, params, gflops, info)


def build_evaluator(name: str, ctx: Mapping[str, Any], device: str, out: Path) -> Evaluator:
    check_choice("benchmark.evaluators[]", name, EVALUATORS)
    if name.startswith("teacher"):
        return _teacher(name, ctx, device)
    return _student(name, ctx, device, out)


def _peak_rss_mb() -> float:
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return round(kb / (1024 * 1024) if sys.platform == "darwin" else kb / 1024, 1)


def time_evaluator(
    name: str,
    ctx: Mapping[str, Any],
    frames: list[BenchFrame],
    device: str,
    trials: int,
    warmup: int,
    out: str,
) -> dict[str, Any]:
    """Build one evaluator and time it over ``trials`` passes of ``frames`` (after warm-up)."""
    import torch

    threads = int(ctx.get("threads") or cpu_threads())
    cuda = device.startswith("cuda")
    rss_before = _peak_rss_mb()
    ev = build_evaluator(name, ctx, device, Path(out))
    # every evaluator gets the same threads (importing ultralytics lowers torch's to cores − 1)
    torch.set_num_threads(threads)
    if cuda:
        torch.cuda.reset_peak_memory_stats()
    for _ in range(warmup):
        for f in frames:
            ev.step(f)
    fallback = ev.info.pop("_fallback", None)
    fallbacks_before = fallback.fallbacks if fallback else 0
    window = ev.info.pop("_window", None)
    hits_before = window.hits if window else 0
    times: list[float] = []
    commands = []
    for _ in range(trials):
        for f in frames:
            t0 = time.perf_counter()
            pcmd = ev.step(f)
            times.append(time.perf_counter() - t0)
            commands.append(np.asarray(pcmd))
    if not all(np.all(np.isfinite(c)) and c.shape == (3,) for c in commands):
        raise RuntimeError(f"evaluator {name} returned a command that is not 3 finite values")
    res: dict[str, Any] = {
        **latency_stats(times),
        "params": ev.params,
        "gflops": ev.gflops,
        "device": device,
        "torch_threads": torch.get_num_threads(),
        "peak_rss_mb": _peak_rss_mb(),
        "rss_before_build_mb": rss_before,
        **ev.info,
    }
    if cuda:
        res["peak_cuda_mb"] = round(torch.cuda.max_memory_allocated() / 2**20, 1)
    if fallback is not None:
        res["mask_fallbacks"] = fallback.fallbacks - fallbacks_before
        res["frames_timed"] = len(times)
    if window is not None:  # frames served by the window (the others searched the full frame)
        res["window_hits"] = window.hits - hits_before
    return res


def run_isolated(fn: Callable, *args: Any) -> Any:
    """``fn(*args)`` in a fresh spawned process (own memory peak, no shared caches)."""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    with ProcessPoolExecutor(max_workers=1, mp_context=get_context("spawn")) as pool:
        return pool.submit(fn, *args).result()


def devices_to_run(requested: list[str]) -> tuple[list[str], dict[str, str]]:
    """The requested devices that exist here, and why the others were skipped."""
    import torch

    run, skipped = [], {}
    for d in requested:
        check_choice("benchmark.devices[]", d, ("cpu", "cuda"))
        if d == "cuda" and not torch.cuda.is_available():
            skipped[d] = "no CUDA device on this machine"
        else:
            run.append(d)
    return run, skipped


def runs_on(name: str, device: str) -> bool:
    """The oracle and the CPU runtimes' evaluators (onnxruntime's CPU provider, OpenVINO's CPU
    device) run on the CPU only."""
    spec = SPECS[name]
    return device == "cpu" or not (spec.base == "teacher_oracle" or spec.runtime != "torch")


def speedups(results: Mapping[str, Mapping[str, Any]]) -> dict[str, float]:
    """How many times faster than the paper's teacher path each evaluator is (same device);
    the bf16 evaluators also against the teacher path in bf16 (like for like)."""
    out = {}
    for ref_name in (PAPER_TEACHER, PAPER_TEACHER + BF16):
        ref = results.get(ref_name)
        if not ref:
            continue
        for k, v in results.items():
            if k != ref_name and (ref_name == PAPER_TEACHER or k.endswith(BF16)):
                out[f"{k}_vs_{ref_name}"] = round(ref["avg_ms"] / v["avg_ms"], 2)
    return out


def cpu_threads() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


THROUGHPUT = ("oracle", "learned", "student")  # closed-loop controllers of the throughput rows


def _untrained_files(out: Path) -> dict[str, str]:
    """Untrained YOLO / splitter / student files (timing only), so that the flights' configs
    load them like trained ones."""
    import lightning as L
    import torch

    from nser.models.splitter import SplitterModule
    from nser.models.student import StudentModule
    from nser.perception.yolo import build_yolo

    out.mkdir(parents=True, exist_ok=True)
    files = {"yolo": out / "untrained_yolo.pt"}
    build_yolo(None).save(str(files["yolo"]))
    for key, module in (
        ("splitter", SplitterModule(input_mode="roi")),
        ("student", StudentModule(arch="student", bounds="sim")),
    ):
        files[key] = out / f"untrained_{key}.ckpt"
        torch.save(
            {
                "state_dict": module.state_dict(),
                "hyper_parameters": dict(module.hparams),
                "pytorch-lightning_version": L.__version__,
            },
            files[key],
        )
    return {k: str(v) for k, v in files.items()}


def flight_config(kind: str, base: Mapping[str, Any], tp: Mapping[str, Any], out: Path) -> dict:
    """The flight job config of a throughput row: the oracle teacher, the learned teacher
    (``perception=learned`` with ``tp.perception`` on top) or the student (``controller=student``
    with ``tp.student`` on top); files not given in ``tp.weights`` are untrained ones."""
    import copy

    from omegaconf import OmegaConf

    from nser.core.paths import CONF_DIR

    check_choice("benchmark.throughput.controllers[]", kind, THROUGHPUT)
    cfg = copy.deepcopy(dict(base))
    cfg["flight"] = copy.deepcopy(dict(cfg["flight"]))
    cfg["flight"]["termination"] = {
        **cfg["flight"]["termination"],
        "timeout_s": float(tp["timeout_s"]),
    }
    w = {k: v for k, v in dict(tp.get("weights") or {}).items() if v}
    need = {"oracle": (), "learned": ("yolo", "splitter"), "student": ("student",)}[kind]
    cfg["_weights"] = "trained" if all(k in w for k in need) else "untrained (timing only)"
    if any(k not in w for k in need):
        w = {**_untrained_files(out), **w}

    def group(name: str, extra: Mapping[str, Any]) -> dict:
        c = OmegaConf.load(Path(CONF_DIR) / name)
        c.merge_with(extra)
        return OmegaConf.to_container(c, resolve=True)

    if kind == "oracle":
        cfg["perception"] = {"name": "oracle", "min_car_pixels": 60}
    elif kind == "learned":
        extra = {"yolo_weights": w["yolo"], "splitter_checkpoint": w["splitter"]}
        cfg["perception"] = group(
            "perception/learned.yaml", {**extra, **(tp.get("perception") or {})}
        )
    else:
        cfg["controller"] = group(
            "controller/student.yaml", {"checkpoint": w["student"], **(tp.get("student") or {})}
        )
    return cfg


def _oracle_goal(cfg: Mapping[str, Any], path: Path) -> Path:
    """The goal features the twin's exact part map gives at the goal pose, as a goal file."""
    from nser.flight.backends import TwinBackend
    from nser.flight.goal import capture_goal, save_goal
    from nser.perception import build_perception

    twin = TwinBackend(cfg["sim"], cfg["camera"], cfg["drone"])
    try:
        oracle = build_perception({"name": "oracle"}, twin.intr)
        points = capture_goal(twin, oracle, float(cfg["flight"]["gimbal_deg"]))
        return save_goal(path, points, twin.intr, source="oracle (untrained YOLO)")
    finally:
        twin.close()


def time_flights(kind: str, base: Mapping[str, Any], tp: Mapping[str, Any], out: str) -> dict:
    """Closed-loop throughput of one controller: ``tp.flights`` twin flights (the start poses in
    turn, each at most ``tp.timeout_s`` simulated seconds); flights per wall-clock minute,
    simulated seconds per wall second and wall ms per processed frame (the session's build,
    which loads the networks, is not counted)."""
    import torch

    from nser.flight.loop import FlightOptions, fly
    from nser.flight.session import build_session
    from nser.sim.poses import POSE_NAMES

    work = Path(out) / f"throughput_{kind}"
    cfg = flight_config(kind, base, tp, work)
    if kind == "learned" and cfg["_weights"] != "trained":
        # an untrained YOLO finds no car at the goal either: the goal features from the twin
        cfg["goal"] = {"file": str(_oracle_goal(cfg, work / "goal.json"))}
    torch.set_num_threads(int(tp.get("threads") or cpu_threads()))
    session = build_session(cfg)
    statuses: dict[str, int] = {}
    wall = sim = 0.0
    frames = 0
    try:
        for i in range(int(tp["flights"])):
            t0 = time.perf_counter()
            res = fly(
                session.backend,
                session.controller,
                session.goal,
                cfg["flight"],
                POSE_NAMES[i % len(POSE_NAMES)],
                i,
                FlightOptions(monitor=session.monitor, monitor_goal=session.monitor_goal),
            )
            wall += time.perf_counter() - t0
            statuses[res.status] = statuses.get(res.status, 0) + 1
            frames += len(res.rows)
            if res.rows:
                sim += (
                    float(res.rows[-1]["t"])
                    - float(res.rows[0]["t"])
                    + float(cfg["flight"]["frame_period_s"])
                )
    finally:
        session.backend.close()
    n = int(tp["flights"])
    return {
        "flights": n,
        "wall_s": round(wall, 2),
        "sim_s": round(sim, 2),
        "frames": frames,
        "flights_per_min": round(60.0 * n / wall, 2) if wall else 0.0,
        "sim_s_per_wall_s": round(sim / wall, 2) if wall else 0.0,
        "wall_ms_per_frame": round(1000.0 * wall / max(frames, 1), 2),
        "statuses": statuses,
        "timeout_s": float(tp["timeout_s"]),
        "perception": str(cfg["perception"]["name"]) if kind != "student" else None,
        "runtime": {
            "learned": cfg["perception"].get("runtime"),
            "student": cfg["controller"].get("runtime"),
        }.get(kind),
        "weights": None if kind == "oracle" else cfg.get("_weights"),
        "torch_threads": torch.get_num_threads(),
    }
