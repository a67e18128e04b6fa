"""Mask splitter (paper §3.1, docs/design.md): a small attention U-Net that splits the car mask into
its front and back parts, its constraint loss with a weight schedule, and its LightningModule.

The teacher needs the front/back split only to order the oriented box's corners, so what matters
is the decision *inside* the car mask; the constraint terms (partition, overlap, coverage) push
the two outputs to be a clean partition of that mask, so that thresholding them alone (without
the inference-time argmax) already gives front + back = mask.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import lightning as L
import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchmetrics import MeanMetric
from torchmetrics.classification import BinaryJaccardIndex

from nser.core.errors import ConfigError, check_choice, check_range
from nser.data.splitter_data import INPUT_MODES, ROI_ALIGNS

CHANNELS = (32, 64, 128, 256)
LOSS_TERMS = ("bce_front", "bce_back", "partition", "overlap", "coverage", "direction")
CONTEXTS = ("none", "global", "told")
TOLD_PRIOR_GAIN = 8.0  # initial logit per unit of the told prior (crop coordinates in [-1, 1])


class DoubleConv(nn.Sequential):
    """(Conv3×3 → BN → ReLU) × 2, then channel dropout (active only where ``dropout`` > 0)."""

    def __init__(self, c_in: int, c_out: int, dropout: float = 0.0) -> None:
        super().__init__(
            nn.Conv2d(c_in, c_out, 3, padding=1, bias=False),
            nn.BatchNorm2d(c_out),
            nn.ReLU(inplace=True),
            nn.Conv2d(c_out, c_out, 3, padding=1, bias=False),
            nn.BatchNorm2d(c_out),
            nn.ReLU(inplace=True),
            nn.Dropout2d(dropout),
        )


class MaskSplitter(nn.Module):
    """4×H×W (RGB in [0, 1] + binary car mask) → 2 logits (front, back), 1,927,362 parameters.

    Encoder DoubleConv 32-64-128-256 with max-pooling between (three downsamplings, so inputs are
    zero-padded to a multiple of 8 and the output cropped back: any H, W works). The mask gates
    the first image features, ``x1 = f(img) · (1 + sigmoid(conv3×3(mask)))``, so that features on
    the car are amplified up to 2× while the rest keeps a path to the decoder (context helps to
    tell front from back). Dropout sits in the two deepest encoder blocks and the first decoder
    block, where most parameters are. The decoder upsamples with transposed convolutions and
    concatenates the encoder's skip features.
    """

    def __init__(self, dropout: float = 0.1, context: str = "none") -> None:
        super().__init__()
        check_choice("model.context", context, CONTEXTS)
        self.context = context
        c1, c2, c3, c4 = CHANNELS
        self.inc = DoubleConv(3, c1)
        self.mask_gate = nn.Conv2d(1, c1, 3, padding=1)
        self.down1 = DoubleConv(c1, c2)
        self.down2 = DoubleConv(c2, c3, dropout)
        self.down3 = DoubleConv(c3, c4, dropout)
        self.up1 = nn.ConvTranspose2d(c4, c3, 2, stride=2)
        self.dec1 = DoubleConv(2 * c3, c3, dropout)
        self.up2 = nn.ConvTranspose2d(c3, c2, 2, stride=2)
        self.dec2 = DoubleConv(2 * c2, c2)
        self.up3 = nn.ConvTranspose2d(c2, c1, 2, stride=2)
        self.dec3 = DoubleConv(2 * c1, c1)
        if context in ("global", "told"):
            self.ctx_fuse = nn.Conv2d(c4 + 1, c4, 1)
        if context == "global":
            # the whole car's features (mean over the mask, max over the crop) → a global code
            self.ctx = nn.Sequential(nn.Linear(2 * c4, c4), nn.ReLU(inplace=True))
            self.ctx_bias = nn.Linear(c4, c4)
            self.direction_weights = nn.Linear(c4, c4)
        self.head = nn.Conv2d(c1 + (context != "none"), 2, 1)
        if context == "told":
            # start from the straight split across the mask's centroid, square to the told
            # nose (front where the prior is positive): training then moves the boundary
            # rather than having to find the prior among the features first
            with torch.no_grad():
                self.head.weight[:, -1] = torch.tensor([TOLD_PRIOR_GAIN, -TOLD_PRIOR_GAIN])[
                    :, None, None
                ]

    def forward(self, x: Tensor, direction: Tensor | None = None) -> Tensor:
        """B×4×H×W → B×2×H×W logits (front, back); ``direction`` as in
        :meth:`forward_with_direction`."""
        return self.forward_with_direction(x, direction)[0]

    def forward_with_direction(
        self, x: Tensor, direction: Tensor | None = None
    ) -> tuple[Tensor, Tensor | None]:
        """The logits and, with ``context="global"``, the predicted front direction (B×2).

        With ``context="told"`` the direction is given instead (B×2): where the car's nose points
        in the input's pixels, which the drone's yaw, the gimbal's tilt and the car's heading
        on the ground fix (:func:`nser.geometry.heading.image_heading`). The net then has only
        to place the boundary across the car, not to tell its front from its back.

        The direction is the image-plane vector from the back part's centroid to the front's, in
        the crop's [-1, 1] coordinates (unnormalised): a weighted sum of each bottleneck feature's
        first moment about the car's centroid, the weights from the global code (a headlight
        feature on the left of the car points left). From it and the mask's centroid comes the
        *direction prior* ``(p - c) · d/|d|`` at every pixel p, which the bottleneck and the head
        see beside the features. A U-Net alone decides each pixel from a receptive field of about
        70 px, which tells colour regions apart but not which end of the whole car is the front;
        the global code and the prior carry that one decision to every pixel.
        """
        if x.ndim != 4 or x.shape[1] != 4:
            raise ValueError(f"MaskSplitter expects B×4×H×W (RGB + mask), got {tuple(x.shape)}")
        h, w = x.shape[-2:]
        x = F.pad(x, (0, (-w) % 8, 0, (-h) % 8))
        img, mask = x[:, :3], x[:, 3:4]
        x1 = self.inc(img) * (1.0 + torch.sigmoid(self.mask_gate(mask)))
        x2 = self.down1(F.max_pool2d(x1, 2))
        x3 = self.down2(F.max_pool2d(x2, 2))
        x4 = self.down3(F.max_pool2d(x3, 2))
        given, direction, prior = direction, None, None
        if self.context == "told":
            if given is None or tuple(given.shape) != (x.shape[0], 2):
                raise ValueError(
                    "a splitter told the heading (model.context=told) needs the car's image "
                    f"direction, B×2; got {None if given is None else tuple(given.shape)}"
                )
            # pixel directions → the crop's [-1, 1] coordinates, where x and y scale by w/2, h/2
            d = given.to(x.dtype) * given.new_tensor([w / 2.0, h / 2.0]).to(x.dtype)
            prior = direction_prior(mask, d, h, w)
            x4 = self.ctx_fuse(torch.cat([x4, F.adaptive_avg_pool2d(prior, x4.shape[-2:])], 1))
        elif self.context == "global":
            m4 = F.adaptive_avg_pool2d(mask, x4.shape[-2:])
            area = m4.sum((2, 3)).clamp_min(1e-6)
            car = (x4 * m4).sum((2, 3)) / area
            g = self.ctx(torch.cat([car, x4.amax((2, 3))], dim=1))
            # where each feature lies on the car: its first moment about the mask's centroid
            # (B×C×2); pooled features alone have lost position, and so the direction
            xy = F.adaptive_avg_pool2d(crop_coords(h, w, mask), x4.shape[-2:])
            c = (xy * m4).sum((2, 3), keepdim=True) / area[..., None, None]
            moments = torch.einsum("bchw,bdhw->bcd", x4 * m4, xy - c) / area[..., None]
            direction = torch.einsum("bc,bcd->bd", self.direction_weights(g), moments)
            prior = direction_prior(mask, direction, h, w)
            x4 = x4 + self.ctx_bias(g)[..., None, None]
            x4 = self.ctx_fuse(torch.cat([x4, F.adaptive_avg_pool2d(prior, x4.shape[-2:])], 1))
        y = self.dec1(torch.cat([self.up1(x4), x3], dim=1))
        y = self.dec2(torch.cat([self.up2(y), x2], dim=1))
        y = self.dec3(torch.cat([self.up3(y), x1], dim=1))
        if prior is not None:
            y = torch.cat([y, prior], dim=1)
        return self.head(y)[..., :h, :w], direction


def crop_coords(h: int, w: int, like: Tensor) -> Tensor:
    """1×2×H×W pixel coordinates (x, y) of an h×w crop in [-1, 1], zero-padded to ``like``'s size."""
    gy, gx = torch.meshgrid(
        torch.linspace(-1.0, 1.0, h, device=like.device, dtype=like.dtype),
        torch.linspace(-1.0, 1.0, w, device=like.device, dtype=like.dtype),
        indexing="ij",
    )
    xy = torch.stack([gx, gy])[None]
    return F.pad(xy, (0, like.shape[-1] - w, 0, like.shape[-2] - h))


