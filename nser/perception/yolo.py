"""YOLO11n-seg through ultralytics: the model builder (offline) and the inference wrapper the
teacher uses (confidence gate 0.75, best instance, full-resolution mask,
its boundary refined on the frame's edges by a guided filter or redrawn by a trained refiner:
:mod:`nser.perception.refine`).
The best instance is the most confident one, or, when the caller knows where the car last was
(the tracking window's full-frame search), the one nearest that box: a car-like patch of the
floor that outscores the car elsewhere in the frame does not take the flight. With no last box
(a first frame, after a loss, a single frame) and the car's size given (``perception.footprint``)
the confidence is weighed against each instance's size on the ground
(:mod:`nser.geometry.footprint`).

Models are built from ``yolo11n-seg.yaml`` (no pretrained weights exist offline) or from a
``.pt`` file the user gives; a ``.pt`` name that is not on disk is refused before ultralytics can
try to download it.
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from nser._offline import disable_ultralytics_sync, ensure_offline
from nser.core.errors import ConfigError, DataError
from nser.data.runs import mask_polygon
from nser.geometry.footprint import FOOTPRINT_SIGMA, GroundView, ground_area, size_penalty
from nser.perception.refine import REFINE_EPS, REFINE_RADIUS, NetRefiner, refine_mask

if TYPE_CHECKING:  # torch is imported lazily: the wrapper loads ultralytics only when used
    import torch

log = logging.getLogger(__name__)

CONF_GATE = 0.75  # a detection counts only at confidence ≥ 0.75 (docs/design.md)
ARCH_YAML = "yolo11n-seg.yaml"


def build_yolo(weights: str | None):
    """An ultralytics YOLO from the architecture yaml or a .pt on disk (never a download)."""
    import torch

    ensure_offline()
    threads = torch.get_num_threads()
    import ultralytics.utils.torch_utils as torch_utils
    from ultralytics import YOLO

    # ultralytics' select_device() sets torch's threads to cores − 1 at every predict/train setup
    # (1 on a 2-core machine, which then also slows the splitter and student after it): keep the
    # process's own thread count (all cores, or a worker's share)
    torch_utils.NUM_THREADS = threads

    disable_ultralytics_sync()
    if not weights or str(weights).endswith((".yaml", ".yml")):
        return YOLO(weights or ARCH_YAML, task="segment")
    p = Path(weights)
    if not p.is_file():
        raise DataError(
            f"YOLO weights {p} do not exist (nothing is downloaded). Train them with "
            "`python -m nser.train experiment=yolo_sim`, or give the path of a .pt you have."
        )
    return YOLO(str(p), task="segment")


def letterbox_hw(frame_hw: tuple[int, int], imgsz: int, stride: int = 32) -> tuple[int, int]:
    """The network input (h, w) of a frame at ``imgsz``: its long side scaled to ``imgsz``, each
    side padded to a multiple of the stride (ultralytics' minimal rectangular letterbox)."""
    h, w = frame_hw
    s = imgsz / max(h, w)
    return math.ceil(h * s / stride) * stride, math.ceil(w * s / stride) * stride


_OPENVINO_MODELS: list = []  # see YoloSegmenter._warm


def exported_yolo(weights: str | None, runtime: str, input_hw: tuple[int, int]) -> Path:
    """YOLO exported by ultralytics for a CPU runtime (``onnx``: a .onnx file; ``openvino``: an
    IR folder), fixed batch 1 and input ``input_hw``, fp32 weights; made once per weights file
    and shape in the export cache (:func:`nser.deploy.runtime.cache_dir`)."""
    import os
    import shutil

    from nser.deploy.runtime import cache_dir, file_key

    trained = bool(weights) and not str(weights).endswith((".yaml", ".yml"))
    key = file_key(
        weights if trained else None, "yolo", str(weights or ARCH_YAML), runtime, input_hw
    )
    name = f"yolo-{key}"
    target = cache_dir() / (f"{name}.onnx" if runtime == "onnx" else f"{name}_openvino_model")
    if target.exists():
        return target
    tmp = cache_dir() / f"tmp-{name}-{os.getpid()}"
    tmp.mkdir(parents=True, exist_ok=True)
    try:
        pt = tmp / f"{name}.pt"
        build_yolo(weights).save(str(pt))
        from ultralytics import YOLO

        kw = {"simplify": False} if runtime == "onnx" else {}
        out = YOLO(str(pt), task="segment").export(
            format=runtime,
            imgsz=list(input_hw),
            dynamic=False,
            half=False,
            batch=1,
            device="cpu",
            verbose=False,
            **kw,
        )
        os.replace(out, target)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return target


def pick_instance(
    boxes: np.ndarray,
    confidences: np.ndarray,
    near: tuple[float, ...] | None = None,
    size_penalty: np.ndarray | None = None,
) -> int:
    """Index of the instance to follow among ``boxes`` (N, 4) xyxy above the gate: with
    ``near`` (the last box, xyxy) the one whose centre lies nearest its centre (confidence
    breaks a tie); else the most confident, or with ``size_penalty`` (N,) (the car's size
    prior, :func:`nser.geometry.footprint.size_penalty`) the best log-confidence less the
    penalty. Where no instance has a finite penalty the prior is not used."""
    conf = np.asarray(confidences, float).reshape(-1)
    if near is None and size_penalty is not None and len(conf) > 1:
        pen = np.asarray(size_penalty, float).reshape(-1)
        if np.isfinite(pen).any():
            return int(np.argmax(np.log(np.maximum(conf, 1e-9)) - pen))
    if near is None or len(conf) < 2:
        return int(np.argmax(conf))
    b = np.asarray(boxes, float).reshape(-1, 4)
    n = np.asarray(near, float).reshape(4)
    d = np.hypot((b[:, 0] + b[:, 2] - n[0] - n[2]) / 2, (b[:, 1] + b[:, 3] - n[1] - n[3]) / 2)
    return int(np.lexsort((-conf, d))[0])


@dataclass
class Segmentation:
    mask: np.ndarray  # (H, W) bool at the frame's resolution
    confidence: float
    polygon: np.ndarray  # (N, 2) pixel coordinates
    raw_mask: np.ndarray | None = None  # ultralytics' own mask (before refinement), when refined


def mask_logits(
    proto: torch.Tensor,
    coeffs: torch.Tensor,
    input_hw: tuple[int, int],
    frame_hw: tuple[int, int],
) -> torch.Tensor:
    """(N, H, W) float mask logits at the frame's resolution from YOLO-seg prototypes
    (C, h, w) and instance coefficients (N, C): upsampled to the letterboxed input size, the
    padding cut off, resized to the frame (ultralytics thresholds the same logits at 0)."""
    import torch.nn.functional as F
    from ultralytics.utils import ops

    c, mh, mw = proto.shape
    x = (coeffs.float() @ proto.float().view(c, -1)).view(1, -1, mh, mw)
    x = F.interpolate(x, size=tuple(input_hw), mode="bilinear", align_corners=False)
    # float32 also under bf16 autocast (which runs the interpolation in bf16): numpy has no bf16
    return ops.scale_masks(x, tuple(frame_hw))[0].float()


@functools.cache
def _logits_predictor():
    """ultralytics' segmentation predictor that also keeps each result's full-resolution mask
    logits (``result.mask_logits``, (N, H, W)), which its binary masks throw away. One class
    for the process: ultralytics rebuilds its predictor whenever it is given a different one."""
    import torch
    from ultralytics.engine.results import Results
    from ultralytics.models.yolo.segment.predict import SegmentationPredictor
    from ultralytics.utils import ops

    class LogitsPredictor(SegmentationPredictor):
        def construct_result(self, pred, img, orig_img, img_path, proto):
            if pred.shape[0] == 0 or not self.args.retina_masks:
                return super().construct_result(pred, img, orig_img, img_path, proto)
            pred[:, :4] = ops.scale_boxes(img.shape[2:], pred[:, :4], orig_img.shape)
            logits = mask_logits(proto, pred[:, 6:], img.shape[2:], orig_img.shape[:2])
            masks = ops.crop_mask((logits > 0).to(torch.uint8), pred[:, :4])
            keep = masks.amax((-2, -1)) > 0
            pred, masks, logits = pred[keep], masks[keep], logits[keep]
            r = Results(
                orig_img, path=img_path, names=self.model.names, boxes=pred[:, :6], masks=masks
            )
            r.mask_logits = logits
            return r

    return LogitsPredictor


class YoloSegmenter:
    """Car segmentation of RGB frames: best instance above the confidence gate, or None."""

    def __init__(
        self,
        weights: str,
        imgsz: int = 640,
        conf: float = CONF_GATE,
        device: str = "cpu",
        refine_radius: int = REFINE_RADIUS,
        refine_eps: float = REFINE_EPS,
        runtime: str = "torch",
        precision: str = "fp32",
        input_hw: tuple[int, int] | None = None,
        footprint_m2: float | None = None,
        footprint_sigma: float = FOOTPRINT_SIGMA,
        refiner: NetRefiner | None = None,
    ) -> None:
        """``runtime``: ``torch``, or ``onnx`` / ``openvino`` (exported once, fixed input
        ``input_hw``, which those need: :func:`letterbox_hw` of the frames); ``precision``:
        ``fp32`` or ``bf16`` (torch autocast; OpenVINO's precision hint); ``footprint_m2``: the
        car's seen area on the ground, the size prior of a search given the frame's
        :class:`~nser.geometry.footprint.GroundView` (None: no prior); ``refiner``: a learned
        mask refiner, used in place of the guided filter (None: the filter, ``refine_radius``)."""
        if footprint_m2 is not None and not (
            float(footprint_m2) > 0 and math.isfinite(float(footprint_m2))
        ):
            raise ConfigError(
                f"perception.footprint.area_m2={footprint_m2!r} must be a positive area in m² "
                "(the goal capture logs the car's), or null for no size prior."
            )
        if not float(footprint_sigma) > 0:
            raise ConfigError(f"perception.footprint.sigma={footprint_sigma!r} must be > 0.")
        self.footprint = None if footprint_m2 is None else float(footprint_m2)
        self.footprint_sigma = float(footprint_sigma)
        if not (isinstance(refine_radius, int) and refine_radius >= 0):
            raise ConfigError(
                f"mask_refine.radius={refine_radius!r} must be an integer >= 0 (0: no refinement)."
            )
        if not float(refine_eps) > 0:
            raise ConfigError(f"mask_refine.eps={refine_eps!r} must be > 0.")
        from nser.deploy.runtime import check_runtime

        check_runtime(runtime, precision, "perception.")
        if precision == "int8":
            raise ConfigError(
                "perception.precision=int8 is not built for YOLO (it needs calibrated "
                "quantisation of its detection head); use fp32 or bf16."
            )
        self.runtime, self.precision = runtime, precision
        self.refine_radius, self.refine_eps = int(refine_radius), float(refine_eps)
        self.refiner = refiner
        self.imgsz, self.conf, self.device = int(imgsz), float(conf), device
        if runtime == "torch":
            self.model = build_yolo(weights)
        else:
            if input_hw is None:
                raise ConfigError(
                    f"perception.runtime={runtime} needs the network's fixed input size "
                    "(input_hw: letterbox_hw of the frame size)."
                )
            from ultralytics import YOLO

            ensure_offline()
            disable_ultralytics_sync()
            self.imgsz = tuple(int(v) for v in input_hw)
            self.model = YOLO(str(exported_yolo(weights, runtime, self.imgsz)), task="segment")
            self._warm()
        names = getattr(self.model, "names", None) or {}
        if self.model.task != "segment":
            raise DataError(
                f"YOLO weights {weights} are a {self.model.task} model, not a segmentation model; train one with `python -m nser.train experiment=yolo_sim`."
            )
        self.names = names

    @property
    def refines(self) -> bool:
        """Whether ultralytics' mask is redrawn (learned refiner or guided filter)."""
        return self.refiner is not None or self.refine_radius > 0

    def _predict(self, bgr: np.ndarray):
        from nser.core.precision import inference_autocast

        prec = self.precision if self.runtime == "torch" else "fp32"
        with inference_autocast(prec, self.device):
            return self.model.predict(
                bgr,
                imgsz=self.imgsz,
                conf=self.conf,
                retina_masks=True,
                verbose=False,
                device=self.device,
                predictor=_logits_predictor() if self.refines else None,
            )[0]

    def _warm(self) -> None:
        """Set up ultralytics' predictor; for OpenVINO, compile with the precision asked for
        (ultralytics leaves the hint unset, and OpenVINO then picks bf16 on AMX CPUs)."""
        h, w = self.imgsz
        self._predict(np.zeros((h, w, 3), np.uint8))
        if self.runtime != "openvino":
            return
        import openvino as ov

        backend = self.model.predictor.model.backend
        core = ov.Core()
        xml = next(Path(self.model.ckpt_path or self.model.model_name).glob("*.xml"))
        config = {
            "PERFORMANCE_HINT": "LATENCY",
            "INFERENCE_PRECISION_HINT": "bf16" if self.precision == "bf16" else "f32",
        }
        backend.compile_model = functools.partial(
            core.compile_model, device_name="CPU", config=config
        )
        backend.ov_compiled_model = backend.compile_model(core.read_model(str(xml)))
        # Freeing an OpenVINO-backed ultralytics model and then taking a SIGINT (Ctrl-C) crashes
        # the process (segfault, seen with openvino 2026.5 + ultralytics 8.4): the models live as
        # long as the process, so a Ctrl-C always reaches the landing code
        _OPENVINO_MODELS.append(self.model)

    def __call__(
        self,
        rgb: np.ndarray,
        near: tuple[int, int, int, int] | None = None,
        view: GroundView | None = None,
    ) -> Segmentation | None:
        """The car in ``rgb``: the instance :func:`pick_instance` picks (``near``: where the
        car last was, xyxy frame pixels; ``view``: the frame's camera, for the size prior),
        or None when none passes the gate."""
        bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)  # ultralytics treats arrays as BGR
        r = self._predict(bgr)
        if r.masks is None or r.boxes is None or len(r.boxes) == 0:
            return None
        penalty = None
        if self.footprint is not None and view is not None and near is None and len(r.boxes) > 1:
            areas = [
                ground_area(m.float().cpu().numpy() > 0.5, view.intr, view.pitch_down, view.height)
                for m in r.masks.data
            ]
            penalty = size_penalty(np.asarray(areas), self.footprint, self.footprint_sigma)
        i = pick_instance(
            r.boxes.xyxy.float().cpu().numpy(), r.boxes.conf.float().cpu().numpy(), near, penalty
        )
        m = r.masks.data[i].float().cpu().numpy() > 0.5  # .float(): bf16 has no numpy type
        logits = getattr(r, "mask_logits", None)
        if self.refines and logits is not None:
            lg, box = logits[i].float().cpu().numpy(), r.boxes.xyxy[i].float().cpu().numpy()
            if self.refiner is not None:
                fine = self.refiner(rgb, lg, box)
            else:
                fine = refine_mask(rgb, lg, box, self.refine_radius, self.refine_eps)
            poly = mask_polygon(fine, min_pixels=1)
            return Segmentation(
                fine, float(r.boxes.conf[i]), poly if poly is not None else np.zeros((0, 2)), m
            )
        if m.shape != rgb.shape[:2]:  # retina masks are at the input size; guard anyway
            m = (
                cv2.resize(
                    m.astype(np.uint8),
                    (rgb.shape[1], rgb.shape[0]),
                    interpolation=cv2.INTER_NEAREST,
                )
                > 0
            )
        poly = r.masks.xy[i] if r.masks.xy else np.zeros((0, 2))
        return Segmentation(m, float(r.boxes.conf[i]), np.asarray(poly))


def refine_kwargs(refine: Mapping[str, Any] | None, device: str = "cpu") -> dict[str, Any]:
    """YoloSegmenter keyword arguments from a ``mask_refine`` config block (None: defaults);
    its ``checkpoint`` (a trained refiner) is loaded once here, so a tracking window's two
    segmenters share it."""
    refine = refine or {}
    ckpt = refine.get("checkpoint")
    return {
        "refine_radius": int(refine.get("radius", REFINE_RADIUS)),
        "refine_eps": float(refine.get("eps", REFINE_EPS)),
        "refiner": NetRefiner(ckpt, device) if ckpt else None,
    }


def footprint_kwargs(fp: Mapping[str, Any] | None) -> dict[str, Any]:
    """YoloSegmenter keyword arguments from a ``perception.footprint`` block (None: no prior)."""
    fp = fp or {}
    area = fp.get("area_m2")
    return {
        "footprint_m2": None if area is None else float(area),
        "footprint_sigma": float(fp.get("sigma", FOOTPRINT_SIGMA)),
    }


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0
