"""The student's CPU runtimes: OpenVINO fp32 like torch, static int8 (calibrated, marked in the
file), and the controller's runtime / precision choice with clear errors."""

from __future__ import annotations

import sys

import lightning as L
import numpy as np
import pytest
import torch

from nser.core.errors import ConfigError, DataError
from nser.deploy.onnx import OnnxStudent, export_student_onnx, quantize_student_int8
from nser.models.student import StudentModule

BOUNDS = {"lo": [-21.0, -11.0, -30.0], "hi": [21.0, 11.0, 31.0]}


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("NSER_CACHE_DIR", str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def module() -> StudentModule:
    torch.manual_seed(0)
    return StudentModule(arch="student_fast", bounds=BOUNDS).eval()


@pytest.fixture(scope="module")
def exported(tmp_path_factory, module):
    return export_student_onnx(module, tmp_path_factory.mktemp("onnx") / "s.onnx")


def _frames(n: int, seed: int) -> list[np.ndarray]:
    """Smooth images (a student sees scenes, not noise: calibration ranges stay realistic)."""
    import cv2

    rng = np.random.default_rng(seed)
    return [
        cv2.resize(rng.integers(0, 256, (9, 16, 3), dtype=np.uint8), (160, 90)) for _ in range(n)
    ]


def _raw(student, frames):
    return np.array([student.predict_pcmd(f, rounded=False) for f in frames])


@pytest.mark.slow
def test_openvino_matches_torch(module, exported):
    pytest.importorskip("openvino")
    ov = OnnxStudent(exported, runtime="openvino", precision="fp32")
    assert ov.net.takes_rgb  # the uint8 frame is normalised inside OpenVINO's graph
    frames = _frames(3, 1)
    assert np.abs(_raw(ov, frames) - _raw(module, frames)).max() <= 1e-2  # PCMD units
    x = np.random.default_rng(0).standard_normal((2, 3, 224, 224)).astype(np.float32)
    with torch.inference_mode():
        ref = module.net(torch.from_numpy(x)).numpy()
    assert np.abs(ov.forward(x[:1]) - ref[:1]).max() <= 1e-4


@pytest.mark.slow
def test_int8_is_calibrated_and_marked(tmp_path, module, exported):
    q = quantize_student_int8(exported, tmp_path / "s.int8.onnx", _frames(8, 2))
    s = OnnxStudent(q)
    assert s.precision == "int8" and s.meta["calibration_frames"] == 8
    assert s.bounds.to_dict() == module.bounds.to_dict()
    held = _frames(4, 3)
    err = np.abs(_raw(s, held) - _raw(module, held)).max()
    assert err <= 3.0  # PCMD percent; an untrained net's outputs are small and noisy
    with pytest.raises(DataError, match="int8"):
        OnnxStudent(q, precision="fp32")
    with pytest.raises(DataError, match="export.precision=int8"):
        OnnxStudent(exported, precision="int8")
    if pytest.importorskip("openvino"):
        ov = OnnxStudent(q, runtime="openvino")
        assert np.abs(_raw(ov, held) - _raw(s, held)).max() <= 1.0


@pytest.fixture()
def checkpoint(tmp_path, module) -> str:
    path = tmp_path / "best.ckpt"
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
def test_controller_runtimes(checkpoint, exported, module, monkeypatch):
    from nser.flight.student_controller import StudentController

    frames = _frames(2, 4)
    ctrl = StudentController.from_config({"checkpoint": checkpoint, "runtime": "onnx"}, None)
    assert isinstance(ctrl.module, OnnxStudent) and ctrl.module.runtime == "onnx"
    assert np.abs(_raw(ctrl.module, frames) - _raw(module, frames)).max() <= 1e-2
    # exported once per checkpoint into the cache
    again = StudentController.from_config({"checkpoint": checkpoint, "runtime": "onnx"}, None)
    assert again.module.path == ctrl.module.path
    torch_ctrl = StudentController.from_config({"checkpoint": checkpoint}, None)
    assert isinstance(torch_ctrl.module, StudentModule)
    with pytest.raises(ConfigError, match="int8 runs under controller.runtime=onnx"):
        StudentController.from_config({"checkpoint": checkpoint, "precision": "int8"}, None)
    with pytest.raises(ConfigError, match="nser.export"):
        StudentController.from_config(
            {"checkpoint": checkpoint, "runtime": "onnx", "precision": "int8"}, None
        )
    with pytest.raises(ConfigError, match="runtime=onnx or openvino"):
        StudentController.from_config({"checkpoint": str(exported), "runtime": "torch"}, None)
    with pytest.raises(ConfigError, match="controller.runtime"):
        StudentController.from_config({"checkpoint": checkpoint, "runtime": "tflite"}, None)
    monkeypatch.setitem(sys.modules, "openvino", None)
    with pytest.raises(ConfigError, match=r"\[openvino\]"):
        StudentController.from_config({"checkpoint": checkpoint, "runtime": "openvino"}, None)


@pytest.mark.slow
def test_export_job_int8(tmp_path, checkpoint):
    import json

    from conftest import run_job

    out = tmp_path / "job"
    r = run_job(
        "export",
        f"ckpt={checkpoint}",
        f"export.output={out}/s.onnx",
        "export.precision=int8",
        "export.calibration_frames=4",
        "export.int8_tolerance=0.5",
        "camera.width=160",
        "camera.height=90",
        f"hydra.run.dir={out}",
    )
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["int8_onnx"].endswith("s.int8.onnx") and summary["calibration_frames"] == 4
    assert OnnxStudent(summary["int8_onnx"]).precision == "int8"
