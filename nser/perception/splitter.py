"""Mask-splitter inference: (RGB frame, car mask) → part map 0 background / 1 front / 2 back.

Every mask pixel is front or back (the larger of the two logits wins inside the mask) and no
pixel outside the mask is either, so front ∪ back = mask exactly and the oriented box of the part
map is the box of the mask. Frames are prepared as the checkpoint was trained (``full``: the
frame, resized to the training ``full_size`` if one was set; ``roi``: a square crop around the
mask, resized to ``roi_size``), and the logits are resized back to the frame before the argmax.
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path

import cv2
import numpy as np
import torch

from nser.core.errors import ConfigError, DataError, check_choice
from nser.data.splitter_data import (
    INPUT_MODES,
    input_direction,
    paste_back,
    prepare_input,
    unwarp_roi,
)
from nser.geometry.obb import PART_BACK, PART_FRONT

TRAIN_HINT = "train one with `python -m nser.train experiment=splitter_sim`"


_UNCOMPUTED = -1.0e6  # logits outside a principal-axis ROI before they become -inf


class SplitterPredictor:
    """A trained :class:`~nser.models.splitter.SplitterModule` in eval mode on ``device``.

    ``mode`` overrides the checkpoint's input mode (``full`` | ``roi``); None keeps it.
    """

    def __init__(
        self, checkpoint_path: str | Path, device: str = "cpu", mode: str | None = None
    ) -> None:
        from nser.models.splitter import SplitterModule

        path = Path(checkpoint_path)
        if not path.is_file():
            raise DataError(
                f"mask splitter checkpoint {path} does not exist; {TRAIN_HINT} "
                "(its summary.json names the best checkpoint)."
            )
        try:
            # full unpickling: checkpoints are this project's own training outputs, and the
            # trainer's callback states do not all pass torch's weights_only allow-list
            module = SplitterModule.load_from_checkpoint(
                str(path), map_location=device, weights_only=False
            )
        except (KeyError, RuntimeError, TypeError, ValueError, EOFError, OSError) as exc:
            raise DataError(self._bad(path, exc)) from exc
        except (pickle.UnpicklingError, zipfile.BadZipFile) as exc:
            raise DataError(self._bad(path, exc)) from exc
        self._setup(module, device, mode)
        self.checkpoint_path: Path | None = path

    @classmethod
    def from_module(cls, module, device: str = "cpu", mode: str | None = None) -> SplitterPredictor:
        """Wrap an in-memory :class:`~nser.models.splitter.SplitterModule` (e.g. an untrained
        one, for timing: the cost of a forward pass does not depend on the weights)."""
        self = cls.__new__(cls)
        self._setup(module, device, mode)
        self.checkpoint_path = None
        return self

    def _setup(self, module, device: str, mode: str | None) -> None:
        if mode is not None:
            check_choice("perception.splitter_mode", mode, INPUT_MODES)
        hp = module.hparams
        self.mode: str = mode or hp.get("input_mode", "full")
        self.roi_size = int(hp.get("roi_size", 128))
        self.roi_margin = float(hp.get("roi_margin", 0.15))
        self.roi_align = str(hp.get("roi_align", "box"))  # checkpoints older than the option
        full_size = hp.get("full_size")
        self.full_size = None if full_size is None else tuple(int(v) for v in full_size)
        self.device = torch.device(device)
        self.module = module.to(self.device).eval()
        self.runtime, self.precision = "torch", "fp32"
        self._cpu = None  # a CpuNet when the runtime is onnx / openvino
        # told the car's nose on screen (model.context=told): predict() needs its direction
        self.told = str(hp.get("context", "none")) == "told"

    def set_runtime(
        self,
        runtime: str = "torch",
        precision: str = "fp32",
        frame_hw: tuple[int, int] | None = None,
    ) -> SplitterPredictor:
        """Run the network under ``runtime`` (``torch``, ``onnx``, ``openvino``) at
        ``precision`` (``fp32``; ``bf16``: torch autocast or OpenVINO's hint). The CPU runtimes
        take one fixed input size, exported once per weights to the export cache: the ROI side,
        the training ``full_size``, or else ``frame_hw`` (the frames' size)."""
        if self.told and runtime != "torch":
            raise ConfigError(
                f"perception.runtime={runtime}: the exported splitter takes the frame and mask "
                "only, and this one is told the car's heading (model.context=told); use "
                "perception.runtime=torch."
            )
        from nser.deploy.runtime import check_runtime

        check_runtime(runtime, precision, "perception.")
        if precision == "int8":
            raise ConfigError(
                "perception.precision=int8 is not built for the splitter; use fp32 or bf16."
            )
        self.runtime, self.precision, self._cpu = runtime, precision, None
        if runtime == "torch":
            return self
        if self.mode == "roi":
            hw = (self.roi_size, self.roi_size)
        else:
            hw = self.full_size or frame_hw
        if hw is None:
            raise ConfigError(
                f"perception.runtime={runtime} runs the full-frame splitter at one input size: "
                "give the frame size (frame_hw)."
            )
        self._cpu = _exported_splitter(
            self.module.net, tuple(int(v) for v in hw), runtime, precision
        )
        self._cpu_hw = tuple(int(v) for v in hw)
        return self

    @staticmethod
    def _bad(path: Path, exc: BaseException) -> str:
        return (
            f"{path} is not a mask splitter (SplitterModule) checkpoint "
            f"({type(exc).__name__}: {str(exc)[:200]}); {TRAIN_HINT}."
        )

    @property
    def params(self) -> int:
        return sum(p.numel() for p in self.module.net.parameters())

    def logits(
        self, rgb: np.ndarray, mask: np.ndarray, direction: np.ndarray | None = None
    ) -> np.ndarray:
        """Front/back logits H×W×2 (float32) at the frame's size; -inf where not computed
        (outside the ROI box). ``mask`` must be non-empty; ``direction``: the car's nose on
        screen (du, dv) in frame pixels, which a told splitter needs
        (:meth:`nser.data.splitter_data.NoseView.direction`)."""
        h, w = mask.shape
        if self.told and direction is None:
            raise ValueError(
                "this splitter is told the car's heading (model.context=told): give the car's "
                "nose direction on screen (NoseView.direction of the frame)"
            )
        x_rgb, x_mask, _, box = prepare_input(
            rgb,
            mask,
            self.mode,
            roi_size=self.roi_size,
            roi_margin=self.roi_margin,
            full_size=self.full_size,
            roi_align=self.roi_align,
        )
        image = torch.from_numpy(np.ascontiguousarray(x_rgb.transpose(2, 0, 1))).float() / 255.0
        m = torch.from_numpy(x_mask.astype(np.float32))[None]
        given = None
        if self.told:
            d = input_direction(direction, box, (h, w), x_mask.shape[:2])
            given = torch.from_numpy(d)[None].to(self.device)
        if self._cpu is not None and tuple(image.shape[1:]) == self._cpu_hw:
            out = self._cpu.run(torch.cat([image, m])[None].numpy())[0].transpose(1, 2, 0)
        else:
            from nser.core.precision import inference_autocast

            with torch.inference_mode(), inference_autocast(self.precision, str(self.device)):
                out = self.module(image[None].to(self.device), m[None].to(self.device), given)
            out = out[0].float().cpu().numpy().transpose(1, 2, 0)  # S×S×2
        if isinstance(box, np.ndarray):  # a principal-axis ROI; its border is a fill, not -inf:
            # bilinear sampling would mix -inf into the pixels next to it (NaN)
            lg = unwarp_roi(out, box, (h, w), cv2.INTER_LINEAR, fill=_UNCOMPUTED)
            lg[(lg < _UNCOMPUTED / 10).any(axis=-1)] = -np.inf
            return lg
        if box is not None:
            return paste_back(out, box, (h, w), cv2.INTER_LINEAR, fill=-np.inf)
        if out.shape[:2] != (h, w):
            out = cv2.resize(out, (w, h), interpolation=cv2.INTER_LINEAR)
        return out

    def predict(
        self, rgb: np.ndarray, mask: np.ndarray, direction: np.ndarray | None = None
    ) -> np.ndarray:
        """Part map uint8 H×W (0 / 1 front / 2 back) of an RGB uint8 H×W×3 frame and its car
        mask (bool or 0/255 H×W); an empty mask gives an all-background map. ``direction`` as
        in :meth:`logits`."""
        rgb = np.asarray(rgb)
        m = np.asarray(mask) > 0
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[:2] != m.shape:
            raise ValueError(
                f"predict needs an RGB frame H×W×3 and a mask H×W of the same size, got "
                f"{rgb.shape} and {m.shape}"
            )
        parts = np.zeros(m.shape, np.uint8)
        if not m.any():
            return parts
        lg = self.logits(rgb, m, direction)
        front = lg[..., 0] >= lg[..., 1]
        parts[m & front] = PART_FRONT
        parts[m & ~front] = PART_BACK
        return parts

    __call__ = predict


def _exported_splitter(net: torch.nn.Module, hw: tuple[int, int], runtime: str, precision: str):
    """The splitter network as an ONNX graph at input 1×4×H×W (cached by its weights), compiled
    for ``runtime``."""
    import hashlib

    from nser.deploy.runtime import CpuNet, cache_dir, export_onnx

    h = hashlib.sha1(repr(hw).encode())
    for k, v in net.state_dict().items():
        h.update(k.encode())
        h.update(v.detach().cpu().float().numpy().tobytes())
    path = cache_dir() / f"splitter-{h.hexdigest()[:16]}.onnx"
    if not path.is_file():
        import copy

        cpu_net = copy.deepcopy(net).float().eval().cpu().to(memory_format=torch.contiguous_format)
        export_onnx(cpu_net, (torch.zeros(1, 4, *hw),), path, ["x"], ["logits"])
    return CpuNet(path, runtime, precision)