def direction_prior(mask: Tensor, direction: Tensor, h: int, w: int) -> Tensor:
    """B×1×H×W signed distance along the unit ``direction`` (B×2) from the mask's centroid."""
    xy = crop_coords(h, w, mask)
    c = (xy * mask).sum((2, 3), keepdim=True) / mask.sum((2, 3), keepdim=True).clamp_min(1e-6)
    u = direction / direction.norm(dim=1, keepdim=True).clamp_min(1e-6)
    return ((xy - c) * u[..., None, None]).sum(1, keepdim=True) * mask


def front_direction(target: Tensor) -> tuple[Tensor, Tensor]:
    """The unit vector from the back part's centroid to the front's (B×2) in crop coordinates,
    and which samples have both parts (B bools): the target of the direction head."""
    h, w = target.shape[-2:]
    xy = crop_coords(h, w, target)
    area = target.sum((2, 3))  # B×2
    cent = (xy[:, None] * target[:, :, None]).sum((3, 4)) / area[..., None].clamp_min(1e-6)
    v = cent[:, 0] - cent[:, 1]
    valid = (area > 0).all(dim=1) & (v.norm(dim=1) > 1e-4)
    return v / v.norm(dim=1, keepdim=True).clamp_min(1e-6), valid


Weight = float | tuple[float, float]


