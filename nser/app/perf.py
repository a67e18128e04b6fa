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

import math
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

EVALUATORS = (
    "teacher_full",
    "teacher_roi",
    "teacher_oracle",
    "student",
    "student_fast",
    "student_onnx",
    "student_fast_onnx",
    "teacher_full_bf16",
    "teacher_roi_bf16",
    "student_bf16",
    "student_fast_bf16",
)
BF16 = "_bf16"  # suffix: the same evaluator under bf16 autocast (nser.core.precision)
PAPER_TEACHER = "teacher_full"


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
    """YOLO segmenter that falls back to the current frame's true mask when it finds nothing."""

    def __init__(self, segmenter: Any) -> None:
        self.segmenter, self.gt, self.fallbacks = segmenter, None, 0

    def __call__(self, rgb: np.ndarray):
        from nser.perception.yolo import Segmentation

        seg = self.segmenter(rgb)
        if seg is None or not seg.mask.any():
            self.fallbacks += 1
            return Segmentation(self.gt, 0.0, np.zeros((0, 2)))
        return seg


def _teacher(name: str, ctx: Mapping[str, Any], device: str) -> Evaluator:
    from nser.flight.controllers import TeacherController
    from nser.perception import build_perception
    from nser.perception.base import Observation

    w, intr = ctx["weights"], ctx["intr"]
    law_args = (intr, ctx["goal"], ctx["controller"], ctx["altitude"], ctx["gimbal_deg"])
    if name == "teacher_oracle":
        ctrl = TeacherController(build_perception({"name": "oracle"}, intr), *law_args)

        def step(f: BenchFrame) -> np.ndarray:
            return ctrl(Observation(0.0, None, f.part)).pcmd

        return Evaluator(name, step, 0, 0.0, {"perception": "twin ground truth (oracle)"})

    from nser.core.precision import inference_autocast
    from nser.models.splitter import SplitterModule
    from nser.perception.learned import LearnedPerception
    from nser.perception.splitter import SplitterPredictor
    from nser.perception.yolo import YoloSegmenter

    mode = "full" if name.removesuffix(BF16) == "teacher_full" else "roi"
    yolo_dev = "cpu" if device == "cpu" else "0"
    imgsz = int(w.get("yolo_imgsz", 640))
    seg = _GateFallback(YoloSegmenter(w.get("yolo"), imgsz=imgsz, device=yolo_dev))
    if w.get("splitter"):
        sp = SplitterPredictor(w["splitter"], device=device, mode=mode)
    else:
        sp = SplitterPredictor.from_module(SplitterModule(input_mode=mode), device, mode)
    if mode == "full":
        sp.full_size = None  # the paper's path: the splitter on the whole frame, at its resolution
    perception = LearnedPerception(seg, sp, intr.width)
    ctrl = TeacherController(perception, *law_args)

    precision = "bf16" if name.endswith(BF16) else "fp32"

    def step(f: BenchFrame) -> np.ndarray:
        seg.gt = f.part > 0
        with inference_autocast(precision, device):
            return ctrl(Observation(0.0, f.rgb)).pcmd

    yolo_net = seg.segmenter.model.model
    h, wd = intr.height, intr.width
    s = imgsz / max(h, wd)
    yolo_shape = (1, 3, math.ceil(h * s / 32) * 32, math.ceil(wd * s / 32) * 32)
    sp_side = (sp.roi_size, sp.roi_size) if sp.mode == "roi" else (sp.full_size or (h, wd))
    gf_yolo = _count(yolo_net, yolo_shape)
    gf_split = _count(sp.module.net, (1, 4, *sp_side))
    info = {
        "yolo": str(w.get("yolo") or "untrained yolo11n-seg.yaml (timing only)"),
        "yolo_input": list(yolo_shape[2:]),
        "yolo_params": _params(yolo_net),
        "yolo_gflops": gf_yolo,
        "splitter": str(w.get("splitter") or "untrained MaskSplitter (timing only)"),
        "splitter_mode": sp.mode,
        "splitter_input": list(sp_side),
        "splitter_params": _params(sp.module.net),
        "splitter_gflops": gf_split,
        "precision": precision,
        "_fallback": seg,
    }
    params = info["yolo_params"] + info["splitter_params"]
    return Evaluator(name, step, params, round(gf_yolo + gf_split, 3), info)


def _student(name: str, ctx: Mapping[str, Any], device: str, out: Path) -> Evaluator:
    from nser.flight.student_controller import load_student
    from nser.models.student import INPUT_SIZE, StudentModule

    arch = "student_fast" if name.startswith("student_fast") else "student"
    ckpt = ctx["weights"].get(arch)
    module = load_student(ckpt) if ckpt else StudentModule(arch=arch, bounds="sim")
    if module.hparams.arch != arch:
        raise ValueError(
            f"benchmark.weights.{arch}={ckpt} holds a {module.hparams.arch} checkpoint, not {arch}"
        )
    size = int(module.hparams.get("image_size", INPUT_SIZE))
    info = {"weights": str(ckpt or f"untrained {arch} (timing only)"), "input": [size, size]}
    params, gflops = _params(module.net), _count(module.net, (1, 3, size, size))
    if name.endswith("_onnx"):
        from nser.deploy.onnx import OnnxStudent, export_student_onnx

        path = export_student_onnx(module, out / f"{arch}.onnx")
        runner = OnnxStudent(path, threads=ctx.get("threads"))
        info["onnx"] = str(path)
        info["runtime"] = "onnxruntime CPUExecutionProvider"
    else:
        runner = module.to(device).eval()
        precision = runner.set_inference_precision("bf16" if name.endswith(BF16) else "fp32")
        layout = ", channels-last" if precision == "bf16" else ""
        info["runtime"] = f"torch eager ({device}, {precision}{layout})"
        info["precision"] = precision

    def step(f: BenchFrame) -> np.ndarray:
        return runner.predict_pcmd(f.rgb)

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
    """The oracle and onnxruntime (CPU provider) evaluators run on the CPU only."""
    return device == "cpu" or not (name == "teacher_oracle" or name.endswith("_onnx"))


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
