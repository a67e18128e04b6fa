"""The student: a small CNN that regresses the teacher's PCMD commands from one RGB frame.

``StudentNet`` is the paper's 1.7M-parameter network (docs/design.md, paper "Teacher-Student Model
Distillation"); ``StudentFast`` is our cheaper variant with the same interface. Both take a
3×224×224 RGB frame normalised with ImageNet statistics (:func:`nser.data.student_data.preprocess`)
and output 3 values in [−1, 1] (tanh) for (roll, pitch, yaw) = the paper's (vx, vy, wz), which the
label bounds (:mod:`nser.data.normalization`) map back to integer PCMD percentages.

``StudentModule`` trains either one with MSE (Adam, lr 1e-3) and stores the label bounds in its
hyper-parameters, so a checkpoint de-normalises its outputs by itself.
"""

from __future__ import annotations

from collections.abc import Mapping

import lightning as L
import numpy as np
import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from nser.core.errors import ConfigError, DataError, check_choice
from nser.data.normalization import AXES, PCMD_LIMIT, CommandBounds, resolve_bounds

INPUT_SIZE = 224
LR_SCHEDULES = ("constant", "cosine")
INFERENCE_CONVS = ("direct", "winograd")  # how predict_pcmd computes the 3×3 convolutions


# --- networks ---------------------------------------------------------------------------------
def _conv_bn_gelu(
    c_in: int, c_out: int, k: int, *, stride: int = 1, padding: int = 0, groups: int = 1, bias=True
) -> list[nn.Module]:
    return [
        nn.Conv2d(c_in, c_out, k, stride=stride, padding=padding, groups=groups, bias=bias),
        nn.BatchNorm2d(c_out),
        nn.GELU(),
    ]


def _regression_head(c_in: int) -> nn.Sequential:
    """Global average pool → 512→256→3 → tanh (the paper's head; tanh matches the [−1, 1] labels)."""
    return nn.Sequential(
        nn.AdaptiveAvgPool2d(1),
        nn.Flatten(),
        nn.Linear(c_in, 256),
        nn.GELU(),
        nn.Linear(256, 3),
        nn.Tanh(),
    )


class StudentNet(nn.Module):
    """The paper's student, layer for layer: 1,715,843 parameters, ≈ 8.45 GFLOPs at 224².

    Six Conv-BN-GELU blocks (16-32-64-128-256-512; 5×5 then 3×3 kernels; max pooling after the
    first two), global average pooling, Linear 512→256-GELU-Linear 256→3-tanh.
    """

    # oneDNN on CPU trains it fastest in the default (NCHW) layout: batch 32 at 224², 2 cores,
    # fp32 5.8 s vs 6.6 channels-last, bf16 1.75 s vs 3.4 (inference is faster channels-last)
    train_channels_last = False

    def __init__(self) -> None:
        super().__init__()
        self.features = nn.Sequential(
            *_conv_bn_gelu(3, 16, 5, padding=1),
            nn.MaxPool2d(2),
            *_conv_bn_gelu(16, 32, 5, padding=1),
            nn.MaxPool2d(2),
            *_conv_bn_gelu(32, 64, 3, padding=1),
            *_conv_bn_gelu(64, 128, 3, padding=1),
            *_conv_bn_gelu(128, 256, 3, padding=0),
            *_conv_bn_gelu(256, 512, 3, padding=0),
        )
        self.head = _regression_head(512)

    def trunk(self, x: torch.Tensor) -> torch.Tensor:
        """The feature maps the head pools."""
        return self.features(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.trunk(x))


