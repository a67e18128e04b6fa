"""The teacher's fast paths: YOLO on a tracking window (mapped back to the frame exactly) and the
CPU runtimes (onnxruntime, OpenVINO) for YOLO and the splitter, with clear errors when a
runtime's extra is missing."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from nser.core.errors import ConfigError
from nser.perception.window import (
    Window,
    WindowedSegmenter,
    mask_box,
    paste,
    touches_edge,
    window_for,
)
from nser.perception.yolo import Segmentation, letterbox_hw

H, W = 120, 200


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    """Exports go to a per-test cache."""
    monkeypatch.setenv("NSER_CACHE_DIR", str(tmp_path / "cache"))


def _frame(cx: float, cy: float, seed: int = 0) -> np.ndarray:
    """Noise with a red rotated 'car' (a quadrilateral) at (cx, cy)."""
    import cv2

    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 150, (H, W, 3), dtype=np.uint8)
    c, s = np.cos(0.4), np.sin(0.4)
    corners = np.array([[-18, -9], [18, -9], [18, 9], [-18, 9]], float)
    pts = corners @ np.array([[c, s], [-s, c]]) + (cx, cy)
    cv2.fillPoly(rgb, [np.round(pts).astype(np.int32)], (230, 20, 20))
    return rgb


class ColourSegmenter:
    """A deterministic per-pixel 'model': the red pixels (what a segmenter is, minus learning),
    so the windowed and the full-frame result must be the same pixels."""

    def __init__(self) -> None:
        self.shapes: list[tuple[int, int]] = []
        self.nears: list[tuple | None] = []

    def __call__(self, rgb: np.ndarray, near: tuple | None = None) -> Segmentation | None:
        from nser.data.runs import mask_polygon

        self.shapes.append(rgb.shape[:2])
        self.nears.append(near)
        m = (rgb[..., 0] > 200) & (rgb[..., 1] < 60)
        if not m.any():
            return None
        poly = mask_polygon(m, min_pixels=1)
        return Segmentation(m, 0.9, poly if poly is not None else np.zeros((0, 2)), m.copy())


def test_window_geometry():
    assert mask_box(np.zeros((4, 4), bool)) is None
    m = np.zeros((H, W), bool)
    m[30:40, 50:70] = True
    assert mask_box(m) == (50, 30, 70, 40)
    win = window_for((50, 30, 70, 40), (H, W), 64, 0.25)
    assert win.side == 64 and 0 <= win.x0 <= 50 and win.x0 + 64 >= 70
    # a box near the frame's corner: the window is shifted inside the frame, stays square
    win = window_for((0, 0, 10, 10), (H, W), 64, 0.25)
    assert (win.x0, win.y0, win.side) == (0, 0, 64)
    # large boxes grow the window; as large as the frame's short side: the full frame
    assert window_for((0, 0, 60, 60), (H, W), 64, 0.25).side == 90
    assert window_for((0, 0, 100, 100), (H, W), 64, 0.25) is None
    # edges: an inner side counts, a side on the frame's border does not
    win = Window(10, 0, 64)
    assert touches_edge((0, 20, 20, 30), win, (H, W), 2)  # left side, inner
    assert not touches_edge((20, 0, 30, 10), win, (H, W), 2)  # top side = frame border
    assert touches_edge((20, 20, 64, 30), win, (H, W), 2)  # right side, inner
    assert not touches_edge((5, 5, 50, 50), win, (H, W), 2)


def test_paste_maps_back_exactly():
    win = Window(30, 20, 50)
    m = np.zeros((50, 50), bool)
    m[10:20, 5:25] = True
    seg = Segmentation(m, 0.8, np.array([[5.0, 10.0], [24.0, 19.0]]), m)
    out = paste(seg, win, (H, W))
    assert out.mask.shape == (H, W) and out.raw_mask.shape == (H, W)
    assert mask_box(out.mask) == (35, 30, 55, 40)
    assert np.allclose(out.polygon, [[35, 30], [54, 39]]) and out.confidence == 0.8


def test_windowed_equals_full_frame_where_the_car_is_inside():
    """The windowed path gives the full-frame path's mask (and keypoints) pixel for pixel."""
    from nser.geometry.obb import keypoints_from_parts

    full, track = ColourSegmenter(), ColourSegmenter()
    seg = WindowedSegmenter(full, track, side=64, margin=0.25)
    frames = [_frame(100 + 3 * i, 60 - 2 * i, i) for i in range(4)]
    outs, served = [], []
    for f in frames:
        outs.append(seg(f))
        served.append(seg.served)
    assert seg.searches == 1 and seg.hits == 3  # the first frame searches, then it tracks
    assert served == ["search", "window", "window", "window"]
    assert track.shapes == [(64, 64)] * 3
    for f, out in zip(frames, outs, strict=True):
        ref = full(f)
        assert np.array_equal(out.mask, ref.mask) and np.array_equal(out.raw_mask, ref.raw_mask)
        # a part map split by the image column: keypoints of both paths coincide
        cols = np.arange(W)[None, :] < ref.mask.nonzero()[1].mean()
        parts = [
            np.where(m, np.where(cols, 1, 2), 0).astype(np.uint8) for m in (out.mask, ref.mask)
        ]
        ka, kb = (keypoints_from_parts(p).points for p in parts)
        assert np.abs(ka - kb).max() <= 1e-9
        assert np.abs(np.sort(out.polygon, 0) - np.sort(ref.polygon, 0)).max() <= 1.0


