"""Precision choice (nser.core.precision) and the bf16 student path."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nser.core import precision as P
from nser.core.errors import ConfigError
from nser.models.student import StudentModule


def test_train_precision_auto(monkeypatch):
    assert P.resolve_train_precision("32-true", "cpu") == "32-true"
    assert P.resolve_train_precision("bf16-mixed", "cpu") == "bf16-mixed"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(P, "native_bf16_cpu", lambda: True)
    assert P.resolve_train_precision("auto", "cpu") == "bf16-mixed"
    assert P.resolve_train_precision("auto", "auto") == "bf16-mixed"
    monkeypatch.setattr(P, "native_bf16_cpu", lambda: False)
    assert P.resolve_train_precision("auto", "cpu") == "32-true"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert P.resolve_train_precision("auto", "auto") == "16-mixed"
    assert P.resolve_train_precision("auto", "gpu") == "16-mixed"


def test_inference_precision(monkeypatch):
    monkeypatch.setattr(P, "native_bf16_cpu", lambda: True)
    assert P.resolve_inference_precision("auto", "cpu") == "bf16"
    assert P.resolve_inference_precision("auto", "cuda:0") == "fp32"
    assert P.resolve_inference_precision("fp32", "cpu") == "fp32"
    monkeypatch.setattr(P, "native_bf16_cpu", lambda: False)
    assert P.resolve_inference_precision("auto", "cpu") == "fp32"
    assert P.resolve_inference_precision("bf16", "cpu") == "bf16"  # asked for: emulated
    with pytest.raises(ConfigError, match="fp16.*'auto', 'fp32', 'bf16'"):
        P.resolve_inference_precision("fp16", "cpu")


def test_bf16_asked_for_on_a_cpu_that_emulates_it_is_warned_once(monkeypatch, caplog):
    P.warn_emulated_bf16.cache_clear()
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(P, "native_bf16_cpu", lambda: False)
    with caplog.at_level("WARNING", logger="nser"):
        assert P.resolve_train_precision("bf16-mixed", "cpu") == "bf16-mixed"
        assert P.resolve_train_precision("bf16-mixed", "cpu") == "bf16-mixed"
        assert P.resolve_inference_precision("bf16", "cpu") == "bf16"
    warned = [r.getMessage() for r in caplog.records if "emulated" in r.getMessage()]
    assert len(warned) == 2 and "trainer.precision=bf16-mixed" in warned[0]
    assert "trainer.precision=auto" in warned[0]
    P.warn_emulated_bf16.cache_clear()
    monkeypatch.setattr(P, "native_bf16_cpu", lambda: True)
    with caplog.at_level("WARNING", logger="nser"):
        caplog.clear()
        P.resolve_train_precision("bf16-mixed", "cpu")
    assert not caplog.records
    P.warn_emulated_bf16.cache_clear()


def test_student_bf16_matches_fp32():
    """bf16 + channels-last gives the fp32 integer commands within one PCMD unit."""
    torch.manual_seed(0)
    m = StudentModule(arch="student_fast", bounds="real").eval()
    with torch.no_grad():  # spread the untrained outputs over the whole tanh range
        m.net.head[-2].weight.mul_(40.0)
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (90, 160, 3), dtype=np.uint8) for _ in range(12)]
    ref0 = np.array([m.predict_pcmd(f) for f in frames])  # fp32, default layout
    assert m.set_inference_precision("fp32") == "fp32"
    ref = np.array([m.predict_pcmd(f) for f in frames])
    assert np.abs(ref - ref0).max() <= 1  # the layout changes the sums' order only
    assert np.abs(ref).max() >= 10  # the check is not about near-zero outputs
    assert m.set_inference_precision("bf16") == "bf16"
    assert m.net.stem[0].weight.is_contiguous(memory_format=torch.channels_last)
    got = np.array([m.predict_pcmd(f) for f in frames])
    assert got.dtype == np.int64 and np.abs(got - ref).max() <= 1
    m.set_inference_precision("fp32")
    assert np.array_equal(np.array([m.predict_pcmd(f) for f in frames]), ref)


def test_onnx_controller_rejects_bf16(tmp_path):
    from nser.flight.student_controller import StudentController

    fake = tmp_path / "s.onnx"
    fake.write_bytes(b"not read")
    with pytest.raises(ConfigError, match="controller.precision=bf16"):
        StudentController.from_config({"checkpoint": str(fake), "precision": "bf16"}, None)


def test_speedups_compare_bf16_like_for_like():
    from nser.app.perf import speedups

    res = {
        "teacher_full": {"avg_ms": 400.0},
        "student": {"avg_ms": 40.0},
        "teacher_full_bf16": {"avg_ms": 300.0},
        "student_bf16": {"avg_ms": 10.0},
    }
    s = speedups(res)
    assert s["student_vs_teacher_full"] == 10.0 and s["student_bf16_vs_teacher_full"] == 40.0
    assert s["student_bf16_vs_teacher_full_bf16"] == 30.0
    assert "student_vs_teacher_full_bf16" not in s


def test_yolo_mask_logits_are_float32_under_bf16_autocast():
    """The learned teacher's bf16 path: ultralytics runs under CPU autocast, which interpolates
    the prototype masks in bf16; numpy has no bf16, so a detection crashed the frame."""
    import torch

    from nser.perception.yolo import mask_logits

    proto, coeffs = torch.randn(32, 40, 64), torch.randn(2, 32)
    # a letterboxed frame, and a frame of the input's own size (the tracking window's crop)
    for frame_hw in ((90, 160), (160, 256)):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out = mask_logits(proto.bfloat16(), coeffs.bfloat16(), (160, 256), frame_hw)
        assert out.dtype == torch.float32 and tuple(out.shape) == (2, *frame_hw)
        assert out.numpy().shape == (2, *frame_hw)
