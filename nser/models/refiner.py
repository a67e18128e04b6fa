"""Mask refiner: a small U-Net that redraws a segmenter's car mask at the frame's own pixels.

YOLO-seg's masks are sums of prototypes at ¼ of its input: on a car of ≈ 2,000 px their boundary
is 1–2 px off and they bridge the floor seen between the wheels, which costs ≈ 0.13 of mask IoU
on a car the YOLO never saw, and the mask splitter's per-part IoU with it (the split of a mask
can only be as good as the mask). The refiner sees the ROI of the frame around the car with the
segmenter's probability beside it and predicts the car mask again; its logit starts from the
segmenter's own (:data:`INPUT_GAIN`), so training learns the correction. It is not the paper's:
the paper's teacher uses YOLO's mask as it comes (``perception.mask_refine.checkpoint`` unset).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import lightning as L
import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchmetrics.classification import BinaryJaccardIndex

from nser.core.errors import ConfigError, check_range
from nser.models.splitter import DoubleConv, _plain

REFINER_CHANNELS = (16, 32, 64)
INPUT_GAIN = 4.0  # initial logit per unit of the input's centred probability (p − ½)


class MaskRefiner(nn.Module):
    """B×4×S×S (RGB in [0, 1] + the segmenter's car probability) → B×1×S×S car logits.

    Two downsamplings (inputs padded to a multiple of 4 and cropped back), skip connections at
    full resolution so the boundary can move by single pixels; the receptive field (≈ 40 px)
    covers a wheel and the floor between two wheels. The head also sees the input probability,
    weighted by :data:`INPUT_GAIN` at the start: an untrained refiner returns the input mask.
    """

    def __init__(self) -> None:
        super().__init__()
        c1, c2, c3 = REFINER_CHANNELS
        self.inc = DoubleConv(4, c1)
        self.down1 = DoubleConv(c1, c2)
        self.down2 = DoubleConv(c2, c3)
        self.up1 = nn.ConvTranspose2d(c3, c2, 2, stride=2)
        self.dec1 = DoubleConv(2 * c2, c2)
        self.up2 = nn.ConvTranspose2d(c2, c1, 2, stride=2)
        self.dec2 = DoubleConv(2 * c1, c1)
        self.head = nn.Conv2d(c1 + 1, 1, 1)
        with torch.no_grad():
            self.head.weight.zero_()
            self.head.weight[0, -1] = INPUT_GAIN
            self.head.bias.zero_()

    def forward(self, x: Tensor) -> Tensor:
        if x.ndim != 4 or x.shape[1] != 4:
            raise ValueError(
                f"MaskRefiner expects B×4×H×W (RGB + probability), got {tuple(x.shape)}"
            )
        h, w = x.shape[-2:]
        x = F.pad(x, (0, (-w) % 4, 0, (-h) % 4))
        x1 = self.inc(x)
        x2 = self.down1(F.max_pool2d(x1, 2))
        x3 = self.down2(F.max_pool2d(x2, 2))
        y = self.dec1(torch.cat([self.up1(x3), x2], dim=1))
        y = self.dec2(torch.cat([self.up2(y), x1], dim=1))
        y = self.head(torch.cat([y, x[:, 3:4] - 0.5], dim=1))
        return y[..., :h, :w]


def refiner_loss(logits: Tensor, target: Tensor) -> dict[str, Tensor]:
    """BCE plus the soft Jaccard loss (1 − soft IoU, per sample): BCE alone weighs every pixel
    the same, while the metric that matters, the mask's IoU, is decided on its boundary."""
    logits = logits.float()
    t = target.float()
    bce = F.binary_cross_entropy_with_logits(logits, t)
    p = torch.sigmoid(logits)
    inter = (p * t).sum((1, 2, 3))
    union = (p + t - p * t).sum((1, 2, 3)).clamp_min(1e-6)
    jaccard = (1.0 - inter / union).mean()
    return {"bce": bce, "jaccard": jaccard, "loss": bce + jaccard}


class RefinerModule(L.LightningModule):
    """Trains :class:`MaskRefiner` on ROI crops of twin frames (:mod:`nser.data.refiner_data`).

    Batches: ``image`` B×3×S×S in [0, 1], ``prob`` B×1×S×S (a segmenter-like degraded copy of the
    true mask), ``target`` B×1×S×S (the true mask). Logged: ``train/loss``, ``train/bce``,
    ``train/jaccard``; ``val/loss``, ``val/iou`` (the refined mask against the truth) and
    ``val/iou_input`` (the degraded input against the truth: what refining gains is the
    difference). Monitor ``val/iou`` (max). ``roi_size`` and ``roi_margin`` are stored with the
    weights so that inference (:class:`~nser.perception.refine.NetRefiner`) crops as training did.
    """

    def __init__(
        self,
        lr: float = 1e-3,
        weight_decay: float = 0.0,
        roi_size: int = 96,
        roi_margin: float = 0.15,
        degrade: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        check_range("model.roi_margin", roi_margin, 0.0, 2.0)
        if int(roi_size) < 16:
            raise ConfigError(f"model.roi_size={roi_size!r} must be at least 16 pixels.")
        degrade = _plain(degrade)
        roi_size = int(roi_size)
        self.save_hyperparameters()
        self.net = MaskRefiner()
        self.iou = BinaryJaccardIndex()
        self.iou_input = BinaryJaccardIndex()
        self.example_input_array = (
            torch.zeros(1, 3, roi_size, roi_size),
            torch.zeros(1, 1, roi_size, roi_size),
        )

    def forward(self, image: Tensor, prob: Tensor) -> Tensor:
        return self.net(torch.cat([image, prob.to(image.dtype)], dim=1))

    def training_step(self, batch: Mapping[str, Tensor], batch_idx: int) -> Tensor:
        terms = refiner_loss(self(batch["image"], batch["prob"]), batch["target"])
        n = batch["image"].shape[0]
        self.log(
            "train/loss", terms["loss"], prog_bar=True, on_step=True, on_epoch=True, batch_size=n
        )
        for key in ("bce", "jaccard"):
            self.log(f"train/{key}", terms[key], on_step=False, on_epoch=True, batch_size=n)
        return terms["loss"]

    def validation_step(self, batch: Mapping[str, Tensor], batch_idx: int) -> None:
        logits = self(batch["image"], batch["prob"])
        terms = refiner_loss(logits, batch["target"])
        n = batch["image"].shape[0]
        self.log("val/loss", terms["loss"], prog_bar=True, on_epoch=True, batch_size=n)
        t = batch["target"] > 0.5
        self.iou.update((logits > 0).flatten(), t.flatten())
        self.iou_input.update((batch["prob"] > 0.5).flatten(), t.flatten())

    def on_validation_epoch_end(self) -> None:
        if self.iou.update_count == 0:
            return
        self.log_dict({"val/iou": self.iou.compute(), "val/iou_input": self.iou_input.compute()})
        self.iou.reset()
        self.iou_input.reset()

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.Adam(
            self.parameters(), lr=self.hparams.lr, weight_decay=self.hparams.weight_decay
        )