def test_window_falls_back_to_the_full_frame():
    full, track = ColourSegmenter(), ColourSegmenter()
    seg = WindowedSegmenter(full, track, side=64, margin=0.25)
    seg(_frame(60, 60))
    # the car jumped far away: the window sees nothing → a full-frame search finds it
    out = seg(_frame(160, 40))
    assert seg.searches == 2 and seg.hits == 0 and out is not None
    assert seg.served == "search_near"  # told where the car last was
    assert abs(mask_box(out.mask)[0] - 140) < 8
    # the car moved so that its mask reaches the window's inner edge → full search
    seg.box = (100, 40, 136, 80)
    before = seg.searches
    seg(_frame(100, 60))
    assert seg.searches == before + 1
    # lost: nothing anywhere → None, and the next frame searches the full frame
    blank = np.zeros((H, W, 3), np.uint8)
    assert seg(blank) is None and seg.box is None
    seg.reset()
    assert seg.window is None and seg.served is None
    # each search after a detection was told where the car last was; the first was not
    assert full.nears[0] is None and all(n is not None for n in full.nears[1:])


def test_learned_perception_and_flight_log_name_how_each_frame_was_served():
    """The window's path reaches the perception's result, and a flight log's ``served`` column
    adds up in the flight summary (which frames a jump to another instance came through)."""
    import pandas as pd

    from nser.evaluate import served_counts
    from nser.perception.base import Observation
    from nser.perception.learned import LearnedPerception

    class ColumnSplitter:  # front: the mask's left half
        def predict(self, rgb, mask):
            cols = np.arange(mask.shape[1])[None, :] < mask.nonzero()[1].mean()
            return np.where(mask, np.where(cols, 1, 2), 0).astype(np.uint8)

    seg = WindowedSegmenter(ColourSegmenter(), ColourSegmenter(), side=64, margin=0.25)
    per = LearnedPerception(seg, ColumnSplitter(), W)
    frames = [_frame(100, 60), _frame(103, 58), _frame(160, 40), np.zeros((H, W, 3), np.uint8)]
    res = [per(Observation(t=0.1 * i, rgb=f)) for i, f in enumerate(frames)]
    # first frame: no last box; then the window; the jump and the loss: searches told the box
    assert [r.served for r in res] == ["search", "window", "search_near", "search_near"]
    assert [r.found for r in res] == [True, True, True, False]
    log = pd.DataFrame({"served": [r.served or "" for r in res]})
    assert served_counts(log) == {"served_frames": {"search_near": 2, "search": 1, "window": 1}}
    assert served_counts(pd.DataFrame({"served": ["", ""]})) == {}  # no window: nothing added
    assert served_counts(pd.DataFrame({"t": [0.0]})) == {}


def test_search_keeps_the_instance_nearest_the_last_box():
    from nser.perception.yolo import pick_instance

    boxes = np.array([[10, 10, 30, 20], [150, 80, 190, 100], [40, 12, 60, 22]], float)
    conf = np.array([0.6, 0.9, 0.7])
    assert pick_instance(boxes, conf) == 1  # no last box: the most confident
    assert pick_instance(boxes, conf, near=(12, 9, 32, 21)) == 0  # the car, not the mat
    assert pick_instance(boxes, conf, near=(45, 10, 65, 20)) == 2
    assert pick_instance(boxes[:1], conf[:1], near=(150, 80, 190, 100)) == 0  # the only one
    # equally near: the more confident
    assert (
        pick_instance(np.array([[0, 0, 10, 10], [20, 0, 30, 10]]), [0.5, 0.8], (10, 0, 20, 10)) == 1
    )


