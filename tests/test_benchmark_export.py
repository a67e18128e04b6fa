"""The student's ONNX export (parity with torch) and the latency benchmark (paper Table 4)."""

from __future__ import annotations

import json

import lightning as L
import numpy as np
import pytest
import torch
from conftest import run_job

from nser.core.errors import DataError
from nser.deploy.onnx import OnnxStudent, export_student_onnx
from nser.models.student import StudentModule

BOUNDS = {"lo": [-21.0, -11.0, -30.0], "hi": [21.0, 11.0, 31.0]}


@pytest.fixture(scope="module")
def module() -> StudentModule:
    torch.manual_seed(0)
    m = StudentModule(arch="student_fast", bounds=BOUNDS).eval()
    # non-trivial batch-norm statistics, so that eval-mode BN is really exercised by the export
    for bn in m.modules():
        if isinstance(bn, torch.nn.BatchNorm2d):
            bn.running_mean.uniform_(-0.2, 0.2)
            bn.running_var.uniform_(0.5, 1.5)
    return m


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory, module) -> str:
    """A checkpoint as Lightning writes it (state dict + hyper-parameters)."""
    path = tmp_path_factory.mktemp("ckpt") / "best.ckpt"
    torch.save(
        {
            "state_dict": module.state_dict(),
            "hyper_parameters": dict(module.hparams),
            "pytorch-lightning_version": L.__version__,
        },
        path,
    )
    return str(path)


@pytest.mark.slow
def test_onnx_matches_torch(tmp_path, module):
    path = export_student_onnx(module, tmp_path / "s.onnx")
    assert path.is_file() and not list(tmp_path.glob("*.tmp"))  # written atomically
    onnx_student = OnnxStudent(path)
    assert onnx_student.bounds.to_dict() == module.bounds.to_dict()
    x = np.random.default_rng(1).standard_normal((3, 3, 224, 224)).astype(np.float32)
    with torch.inference_mode():
        ref = module.net(torch.from_numpy(x)).numpy()
    out = onnx_student.forward(x)  # dynamic batch axis: 3 frames at once
    assert out.shape == (3, 3)
    assert np.abs(out - ref).max() <= 1e-4
    rng = np.random.default_rng(2)
    for _ in range(4):
        rgb = rng.integers(0, 256, (90, 160, 3), dtype=np.uint8)
        np.testing.assert_array_equal(onnx_student.predict_pcmd(rgb), module.predict_pcmd(rgb))


def test_onnx_errors_name_the_file(tmp_path):
    with pytest.raises(DataError, match="nser.export"):
        OnnxStudent(tmp_path / "missing.onnx")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(DataError, match="bad.onnx"):
        OnnxStudent(bad)


def test_export_job_and_onnx_controller(tmp_path, checkpoint):
    out = tmp_path / "job"
    r = run_job(
        "export", f"ckpt={checkpoint}", f"export.output={out}/s.onnx", f"hydra.run.dir={out}"
    )
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["max_abs_error"] <= 1e-4
    from nser.flight.student_controller import StudentController
    from nser.perception.base import Observation

    ctrl = StudentController.from_config({"checkpoint": f"{out}/s.onnx"}, None)
    d = ctrl(Observation(0.0, np.zeros((90, 160, 3), np.uint8)))
    assert d.pcmd.shape == (3,) and np.all(np.abs(d.pcmd) <= 100)

    r = run_job("export", f"hydra.run.dir={tmp_path / 'none'}")
    assert r.returncode == 2 and "ckpt is not set" in r.stderr


def test_latency_benchmark(tmp_path):
    out = tmp_path / "bench"
    r = run_job(
        "benchmark",
        "benchmark.evaluators=[teacher_roi,teacher_oracle,student_fast,student_fast_onnx,student_fast_bf16]",
        "benchmark.trials=2",
        "benchmark.warmup=1",
        "benchmark.frames=2",
        "benchmark.isolate=false",
        "benchmark.weights.yolo_imgsz=320",
        "camera.width=320",
        "camera.height=180",
        f"hydra.run.dir={out}",
    )
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads((out / "benchmark.json").read_text())
    assert doc["mode"] == "latency" and doc["trials"] == 2 and len(doc["frames"]) == 2
    assert doc["machine"]["cpu_count"] >= 1
    ev = doc["evaluators"]
    assert set(ev) >= {"teacher_roi", "teacher_oracle", "student_fast", "student_fast_onnx"}
    for name, res in ev.items():
        for key in ("avg_ms", "std_ms", "median_ms", "min_ms", "max_ms", "fps", "params", "gflops"):
            assert key in res, (name, key)
        assert res["n"] == 4 and res["min_ms"] <= res["median_ms"] <= res["max_ms"]
        assert res["peak_rss_mb"] > 0
    assert ev["student_fast"]["params"] == 454_219
    assert (
        ev["student_fast"]["precision"] == "fp32" and ev["student_fast_bf16"]["precision"] == "bf16"
    )
    assert ev["teacher_oracle"]["params"] == 0
    # the untrained YOLO finds nothing: the ROI teacher split the true mask on every timed frame
    assert ev["teacher_roi"]["mask_fallbacks"] == ev["teacher_roi"]["frames_timed"] == 4
    assert ev["teacher_roi"]["splitter_mode"] == "roi" and ev["teacher_roi"]["splitter_params"] > 0
    assert "| student_fast_onnx |" in (out / "latency.md").read_text()
    if "cuda" not in doc["skipped_devices"]:
        assert any(k.endswith("@cuda") for k in ev)


def test_benchmark_rejects_unknown_evaluator(tmp_path):
    r = run_job("benchmark", "benchmark.evaluators=[teacher_fast]", f"hydra.run.dir={tmp_path}")
    assert r.returncode == 2 and "teacher_fast" in r.stderr and "teacher_full" in r.stderr