class CoordChannels(nn.Module):
    """Append normalised x and y pixel coordinates in [−1, 1] as 2 extra channels (CoordConv).

    The commands depend on *where* the car is; convolutions followed by global average pooling
    are nearly translation invariant and only learn position through padding effects. With the
    coordinates as inputs the features can carry position explicitly, and pooling then computes
    soft image moments (centroid, spread) of whatever the features respond to.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n, _, h, w = x.shape
        ys = torch.linspace(-1.0, 1.0, h, device=x.device, dtype=x.dtype).view(1, 1, h, 1)
        xs = torch.linspace(-1.0, 1.0, w, device=x.device, dtype=x.dtype).view(1, 1, 1, w)
        return torch.cat([x, xs.expand(n, 1, h, w), ys.expand(n, 1, h, w)], dim=1)


class SeparableBlock(nn.Module):
    """Depthwise k×k (stride s) - BN - GELU, pointwise 1×1 - BN - GELU; residual when shapes match."""

    def __init__(self, c_in: int, c_out: int, stride: int = 1, k: int = 5) -> None:
        super().__init__()
        self.body = nn.Sequential(
            *_conv_bn_gelu(c_in, c_in, k, stride=stride, padding=k // 2, groups=c_in, bias=False),
            *_conv_bn_gelu(c_in, c_out, 1, bias=False),
        )
        self.residual = stride == 1 and c_in == c_out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.body(x)
        return x + y if self.residual else y


class StudentFast(nn.Module):
    """A cheaper student with StudentNet's interface: 454,219 parameters, ≈ 0.42 GFLOPs at 224²
    (20× fewer FLOPs than StudentNet; ≈ 6× faster on one CPU core).

    Coordinate channels; a stride-2 3×3 stem (5→24) and a full 3×3 conv (24→32) at 112², so
    fine details (the car's front bar and wheels, which tell front from back) are still seen at
    half resolution; then depthwise-separable blocks with 5×5 depthwise kernels (the receptive
    field grows fast at little cost): 3 blocks of 64 ch at 56², 3 of 128 at 28², 2 of 256 at
    14², 1 of 512 at 7²; the paper's regression head.

    On held-out synthetic frames of an oriented box with a front marker (300 frames, 112²
    input, 20 epochs) it matched StudentNet on yaw (orientation) and beat it clearly on roll
    (horizontal position), which StudentNet's translation-invariant pooling loses; a variant
    without the full-resolution conv at 112² had ~2× the yaw error.
    """

    STAGES: tuple[tuple[int, int], ...] = ((64, 3), (128, 3), (256, 2), (512, 1))
    # depthwise convs train ≈ 1.5× faster channels-last on oneDNN CPUs (fp32, batch 16 at 224²,
    # 2 cores: 26 vs 39 ms an image; bf16 gains nothing here: 37–39 ms)
    train_channels_last = True

    def __init__(self, k: int = 5) -> None:
        super().__init__()
        self.coords = CoordChannels()
        self.stem = nn.Sequential(
            *_conv_bn_gelu(5, 24, 3, stride=2, padding=1, bias=False),
            *_conv_bn_gelu(24, 32, 3, padding=1, bias=False),
        )
        blocks: list[nn.Module] = []
        c_in = 32
        for c_out, n in self.STAGES:
            blocks.append(SeparableBlock(c_in, c_out, stride=2, k=k))
            blocks += [SeparableBlock(c_out, c_out, stride=1, k=k) for _ in range(n - 1)]
            c_in = c_out
        self.features = nn.Sequential(*blocks)
        self.head = _regression_head(c_in)

    def trunk(self, x: torch.Tensor) -> torch.Tensor:
        """The feature maps the head pools."""
        return self.features(self.stem(self.coords(x)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.trunk(x))


class HeadingTold(nn.Module):
    """A student network also told the car's heading (not the paper's student).

    The (cos, sin) of the drone's yaw relative to the car's nose
    (:func:`nser.geometry.heading.heading_input`) is embedded (Linear 2→32, GELU) and joins
    the pooled image features at the head's first layer. On a car whose shape no training car
    had, the image alone cannot tell its nose from its tail; the heading, which the
    heading-ordered teacher also flies by (the goal's heading and the drone's compass), can.
    """

    EMBED = 32

    def __init__(self, base: nn.Module) -> None:
        super().__init__()
        c_in = base.head[2].in_features
        base.head[2] = nn.Linear(c_in + self.EMBED, base.head[2].out_features)
        self.base = base
        self.embed = nn.Sequential(nn.Linear(2, self.EMBED), nn.GELU())
        self.train_channels_last = base.train_channels_last

    def forward(self, x: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
        head = self.base.head
        pooled = head[1](head[0](self.base.trunk(x)))  # average pool, flatten
        told = self.embed(heading.to(pooled.dtype))
        return head[2:](torch.cat([pooled, told], dim=1))


ARCHS: dict[str, type[nn.Module]] = {"student": StudentNet, "student_fast": StudentFast}


def build_student(name: str, heading_input: bool = False) -> nn.Module:
    """The student network named ``name``: ``student`` (paper) or ``student_fast``; told the
    heading (:class:`HeadingTold`) with ``heading_input``."""
    if name not in ARCHS:
        raise ConfigError(f"model.arch={name!r} is not a student; choose one of {sorted(ARCHS)}.")
    net = ARCHS[name]()
    return HeadingTold(net) if heading_input else net


def count_flops(
    model: nn.Module, input_shape: tuple[int, ...] = (1, 3, INPUT_SIZE, INPUT_SIZE)
) -> int:
    """FLOPs of one forward pass (2 per multiply-add; convolutions and matmuls, as torch counts)."""
    was_training = model.training
    p = next(model.parameters(), None)
    device = p.device if p is not None else torch.device("cpu")
    model.eval()
    args = [torch.zeros(input_shape, device=device)]
    if isinstance(model, HeadingTold):
        args.append(torch.zeros(input_shape[0], 2, device=device))
    try:
        with torch.no_grad(), FlopCounterMode(display=False) as counter:
            model(*args)
    finally:
        model.train(was_training)
    return int(counter.get_total_flops())


# --- torch versions of the label maps (the numpy ones live in nser.data.normalization) ---------
def _denormalize_t(y: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    return lo + (y.clamp(-1.0, 1.0) + 1.0) * 0.5 * (hi - lo)


def _round_pcmd_t(x: torch.Tensor) -> torch.Tensor:
    """Symmetric rounding (half away from zero) and clamping, as in normalization.round_pcmd."""
    r = torch.sign(x) * torch.floor(x.abs() + 0.5)
    return r.clamp(-PCMD_LIMIT, PCMD_LIMIT)


# --- LightningModule --------------------------------------------------------------------------
class StudentModule(L.LightningModule):
    """Distils the teacher: MSE between the student's tanh outputs and the normalised commands.

    Hyper-parameters (all saved in checkpoints): ``arch`` (student | student_fast), ``lr``,
    ``weight_decay``, ``lr_schedule`` (constant | cosine), ``bounds`` (the label bounds as
    ``{"lo": [3], "hi": [3]}``; a preset name or CommandBounds is accepted and stored as that
    dict), ``image_size`` (input side), ``heading_input`` (told the car's heading too:
    :class:`HeadingTold`).

    Batches are ``(image, label, cmd)`` from :class:`nser.data.student_data.StudentDataset`,
    and ``heading`` (N, 2) fourth for a student told the heading: the normalised label drives
    the loss, the teacher's integer command the PCMD error.
    Logged: ``train/loss`` (per step), ``train/loss_epoch``, ``val/loss`` (per epoch; monitor it
    for early stopping and checkpoints), ``val/mae_pcmd`` and ``val/mae_pcmd_{roll,pitch,yaw}``
    (mean absolute error in integer PCMD percent); the same with ``test/`` in ``trainer.test``.
    """

    def __init__(
        self,
        arch: str = "student",
        lr: float = 1e-3,
        bounds: Mapping | str | CommandBounds | None = "sim",
        weight_decay: float = 0.0,
        image_size: int = INPUT_SIZE,
        lr_schedule: str = "constant",
        heading_input: bool = False,
    ) -> None:
        super().__init__()
        if not (isinstance(lr, (int, float)) and lr > 0):
            raise ConfigError(f"model.lr={lr!r} must be a number > 0.")
        if not (isinstance(weight_decay, (int, float)) and weight_decay >= 0):
            raise ConfigError(f"model.weight_decay={weight_decay!r} must be a number >= 0.")
        if not (isinstance(image_size, int) and image_size >= 32):
            raise ConfigError(f"model.image_size={image_size!r} must be an integer >= 32.")
        check_choice("model.lr_schedule", lr_schedule, LR_SCHEDULES)
        b = resolve_bounds(bounds)
        # save the resolved bounds as plain lists (save_hyperparameters reads the local
        # variables): the checkpoint must de-normalise by itself, and loggers write YAML
        bounds = b.to_dict()
        self.save_hyperparameters()
        self.bounds = b
        self.heading_input = bool(heading_input)
        self.net = build_student(arch, self.heading_input)
        self.loss_fn = nn.MSELoss()
        self.register_buffer("bound_lo", torch.tensor(b.lo, dtype=torch.float32), persistent=False)
        self.register_buffer("bound_hi", torch.tensor(b.hi, dtype=torch.float32), persistent=False)
        self.inference_precision = "fp32"
        self.channels_last = False
        # Lightning's model summary then shows input/output shapes and the FLOPs a frame
        x = torch.zeros(1, 3, image_size, image_size)
        self.example_input_array = (x, torch.zeros(1, 2)) if self.heading_input else x

    def forward(self, x: torch.Tensor, heading: torch.Tensor | None = None) -> torch.Tensor:
        """Normalised commands in [−1, 1], shape (N, 3); ``heading`` (N, 2) for a student told
        the heading."""
        if self.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        if not self.heading_input:
            return self.net(x)
        if heading is None:
            raise DataError(
                "this student is told the car's heading (model.heading_input=true) and was "
                "given none: train it on label tables with yaw and car_heading columns."
            )
        return self.net(x, heading)

    def _inputs(self, batch) -> tuple[torch.Tensor, ...]:
        """The network's inputs of a batch: the images, and the headings when told them."""
        if not self.heading_input:
            return (batch[0],)
        if len(batch) < 4:
            raise DataError(
                "this student is told the car's heading (model.heading_input=true), but its "
                "batches carry none: build the data with StudentDataModule(heading=True)."
            )
        return batch[0], batch[3]

    def set_layout(self, channels_last: bool) -> None:
        """Memory layout of the network's weights and of the inputs :meth:`forward` passes on."""
        self.net.to(memory_format=torch.channels_last if channels_last else torch.contiguous_format)
        self.channels_last = bool(channels_last)

    def on_fit_start(self) -> None:
        """Train in each network's fastest memory layout (``train_channels_last``)."""
        self.__dict__["_inference_net"] = None  # a converted copy would hold stale weights
        self.set_layout(self.net.train_channels_last)

    def to_pcmd(self, y: torch.Tensor) -> torch.Tensor:
        """Normalised outputs → integer-valued PCMD (float tensor) with this model's bounds."""
        return _round_pcmd_t(_denormalize_t(y, self.bound_lo, self.bound_hi))

    def training_step(self, batch, batch_idx: int) -> torch.Tensor:
        x, y = batch[0], batch[1]
        loss = self.loss_fn(self(*self._inputs(batch)).float(), y)
        self.log("train/loss", loss, on_step=True, on_epoch=False, prog_bar=True)
        self.log("train/loss_epoch", loss, on_step=False, on_epoch=True, batch_size=len(x))
        return loss

    def _evaluate(self, batch, prefix: str) -> torch.Tensor:
        x, y = batch[0], batch[1]
        n = len(x)
        y_hat = self(*self._inputs(batch)).float()
        loss = self.loss_fn(y_hat, y)
        cmd = batch[2].float() if len(batch) > 2 else self.to_pcmd(y)
        err = (self.to_pcmd(y_hat) - cmd).abs()  # (N, 3) in PCMD percent
        self.log(f"{prefix}/loss", loss, on_step=False, on_epoch=True, prog_bar=True, batch_size=n)
        self.log(f"{prefix}/mae_pcmd", err.mean(), on_step=False, on_epoch=True, batch_size=n)
        for i, axis in enumerate(AXES):
            self.log(f"{prefix}/mae_pcmd_{axis}", err[:, i].mean(), on_epoch=True, batch_size=n)
        return loss

    def validation_step(self, batch, batch_idx: int) -> torch.Tensor:
        return self._evaluate(batch, "val")

    def test_step(self, batch, batch_idx: int) -> torch.Tensor:
        return self._evaluate(batch, "test")

    def predict_step(self, batch, batch_idx: int) -> torch.Tensor:
        """Integer PCMD commands (N, 3) as an int64 tensor."""
        inputs = self._inputs(batch) if isinstance(batch, (list, tuple)) else (batch,)
        return self.to_pcmd(self(*inputs)).long()

    def configure_optimizers(self):
        """Adam at ``lr`` (the paper's); ``lr_schedule=cosine`` anneals it to 5 % over
        ``trainer.max_epochs`` (short CPU trainings then end on a settled model, not on the
        epoch-to-epoch noise of a constant rate)."""
        opt = torch.optim.Adam(
            self.parameters(), lr=self.hparams.lr, weight_decay=self.hparams.weight_decay
        )
        if self.hparams.get("lr_schedule", "constant") == "constant":
            return opt
        epochs = max(1, int(getattr(self.trainer, "max_epochs", None) or 1))
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(
            opt, T_max=epochs, eta_min=0.05 * self.hparams.lr
        )
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "epoch"}}

    def set_inference_precision(self, precision: str = "auto", conv: str = "direct") -> str:
        """Run :meth:`predict_pcmd` in ``fp32`` or ``bf16`` (``auto``: bf16 on CPUs with native
        bf16, see :mod:`nser.core.precision`), channels-last, where oneDNN's batch-1 convolutions
        are fastest (2 cores: paper student bf16 12.6 vs 21 ms, fp32 43 vs 45; student_fast bf16
        7.9 vs 11.2, fp32 9.8 vs 12.2). Returns the precision chosen.

        ``conv="winograd"``: fp32 with batch norm folded and the 3×3 convolutions computed by
        Winograd F(4×4, 3×3) (:mod:`nser.deploy.winograd`; the same outputs to rounding, about
        a third less time for the paper's student). ``auto`` then means fp32; bf16 is refused.
        """
        from nser.core.precision import resolve_inference_precision

        check_choice("controller.conv", conv, INFERENCE_CONVS)
        if conv == "winograd":
            if self.heading_input:
                raise ConfigError(
                    "controller.conv=winograd does not convert a student told the heading "
                    "(model.heading_input): fly it with controller.conv=direct."
                )
            if precision not in ("auto", "fp32"):
                raise ConfigError(
                    f"controller.conv=winograd runs in fp32, not precision={precision!r}: set "
                    "controller.precision=fp32 (or auto), or controller.conv=direct for bf16."
                )
            from nser.deploy.winograd import to_winograd

            # kept out of the module tree (a plain attribute), so checkpoints never carry it
            self.__dict__["_inference_net"] = to_winograd(self.net)[0].to(self.device)
            self.set_layout(channels_last=False)
            self.inference_precision = "fp32"
            return "fp32"
        self.__dict__["_inference_net"] = None
        chosen = resolve_inference_precision(precision, str(self.device), "controller.precision")
        self.set_layout(channels_last=True)
        self.inference_precision = chosen
        return chosen

    @property
    def inference_conv(self) -> str:
        """``winograd`` when :meth:`set_inference_precision` converted the network, else ``direct``."""
        return "direct" if self.__dict__.get("_inference_net") is None else "winograd"

    @torch.inference_mode()
    def predict_pcmd(
        self, rgb: np.ndarray, rounded: bool = True, heading: np.ndarray | None = None
    ) -> np.ndarray:
        """One RGB uint8 frame (H, W, 3) → integer PCMD (roll, pitch, yaw), shape (3,); with
        ``rounded=False`` the de-normalised command before rounding (float64). A student told
        the heading needs ``heading``, the (2,) :func:`~nser.geometry.heading.heading_input`.

        Same preprocessing as training (:func:`nser.data.student_data.preprocess`), eval-mode
        batch norm, this checkpoint's bounds, :attr:`inference_precision` (fp32 by default).
        """
        from nser.core.precision import inference_autocast
        from nser.data.student_data import preprocess

        was_training = self.training
        self.eval()
        try:
            x = preprocess(rgb, self.hparams.image_size).unsqueeze(0).to(self.device)
            h = None
            if heading is not None:
                h = torch.as_tensor(
                    np.asarray(heading, np.float32).reshape(1, 2), device=self.device
                )
            fused = self.__dict__.get("_inference_net")
            with inference_autocast(self.inference_precision, str(self.device)):
                y = (fused(x) if fused is not None else self(x, h))[0].float()
        finally:
            self.train(was_training)
        if not rounded:
            return _denormalize_t(y, self.bound_lo, self.bound_hi).cpu().numpy().astype(np.float64)
        return self.to_pcmd(y).cpu().numpy().astype(np.int64)