@pytest.mark.slow
def test_window_with_yolo_returns_frame_sized_masks(tmp_path):
    """The real segmenter in the window (untrained, gate 0: it finds 'something'): masks come
    back at the frame's size, inside the window."""
    from nser.perception.yolo import YoloSegmenter

    kw = {"conf": 0.0, "refine_radius": 0}
    search = YoloSegmenter(None, imgsz=64, **kw)
    track = YoloSegmenter(None, imgsz=32, **kw)
    seg = WindowedSegmenter(search, track, side=40, margin=0.0, edge_px=0)
    rgb = _frame(100, 60)
    seg.box = (90, 50, 110, 70)
    out = seg(rgb)
    if seg.hits:  # found in the window
        box = mask_box(out.mask)
        w = seg.window
        assert out.mask.shape == (H, W)
        assert (
            w.x0 <= box[0]
            and box[2] <= w.x0 + w.side
            and w.y0 <= box[1]
            and box[3] <= w.y0 + w.side
        )
    else:
        assert out is None or out.mask.shape == (H, W)


def test_letterbox_hw():
    assert letterbox_hw((360, 640), 640) == (384, 640)
    assert letterbox_hw((360, 640), 320) == (192, 320)
    assert letterbox_hw((320, 320), 320) == (320, 320)


def test_runtime_errors_name_the_extra(monkeypatch):
    from nser.deploy.runtime import check_runtime

    monkeypatch.setitem(sys.modules, "openvino", None)  # as if not installed
    with pytest.raises(ConfigError, match=r"openvino.*\[openvino\]"):
        check_runtime("openvino", "fp32", "perception.")
    with pytest.raises(ConfigError, match="perception.precision=bf16 with perception.runtime=onnx"):
        check_runtime("onnx", "bf16", "perception.")
    with pytest.raises(ConfigError, match="int8"):
        check_runtime("torch", "int8")
    with pytest.raises(ConfigError, match="runtime"):
        check_runtime("tensorrt", "fp32")


def _splitter(tmp_path):
    import torch

    from nser.models.splitter import SplitterModule
    from nser.perception.splitter import SplitterPredictor

    torch.manual_seed(0)
    return SplitterPredictor.from_module(SplitterModule(input_mode="roi", roi_size=32), "cpu")


@pytest.mark.slow
@pytest.mark.parametrize("runtime", ["onnx", "openvino"])
def test_splitter_runtimes_match_torch(tmp_path, runtime):
    if runtime == "openvino":
        pytest.importorskip("openvino")
    sp = _splitter(tmp_path)
    rgb = _frame(100, 60)
    m = (rgb[..., 0] > 200) & (rgb[..., 1] < 60)
    ref = sp.logits(rgb, m)
    sp.set_runtime(runtime, "fp32")
    got = sp.logits(rgb, m)
    finite = np.isfinite(ref)
    assert np.array_equal(finite, np.isfinite(got))
    assert np.abs(got[finite] - ref[finite]).max() <= 1e-3
    assert np.array_equal(sp.predict(rgb, m) > 0, m)


@pytest.mark.slow
@pytest.mark.parametrize("runtime", ["onnx", "openvino"])
def test_yolo_runtimes_match_torch(tmp_path, runtime):
    """The same weights under onnxruntime / OpenVINO segment as torch does."""
    if runtime == "openvino":
        pytest.importorskip("openvino")
    import torch
    from ultralytics import YOLO

    from nser.perception.yolo import YoloSegmenter, mask_iou

    weights = tmp_path / "untrained.pt"
    # seeded: an untrained net's best instances can tie to 1e-6, and a runtime's rounding may
    # then pick the other one (one random draw in five failed here)
    torch.manual_seed(0)
    YOLO("yolo11n-seg.yaml", task="segment").save(str(weights))
    rgb = _frame(100, 60)
    kw = {"conf": 0.0, "refine_radius": 0}
    ref = YoloSegmenter(str(weights), imgsz=64, **kw)(rgb)
    hw = letterbox_hw((H, W), 64)
    got = YoloSegmenter(str(weights), imgsz=64, runtime=runtime, input_hw=hw, **kw)(rgb)
    assert ref is not None and got is not None  # gate 0: the untrained net finds 'something'
    assert abs(ref.confidence - got.confidence) <= 1e-3
    assert mask_iou(ref.mask, got.mask) >= 0.95


def test_cpu_runtime_needs_the_input_size():
    from nser.perception.yolo import YoloSegmenter

    with pytest.raises(ConfigError, match="input_hw"):
        YoloSegmenter(None, imgsz=64, runtime="onnx")


def test_perception_config_builds_the_window():
    from types import SimpleNamespace

    from nser.perception.learned import build_segmenter
    from nser.perception.yolo import YoloSegmenter

    intr = SimpleNamespace(width=W, height=H)
    cfg = {"imgsz": 64, "window": {"enabled": True, "imgsz": 32, "margin": 0.1}}
    seg = build_segmenter(None, cfg, intr)
    assert isinstance(seg, WindowedSegmenter) and seg.side == 100  # 32 × 200 / 64
    assert seg.search.imgsz == 64 and seg.track.imgsz == 32 and seg.margin == 0.1
    assert isinstance(build_segmenter(None, {"imgsz": 64}, intr), YoloSegmenter)


