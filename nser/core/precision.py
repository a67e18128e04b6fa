"""Numeric precision: the one place that decides fp32 or bf16, for training and for inference.

Why: on CPUs with native bfloat16 (Intel AMX / AVX512-BF16, e.g. Sapphire Rapids), oneDNN runs
the student's convolutions ≈ 3× faster in bf16 than in fp32 (training step and batch-1
inference, measured by ``python -m nser.benchmark``), with outputs within ≈ 1e-2 of fp32's. On
CPUs without it bf16 is emulated and slower, so ``auto`` picks it only where it is native.

Training precisions are Lightning's strings (``32-true``, ``bf16-mixed``, ``16-mixed``, …) plus
``auto``; inference precisions are ``fp32``, ``bf16`` or ``auto``.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from functools import cache, lru_cache

import torch

from nser.core.errors import ConfigError

INFERENCE_PRECISIONS = ("auto", "fp32", "bf16")

log = logging.getLogger("nser")


@lru_cache(maxsize=1)
def native_bf16_cpu() -> bool:
    """Whether this CPU computes bfloat16 natively (AMX tiles or AVX512-BF16)."""
    cpu = getattr(torch, "cpu", None)
    for probe in ("_is_amx_tile_supported", "_is_avx512_bf16_supported"):
        fn = getattr(cpu, probe, None)
        try:
            if fn is not None and fn():
                return True
        except RuntimeError:  # pragma: no cover - probes of exotic builds
            continue
    return False


@cache
def warn_emulated_bf16(key: str, value: str) -> bool:
    """Warn (once per key and value) that bf16 was asked for on a CPU that emulates it: it runs,
    but far slower than fp32 (a training step of the paper's student, batch 16 at 224², took
    125 s in bf16 autocast against 5.4 s in fp32 on a 2-core AMD EPYC with AVX2: the
    convolutions fall back to a reference GEMM). True when it warned."""
    if native_bf16_cpu():
        return False
    log.warning(
        "%s=%s on a CPU without native bf16 (no AMX / AVX512-BF16): bf16 is emulated here and "
        "runs many times slower than fp32; set %s=auto to use bf16 only where it is native.",
        key,
        value,
        key,
    )
    return True


def _uses_cuda(accelerator: str) -> bool:
    return accelerator in ("gpu", "cuda") or (accelerator == "auto" and torch.cuda.is_available())


def resolve_train_precision(precision: str | int, accelerator: str = "cpu") -> str:
    """Lightning precision for ``trainer.precision``; ``auto``: ``16-mixed`` on CUDA,
    ``bf16-mixed`` on a CPU with native bf16, ``32-true`` otherwise."""
    value = str(precision)
    if value != "auto":
        if value.startswith("bf16") and not _uses_cuda(str(accelerator)):
            warn_emulated_bf16("trainer.precision", value)
        return value
    if _uses_cuda(str(accelerator)):
        return "16-mixed"
    return "bf16-mixed" if native_bf16_cpu() else "32-true"


def resolve_inference_precision(precision: str, device: str = "cpu", key: str = "precision") -> str:
    """``fp32`` or ``bf16`` for running a network at batch 1; ``auto``: bf16 on a CPU with
    native bf16 (fp32 on CUDA, where batch-1 latency is launch-bound, and elsewhere); ``key``:
    the config key named in the warning an emulated bf16 gets."""
    value = str(precision)
    if value not in INFERENCE_PRECISIONS:
        raise ConfigError(
            f"precision={value!r} is not one of {list(INFERENCE_PRECISIONS)} "
            "(e.g. controller.precision=fp32)."
        )
    if value != "auto":
        if value == "bf16" and str(device).startswith("cpu"):
            warn_emulated_bf16(key, value)
        return value
    return "bf16" if str(device).startswith("cpu") and native_bf16_cpu() else "fp32"


@contextlib.contextmanager
def inference_autocast(precision: str, device: str = "cpu") -> Iterator[None]:
    """Autocast for a resolved inference precision (a no-op for ``fp32``)."""
    if precision == "bf16":
        kind = "cuda" if str(device).startswith("cuda") else "cpu"
        with torch.autocast(kind, dtype=torch.bfloat16):
            yield
    else:
        yield