@dataclass(frozen=True)
class LossSchedule:
    """Loss weights by epoch: each is a constant or a (start, end) pair ramped linearly.

    Training starts on the per-part BCE (the constraints of an untrained net are noise) and
    shifts weight onto partition, overlap and coverage over ``warmup_epochs`` (paper: "emphasizing
    individual mask accuracy, then gradually shifting toward stronger partition and overlap
    constraints"). The ramp reaches its end value at epoch ``warmup_epochs`` (0-based) and stays.
    """

    bce: Weight = 1.0
    partition: Weight = (0.0, 1.0)
    overlap: Weight = (0.0, 0.5)
    coverage: Weight = (0.0, 0.5)
    direction: Weight = 1.0
    warmup_epochs: int = 5

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any] | LossSchedule | None) -> LossSchedule:
        """Build from a plain dict (Hydra config); unknown keys and bad values → ConfigError."""
        if cfg is None:
            return cls()
        if isinstance(cfg, LossSchedule):
            return cfg
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(cfg) - known)
        if unknown:
            raise ConfigError(
                f"model.schedule has unknown keys {unknown}; allowed: {sorted(known)}."
            )
        kw: dict[str, Any] = {}
        for key, value in cfg.items():
            if key == "warmup_epochs":
                if int(value) != value or value < 0:
                    raise ConfigError(
                        f"model.schedule.warmup_epochs={value!r} must be a whole number >= 0."
                    )
                kw[key] = int(value)
            else:
                kw[key] = _weight(f"model.schedule.{key}", value)
        return cls(**kw)

    def weights(self, epoch: float) -> dict[str, float]:
        """The weights {bce, partition, overlap, coverage, direction} at ``epoch`` (0-based)."""
        t = 1.0 if self.warmup_epochs <= 0 else min(max(epoch / self.warmup_epochs, 0.0), 1.0)
        out = {}
        for key in ("bce", "partition", "overlap", "coverage", "direction"):
            w = getattr(self, key)
            a, b = (w, w) if isinstance(w, int | float) else w
            out[key] = float(a + (b - a) * t)
        return out

    def final(self) -> dict[str, float]:
        """The end-of-ramp weights (validation uses them, so epochs compare on one scale)."""
        return self.weights(float(max(self.warmup_epochs, 1)))