def test_evaluator_names_and_devices():
    from nser.app.perf import EVALUATORS, SPECS, runs_on

    assert len(set(EVALUATORS)) == len(EVALUATORS)
    for name, spec in SPECS.items():
        assert spec.name == name
    assert SPECS["teacher_roi_window_openvino_bf16"].window
    assert SPECS["student_fast_onnx_int8"].precision == "int8"
    assert not runs_on("student_openvino", "cuda") and runs_on("teacher_roi_window", "cuda")
    # the historical names stay
    assert {"teacher_full", "student_onnx", "student_fast_bf16"} <= set(EVALUATORS)


def test_table4_has_the_paper_rows_and_throughput():
    from nser.report.tables import table4

    row = dict.fromkeys(("avg_ms", "std_ms", "median_ms", "min_ms", "max_ms", "fps"), 10.0)
    doc = {
        "evaluators": {
            "teacher_full": {**row, "avg_ms": 80.0, "params": 1, "gflops": 1.0},
            "student": {**row, "params": 1, "gflops": 1.0},
        },
        "throughput": {
            "oracle": {
                "flights": 2,
                "flights_per_min": 12.0,
                "sim_s_per_wall_s": 6.0,
                "wall_ms_per_frame": 11.1,
                "statuses": {"arrived": 2},
            },
            "learned": {"skipped": "no weights"},
            "student": {"error": "the car is not visible from the goal pose | check"},
        },
    }
    md = table4(doc)
    assert (
        "| student | – | – | – | – | failed: the car is not visible from the goal pose / check |"
        in md
    )
    assert "| paper: NSER IBVS (≙ teacher_full) |" in md and "20.69" in md
    assert "| student | " in md and "8.0×" in md  # 80 / 10 ms
    assert "| oracle | 2 | 12.00 | 6.00 | 11.1 | arrived 2 |" in md


def test_a_failing_throughput_controller_is_recorded_and_the_others_run(tmp_path, monkeypatch):
    from hydra import compose, initialize_config_dir

    from nser import benchmark
    from nser.app import perf
    from nser.app.job import CONF_DIR
    from nser.core.errors import DataError

    def fake(kind, base, tp, out):
        if kind == "learned":
            raise DataError("the car is not visible from the goal pose")
        return {"flights": 1, "flights_per_min": 1.0, "sim_s_per_wall_s": 1.0}

    monkeypatch.setattr(perf, "time_flights", fake)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose(
            config_name="benchmark",
            overrides=["benchmark.isolate=false", "benchmark.throughput.flights=1"],
        )
    rows = benchmark.bench_throughput(cfg, tmp_path)
    assert list(rows) == ["oracle", "learned", "student"]
    assert rows["learned"] == {"error": "the car is not visible from the goal pose"}
    assert rows["student"]["flights"] == 1


@pytest.mark.slow
def test_benchmark_fast_paths_and_throughput(tmp_path):
    import json

    from conftest import run_job

    pytest.importorskip("openvino")
    out = tmp_path / "bench"
    r = run_job(
        "benchmark",
        "benchmark.evaluators=[teacher_roi_window,teacher_roi_openvino,student_fast_onnx_int8,"
        "student_fast_openvino]",
        "benchmark.trials=2",
        "benchmark.warmup=1",
        "benchmark.frames=2",
        "benchmark.isolate=false",
        "benchmark.weights.yolo_imgsz=320",
        "benchmark.calibration_frames=4",
        "benchmark.throughput.flights=1",
        "benchmark.throughput.timeout_s=2",
        "benchmark.throughput.controllers=[oracle,student]",
        "camera.width=320",
        "camera.height=180",
        f"hydra.run.dir={out}",
        timeout=1800,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads((out / "benchmark.json").read_text())
    ev = doc["evaluators"]
    assert ev["teacher_roi_window"]["window_hits"] == 4  # every timed frame tracked
    assert ev["teacher_roi_window"]["yolo_window_input"] == [160, 160]
    assert ev["teacher_roi_openvino"]["runtime"] == "openvino"
    assert ev["student_fast_onnx_int8"]["precision"] == "int8"
    tp = doc["throughput"]
    assert set(tp) == {"oracle", "student"} and tp["oracle"]["flights"] == 1
    assert tp["oracle"]["sim_s_per_wall_s"] > 0 and tp["student"]["frames"] > 0
    assert "| Closed loop |" in (out / "latency.md").read_text()
