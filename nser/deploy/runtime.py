"""CPU inference runtimes for the project's networks: one ONNX graph, run by onnxruntime or OpenVINO.

Why: at batch 1 on a laptop CPU, torch eager leaves much of the machine unused; the runtimes made
for CPUs fuse the graph and pick the CPU's fastest kernels (OpenVINO: AVX-512 / AMX, bf16 where
the CPU has it natively). Precisions:

- ``fp32`` — both runtimes;
- ``bf16`` — OpenVINO's inference-precision hint (native bf16 CPUs only; onnxruntime has no
  bf16 CPU kernels, so it is refused there);
- ``int8`` — a graph quantised statically by onnxruntime (QDQ, calibrated on twin frames:
  :func:`quantize_int8`); both runtimes execute it.

``torch`` is the third runtime everywhere a runtime is chosen (``perception.runtime``,
``controller.runtime``); it needs nothing from this module.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from nser.core.errors import ConfigError, DataError, check_choice
from nser.core.io import atomic_write_bytes

RUNTIMES = ("torch", "onnx", "openvino")
PRECISIONS = ("fp32", "bf16", "int8")
OPSET = 18


def require_onnx() -> None:
    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError as exc:
        raise ConfigError(
            f"the ONNX runtime needs the packages onnx, onnxscript and onnxruntime ({exc}), "
            'which the `onnx` extra brings: `pip install -e ".[onnx]"` (`.[dev]` includes it). '
            "They cannot go into the drone environment (parrot-olympe pins protobuf 3.19.4): "
            "run torch there (runtime=torch)."
        ) from exc


def require_openvino() -> None:
    try:
        import openvino  # noqa: F401
    except ImportError as exc:
        raise ConfigError(
            f"runtime=openvino needs the package openvino ({exc}), which the `openvino` extra "
            'brings: `pip install -e ".[openvino]"`; or choose runtime=onnx or runtime=torch.'
        ) from exc


def check_runtime(runtime: str, precision: str, prefix: str = "") -> None:
    """A clear error for an unknown runtime or precision, a pair that cannot run, or a runtime
    whose packages are missing (``prefix``: the config group in the messages, e.g.
    ``"controller."``)."""
    check_choice(f"{prefix}runtime", runtime, RUNTIMES)
    check_choice(f"{prefix}precision", precision, PRECISIONS)
    if runtime == "onnx" and precision == "bf16":
        raise ConfigError(
            f"{prefix}precision=bf16 with {prefix}runtime=onnx: onnxruntime has no bf16 CPU "
            f"kernels; use {prefix}runtime=openvino (bf16 hint) or torch (bf16 autocast)."
        )
    if runtime == "torch" and precision == "int8":
        raise ConfigError(
            f"{prefix}precision=int8 runs under {prefix}runtime=onnx or openvino (a statically "
            "quantised ONNX graph); torch runs fp32 or bf16."
        )
    if runtime == "openvino":
        require_openvino()
    if runtime in ("onnx", "openvino"):
        require_onnx()


def export_onnx(
    net: Any,
    inputs: Sequence[Any],
    path: str | os.PathLike,
    input_names: Sequence[str],
    output_names: Sequence[str],
    dynamic_batch: bool = False,
    metadata: dict[str, str] | None = None,
) -> Path:
    """A torch module as an ONNX file (opset 18, torch's dynamo exporter; atomic write), with
    fixed input shapes unless ``dynamic_batch``."""
    require_onnx()
    import onnx
    import torch

    path = Path(path)
    for name in ("onnx_ir", "onnxscript", "torch.onnx"):
        logging.getLogger(name).setLevel(logging.WARNING)
    dyn = None
    if dynamic_batch:
        import inspect

        arg_names = list(inspect.signature(net.forward).parameters)[: len(inputs)]
        dyn = {a: {0: torch.export.Dim("batch")} for a in arg_names}
    with contextlib.redirect_stdout(io.StringIO()):  # the exporter prints its progress
        program = torch.onnx.export(
            net,
            tuple(inputs),
            input_names=list(input_names),
            output_names=list(output_names),
            opset_version=OPSET,
            dynamo=True,
            dynamic_shapes=dyn,
            verbose=False,
        )
    model = program.model_proto
    for k, v in (metadata or {}).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.checker.check_model(model)
    atomic_write_bytes(path, model.SerializeToString())
    return path


def onnx_metadata(path: str | os.PathLike) -> dict[str, str]:
    """The ``metadata_props`` of an ONNX file (read without its weights' external data)."""
    require_onnx()
    import onnx

    try:
        model = onnx.load(str(path), load_external_data=False)
    except Exception as exc:  # noqa: BLE001 - onnx raises its own exception types
        raise DataError(f"{path} is not a readable ONNX model ({exc}).") from exc
    return {p.key: p.value for p in model.metadata_props}


class CpuNet:
    """An ONNX graph compiled for the CPU: ``run(*arrays)`` → the first output (numpy).

    ``rgb_input=(mean, std)`` (OpenVINO only, a graph with one NCHW float input): the compiled
    graph takes the RGB uint8 batch (N, H, W, 3) itself and normalises it, ``(x / 255 − mean) /
    std`` per channel, inside the graph (OpenVINO's PrePostProcessor, folded into the first
    layer), which saves the numpy conversion a frame; :attr:`takes_rgb` says whether it does.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        runtime: str = "onnx",
        precision: str = "fp32",
        threads: int | None = None,
        rgb_input: tuple[Sequence[float], Sequence[float]] | None = None,
    ) -> None:
        check_runtime(runtime, precision)
        if runtime == "torch":
            raise ConfigError("CpuNet runs ONNX graphs: runtime must be onnx or openvino.")
        self.path, self.runtime, self.precision = Path(path), runtime, precision
        self.takes_rgb = rgb_input is not None and runtime == "openvino"
        if not self.path.is_file():
            raise DataError(f"ONNX model {self.path} does not exist.")
        if runtime == "onnx":
            import onnxruntime as ort

            opts = ort.SessionOptions()
            if threads:
                opts.intra_op_num_threads = int(threads)
            try:
                self._session = ort.InferenceSession(
                    str(self.path), opts, providers=["CPUExecutionProvider"]
                )
            except Exception as exc:  # noqa: BLE001 - onnxruntime raises its own types
                raise DataError(f"{self.path} is not a readable ONNX model ({exc}).") from exc
            self.input_names = [i.name for i in self._session.get_inputs()]
        else:
            import openvino as ov

            core = ov.Core()
            config: dict[str, Any] = {
                "PERFORMANCE_HINT": "LATENCY",
                # bf16 only when asked: OpenVINO would otherwise pick it by itself on AMX CPUs
                "INFERENCE_PRECISION_HINT": "bf16" if precision == "bf16" else "f32",
            }
            if threads:
                config["INFERENCE_NUM_THREADS"] = int(threads)
            try:
                model = core.read_model(str(self.path))
                if self.takes_rgb:
                    model = _rgb_preprocessing(model, *rgb_input)
                compiled = core.compile_model(model, "CPU", config)
            except Exception as exc:  # noqa: BLE001 - OpenVINO raises its own types
                raise DataError(f"OpenVINO cannot compile {self.path} ({exc}).") from exc
            self._request = compiled.create_infer_request()
            self.input_names = [i.get_any_name() for i in compiled.inputs]

    def run(self, *arrays: np.ndarray) -> np.ndarray:
        dtype = np.uint8 if self.takes_rgb else np.float32
        xs = [np.ascontiguousarray(a, dtype) for a in arrays]
        if self.runtime == "onnx":
            return self._session.run(None, dict(zip(self.input_names, xs, strict=True)))[0]
        self._request.infer(xs)
        return np.array(self._request.get_output_tensor(0).data)


def _rgb_preprocessing(model: Any, mean: Sequence[float], std: Sequence[float]) -> Any:
    """An OpenVINO model of one NCHW float input → the same model taking RGB uint8 NHWC."""
    import openvino as ov
    from openvino.preprocess import PrePostProcessor

    ppp = PrePostProcessor(model)
    ppp.input().tensor().set_element_type(ov.Type.u8).set_layout(ov.Layout("NHWC"))
    ppp.input().model().set_layout(ov.Layout("NCHW"))
    ppp.input().preprocess().convert_element_type(ov.Type.f32).mean(
        [255.0 * float(m) for m in mean]
    ).scale([255.0 * float(s) for s in std])
    return ppp.build()


class _Calibration:
    """onnxruntime's calibration reader over a list of input feeds."""

    def __init__(self, feeds: Iterable[dict[str, np.ndarray]]) -> None:
        self._it = iter(list(feeds))

    def get_next(self) -> dict[str, np.ndarray] | None:
        return next(self._it, None)

    def rewind(self) -> None:  # pragma: no cover - not called by the MinMax calibrator
        pass


def quantize_int8(
    src: str | os.PathLike, dst: str | os.PathLike, feeds: Sequence[dict[str, np.ndarray]]
) -> Path:
    """Static int8 quantisation (QDQ, per-channel weights, MinMax activations calibrated on
    ``feeds``) of the ONNX graph ``src`` into ``dst``; the metadata is kept."""
    require_onnx()
    import onnx
    from onnxruntime.quantization import (
        CalibrationDataReader,
        QuantFormat,
        QuantType,
        quantize_static,
    )
    from onnxruntime.quantization.shape_inference import quant_pre_process

    if not feeds:
        raise ValueError("int8 calibration needs at least one input")
    reader = type("Reader", (_Calibration, CalibrationDataReader), {})(feeds)
    dst = Path(dst)
    pre = dst.with_suffix(".pre.onnx")
    tmp = dst.with_suffix(f".tmp{os.getpid()}.onnx")
    try:
        quant_pre_process(str(src), str(pre), skip_symbolic_shape=True)
        quantize_static(
            str(pre),
            str(tmp),
            reader,
            quant_format=QuantFormat.QDQ,
            per_channel=True,
            activation_type=QuantType.QInt8,
            weight_type=QuantType.QInt8,
        )
        model = onnx.load(str(tmp))
        del model.metadata_props[:]
        for k, v in onnx_metadata(src).items():
            entry = model.metadata_props.add()
            entry.key, entry.value = k, v
        atomic_write_bytes(dst, model.SerializeToString())
    finally:
        pre.unlink(missing_ok=True)
        tmp.unlink(missing_ok=True)
    return dst


def cache_dir() -> Path:
    """Where graphs exported on the fly live (``$NSER_CACHE_DIR`` or ``~/.cache/nser``)."""
    from nser._offline import cache_root

    path = cache_root() / "exports"
    path.mkdir(parents=True, exist_ok=True)
    return path


def file_key(path: str | os.PathLike | None, *tags: Any) -> str:
    """A short content hash of a weights file (None: an untrained network) and ``tags``: the
    name of its exported graph in :func:`cache_dir`, so a changed file is exported anew."""
    import hashlib

    h = hashlib.sha1()
    if path is not None:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    h.update(repr(tags).encode())
    return h.hexdigest()[:16]
