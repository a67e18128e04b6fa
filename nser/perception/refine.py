"""Edge-aware refinement of soft masks (pure numpy / OpenCV, no I/O).

YOLO-seg masks are linear combinations of prototypes at ¼ of the network's input, upsampled
bilinearly: their boundary is smooth but ≈ 1–2 px off the car's real edge, which costs ≈ 0.1 of
IoU on a 2,000-pixel car. The guided filter (He, Sun & Tang, ECCV 2010) fits the soft mask
locally as an affine function of the frame's colours, so the 0.5 level set moves onto the image
edges while flat regions keep their value.

A learned alternative, :class:`NetRefiner` (``perception.mask_refine.checkpoint``), redraws the
mask from the frame and the segmenter's probability (:mod:`nser.models.refiner`): it also
carves the floor seen between the wheels out of the mask, which a filter on colours cannot.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

REFINE_RADIUS = 3  # px; chosen on twin training frames (radius 2–5, eps 1e-3–5e-2 tried)
REFINE_EPS = 1e-3  # regularisation of the colour covariance (guide in [0, 1])
REFINE_MARGIN = 8  # px of context around the detection box the filter works in


def guided_filter(guide: np.ndarray, p: np.ndarray, radius: int, eps: float) -> np.ndarray:
    """Colour guided filter of ``p`` (H, W) by ``guide`` (H, W, 3) float in [0, 1]."""
    g = np.asarray(guide, dtype=np.float32)
    p = np.asarray(p, dtype=np.float32)
    if g.ndim != 3 or g.shape[2] != 3 or g.shape[:2] != p.shape:
        raise ValueError(f"guide {g.shape} must be (H, W, 3) with p's (H, W) = {p.shape}")
    k = (2 * int(radius) + 1,) * 2

    def box(x: np.ndarray) -> np.ndarray:
        return cv2.boxFilter(x, -1, k, borderType=cv2.BORDER_REFLECT)

    mean_g = [box(g[..., c]) for c in range(3)]
    mean_p = box(p)
    cov = np.stack([box(g[..., c] * p) - mean_g[c] * mean_p for c in range(3)], axis=-1)
    sigma = np.empty(p.shape + (3, 3), np.float32)
    for i in range(3):
        for j in range(i, 3):
            sigma[..., i, j] = sigma[..., j, i] = box(g[..., i] * g[..., j]) - mean_g[i] * mean_g[j]
    sigma += float(eps) * np.eye(3, dtype=np.float32)
    a = np.linalg.solve(sigma, cov[..., None])[..., 0]
    b = mean_p - sum(a[..., c] * mean_g[c] for c in range(3))
    return sum(box(a[..., c]) * g[..., c] for c in range(3)) + box(b)


def grown_box(box: np.ndarray, hw: tuple[int, int], margin: int) -> tuple[int, int, int, int]:
    """The box (x1, y1, x2, y2) grown by ``margin`` px and clipped to an (H, W) frame, as
    integer (c0, r0, c1, r1) slice bounds."""
    h, w = hw
    x1, y1, x2, y2 = np.asarray(box, dtype=np.float64)
    c0, r0 = max(0, int(np.floor(x1)) - margin), max(0, int(np.floor(y1)) - margin)
    c1, r1 = min(w, int(np.ceil(x2)) + margin), min(h, int(np.ceil(y2)) + margin)
    return c0, r0, c1, r1


def refine_mask(
    rgb: np.ndarray,
    logits: np.ndarray,
    box: np.ndarray,
    radius: int = REFINE_RADIUS,
    eps: float = REFINE_EPS,
    margin: int = REFINE_MARGIN,
) -> np.ndarray:
    """Binary (H, W) mask: the guided-filtered sigmoid of ``logits`` (H, W) above 0.5, inside the
    box (x1, y1, x2, y2) grown by ``margin``; ``radius`` 0 only thresholds the logits there."""
    h, w = logits.shape
    c0, r0, c1, r1 = grown_box(box, (h, w), margin)
    out = np.zeros((h, w), dtype=bool)
    if c1 <= c0 or r1 <= r0:
        return out
    prob = 1.0 / (1.0 + np.exp(-np.clip(logits[r0:r1, c0:c1], -30, 30)))
    if radius > 0:
        guide = rgb[r0:r1, c0:c1].astype(np.float32) / 255.0
        prob = guided_filter(guide, prob, radius, eps)
    out[r0:r1, c0:c1] = prob > 0.5
    return out


REFINER_HINT = "train one with `python -m nser.train experiment=refiner_sim`"


class NetRefiner:
    """A trained mask refiner (:class:`~nser.models.refiner.RefinerModule`) in eval mode: the
    segmenter's mask logits redrawn on the frame's pixels (``perception.mask_refine.checkpoint``).

    It crops the frame where the segmenter's probability is above ½, as training did
    (:func:`nser.data.refiner_data.refiner_crop`), and pastes the refined logits back; nothing
    outside that square is car. It runs under torch whatever the perception's runtime: at
    96² it costs a few milliseconds.
    """

    def __init__(self, checkpoint_path: str | Path, device: str = "cpu") -> None:
        import pickle
        import zipfile

        from nser.core.errors import DataError
        from nser.models.refiner import RefinerModule

        path = Path(checkpoint_path)
        if not path.is_file():
            raise DataError(
                f"perception.mask_refine.checkpoint={path} does not exist; {REFINER_HINT} "
                "(its summary.json names the best checkpoint), or set it to null for the guided "
                "filter."
            )
        try:
            # full unpickling: the checkpoints are this project's own training outputs
            module = RefinerModule.load_from_checkpoint(
                str(path), map_location=device, weights_only=False
            )
        except (
            KeyError,
            RuntimeError,
            TypeError,
            ValueError,
            EOFError,
            OSError,
            pickle.UnpicklingError,
            zipfile.BadZipFile,
        ) as exc:
            raise DataError(
                f"{path} is not a mask refiner (RefinerModule) checkpoint "
                f"({type(exc).__name__}: {str(exc)[:200]}); {REFINER_HINT}."
            ) from exc
        self.device = device
        self.module = module.to(device).eval()
        self.roi_size = int(module.hparams.roi_size)
        self.roi_margin = float(module.hparams.roi_margin)
        self.checkpoint_path = path

    def __call__(
        self, rgb: np.ndarray, logits: np.ndarray, box: np.ndarray | None = None
    ) -> np.ndarray:
        """Binary (H, W) car mask of an RGB uint8 frame from the segmenter's (H, W) logits;
        ``box``: the detection's (x1, y1, x2, y2), outside which (grown by ``REFINE_MARGIN``)
        the logits are not the car's. YOLO's instance logits are positive wherever the
        instance's prototypes sum so, also far from its box; ultralytics crops them to the box."""
        import torch

        from nser.data.refiner_data import refiner_crop
        from nser.data.splitter_data import paste_back

        prob = 1.0 / (1.0 + np.exp(-np.clip(np.asarray(logits, np.float32), -30, 30)))
        if box is not None:
            c0, r0, c1, r1 = grown_box(box, prob.shape, REFINE_MARGIN)
            inside = np.zeros_like(prob)
            inside[r0:r1, c0:c1] = prob[r0:r1, c0:c1]
            prob = inside
        cut = refiner_crop(rgb, prob, self.roi_size, self.roi_margin)
        if cut is None:
            return np.zeros(prob.shape, dtype=bool)
        image, p, box = cut
        x = torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1))).float()[None] / 255.0
        with torch.inference_mode():
            out = self.module(x.to(self.device), torch.from_numpy(p)[None, None].to(self.device))
        lg = out[0, 0].float().cpu().numpy()
        return paste_back(lg, box, prob.shape, cv2.INTER_LINEAR, fill=-np.inf) > 0