def _weight(key: str, value: Any) -> Weight:
    if isinstance(value, int | float) and not isinstance(value, bool):
        pair = (float(value), float(value))
    else:
        try:
            pair = tuple(float(v) for v in value)
        except (TypeError, ValueError):
            pair = ()
        if len(pair) != 2:
            raise ConfigError(f"{key}={value!r} must be a number or a [start, end] pair.")
    for v in pair:
        if v < 0:
            raise ConfigError(f"{key}={value!r}: loss weights must be >= 0.")
    return pair if pair[0] != pair[1] else pair[0]


class SplitterLoss(nn.Module):
    """Per-part BCE plus the partition constraints, each term a mean over every input pixel.

    With p_f, p_b the sigmoids of the two logits and m the input mask (all B×H×W):

    - ``bce_front``, ``bce_back``: BCE with logits of each part against its target;
    - ``partition``: mean (p_f + p_b − m)², front + back must rebuild the input mask;
    - ``overlap``: mean p_f · p_b, no pixel in both parts;
    - ``coverage``: mean (p_f + p_b)·(1 − m) (nothing claimed outside the mask) plus
      mean (1 − max(p_f, p_b))·m (no mask pixel left without a confident part). Partition alone
      is satisfied by p_f = p_b = 0.5; the second half of coverage is what rules that out.
    - ``direction`` (only with a predicted ``direction``, i.e. ``model.context=global``):
      1 − cos between it and :func:`front_direction` of the target, over samples with both parts.

    All pixel terms are means of the same input, so their sizes compare and the schedule weights
    mean what they say; a perfect prediction makes the three constraint terms 0. The total is
    ``bce·(bce_front + bce_back) + partition·partition + overlap·overlap + coverage·coverage``
    ``+ direction·direction``.
    """

    def forward(
        self,
        logits: Tensor,
        target: Tensor,
        mask: Tensor,
        weights: Mapping[str, float] | None = None,
        direction: Tensor | None = None,
    ) -> dict[str, Tensor]:
        w = dict(weights) if weights is not None else LossSchedule().final()
        logits = logits.float()  # the terms in fp32 also under bf16/fp16 mixed precision
        m = mask[:, 0].to(logits.dtype)
        tgt = target.to(logits.dtype)
        lf, lb = logits[:, 0], logits[:, 1]
        pf, pb = torch.sigmoid(lf), torch.sigmoid(lb)
        terms = {
            "bce_front": F.binary_cross_entropy_with_logits(lf, tgt[:, 0]),
            "bce_back": F.binary_cross_entropy_with_logits(lb, tgt[:, 1]),
            "partition": ((pf + pb - m) ** 2).mean(),
            "overlap": (pf * pb).mean(),
            "coverage": ((pf + pb) * (1 - m)).mean() + ((1 - torch.maximum(pf, pb)) * m).mean(),
            "direction": logits.new_zeros(()),
        }
        if direction is not None:
            want, valid = front_direction(tgt)
            if valid.any():
                cos = F.cosine_similarity(direction.float()[valid], want[valid], dim=1)
                terms["direction"] = (1.0 - cos).mean()
        terms["loss"] = (
            w["bce"] * (terms["bce_front"] + terms["bce_back"])
            + w["partition"] * terms["partition"]
            + w["overlap"] * terms["overlap"]
            + w["coverage"] * terms["coverage"]
            + w.get("direction", 0.0) * terms["direction"]
        )
        return terms


def part_decision(logits: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
    """Inference decision (B×H×W bools): inside the mask the larger logit wins, outside nothing.

    Front and back then partition the mask exactly, whatever the net outputs.
    """
    m = mask[:, 0] > 0.5
    front = (logits[:, 0] >= logits[:, 1]) & m
    return front, m & ~front


class SplitterModule(L.LightningModule):
    """Trains :class:`MaskSplitter` with :class:`SplitterLoss` under a :class:`LossSchedule`.

    Batches are dicts from :class:`~nser.data.splitter_data.SplitterDataset`: ``image`` B×3×H×W
    in [0, 1], ``mask`` B×1×H×W in {0, 1}, ``target`` B×2×H×W (front, back), and for a splitter
    told the heading (``context="told"``) ``direction`` B×2, the car's nose on screen. ``input_mode``,
    ``roi_size``, ``roi_margin``, ``roi_align`` and ``full_size`` are stored with the weights so
    that inference (:class:`~nser.perception.splitter.SplitterPredictor`) prepares frames as
    training did.

    Logged: ``train/loss``, ``train/<term>``, ``train/w_<term>`` (current weights); ``val/loss``
    (end-of-schedule weights, comparable across epochs), ``val/<term>``, ``val/iou_front``,
    ``val/iou_back`` and ``val/iou_parts`` (their mean) of the inference decision (argmax inside
    the mask), and ``val/partition_error``: of the pixels in the mask or claimed by a part, the
    fraction where the parts thresholded on their own (sigmoid > 0.5) are not exactly one part
    inside the mask and none outside. Monitor ``val/iou_parts`` (max) for checkpoints.
    """

    def __init__(
        self,
        lr: float = 1e-3,
        weight_decay: float = 0.0,
        schedule: Mapping[str, Any] | None = None,
        dropout: float = 0.1,
        input_mode: str = "full",
        roi_size: int = 128,
        roi_margin: float = 0.15,
        full_size: list[int] | tuple[int, int] | None = None,
        roi_align: str = "box",
        context: str = "none",
    ) -> None:
        super().__init__()
        check_choice("model.input_mode", input_mode, INPUT_MODES)
        check_choice("model.context", context, CONTEXTS)
        check_choice("model.roi_align", roi_align, ROI_ALIGNS)
        check_range("model.dropout", dropout, 0.0, 0.9)
        check_range("model.roi_margin", roi_margin, 0.0, 2.0)
        if int(roi_size) < 16:
            raise ConfigError(f"model.roi_size={roi_size!r} must be at least 16 pixels.")
        if full_size is not None:
            full_size = [int(v) for v in full_size]
            if len(full_size) != 2 or min(full_size) < 16:
                raise ConfigError(
                    f"model.full_size={full_size!r} must be [height, width], each >= 16, or null."
                )
        # plain types only (a Hydra DictConfig would not load with weights_only checkpoints)
        schedule = _plain(schedule)
        roi_size = int(roi_size)
        self.save_hyperparameters()
        self.schedule = LossSchedule.from_config(schedule)
        self.net = MaskSplitter(dropout=dropout, context=context)
        self.loss_fn = SplitterLoss()
        self.iou_front = BinaryJaccardIndex()
        self.iou_back = BinaryJaccardIndex()
        self.partition_error = MeanMetric()
        # Lightning's model summary then shows input/output shapes and the FLOPs a frame
        side = (roi_size, roi_size) if input_mode == "roi" else tuple(full_size or (360, 640))
        self.example_input_array = (torch.zeros(1, 3, *side), torch.zeros(1, 1, *side))
        if context == "told":
            self.example_input_array += (torch.tensor([[1.0, 0.0]]),)

    @property
    def told(self) -> bool:
        """Whether the net is told the car's image direction (``model.context=told``)."""
        return self.net.context == "told"

    def forward(self, image: Tensor, mask: Tensor, direction: Tensor | None = None) -> Tensor:
        return self.net(torch.cat([image, mask.to(image.dtype)], dim=1), direction)

    def _terms(self, batch: Mapping[str, Tensor], weights: Mapping[str, float]):
        x = torch.cat([batch["image"], batch["mask"].to(batch["image"].dtype)], dim=1)
        given = batch.get("direction") if self.told else None
        logits, direction = self.net.forward_with_direction(x, given)
        return logits, self.loss_fn(logits, batch["target"], batch["mask"], weights, direction)

    def training_step(self, batch: Mapping[str, Tensor], batch_idx: int) -> Tensor:
        weights = self.schedule.weights(self.current_epoch)
        _, terms = self._terms(batch, weights)
        n = batch["image"].shape[0]
        self.log(
            "train/loss", terms["loss"], prog_bar=True, on_step=True, on_epoch=True, batch_size=n
        )
        for key in LOSS_TERMS:
            self.log(f"train/{key}", terms[key], on_step=False, on_epoch=True, batch_size=n)
        for key, value in weights.items():
            self.log(f"train/w_{key}", value, on_step=False, on_epoch=True, batch_size=n)
        return terms["loss"]

    def validation_step(self, batch: Mapping[str, Tensor], batch_idx: int) -> None:
        logits, terms = self._terms(batch, self.schedule.final())
        n = batch["image"].shape[0]
        self.log("val/loss", terms["loss"], prog_bar=True, on_epoch=True, batch_size=n)
        for key in LOSS_TERMS:
            self.log(f"val/{key}", terms[key], on_epoch=True, batch_size=n)
        target = batch["target"] > 0.5
        front, back = part_decision(logits, batch["mask"])
        self.iou_front.update(front.flatten(), target[:, 0].flatten())
        self.iou_back.update(back.flatten(), target[:, 1].flatten())
        m = batch["mask"][:, 0] > 0.5
        tf, tb = logits[:, 0] > 0, logits[:, 1] > 0
        wrong = torch.where(m, tf == tb, tf | tb)
        involved = (m | tf | tb).sum()
        if involved > 0:
            self.partition_error.update(wrong.sum() / involved, weight=involved)

    def on_validation_epoch_end(self) -> None:
        if self.iou_front.update_count == 0:
            return
        iou_f, iou_b = self.iou_front.compute(), self.iou_back.compute()
        self.log_dict(
            {
                "val/iou_front": iou_f,
                "val/iou_back": iou_b,
                "val/iou_parts": (iou_f + iou_b) / 2,
                "val/partition_error": self.partition_error.compute()
                if self.partition_error.update_count
                else torch.tensor(0.0),
            },
            prog_bar=False,
        )
        self.iou_front.reset()
        self.iou_back.reset()
        self.partition_error.reset()

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return torch.optim.Adam(
            self.parameters(), lr=self.hparams.lr, weight_decay=self.hparams.weight_decay
        )


def _plain(value: Any) -> Any:
    """Hydra/OmegaConf containers → plain dicts and lists; anything else unchanged."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf
    except ImportError:  # pragma: no cover - omegaconf ships with hydra
        return value
    if isinstance(value, DictConfig | ListConfig):
        return OmegaConf.to_container(value, resolve=True)
    return value
