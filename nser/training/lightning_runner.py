"""Fit a LightningModule from config: trainer, loggers, checkpoints, early stopping, resume.

The trainer group (``trainer=cpu|auto|ddp|ddp_spawn_cpu``) sets accelerator/devices/strategy/
num_nodes/sync_batchnorm; the logger group (``logger=[csv,tensorboard,wandb]``) may select several
trackers at once (:mod:`nser.training.tracking`). A run interrupted and started again with the
same ``hydra.run.dir`` resumes from ``checkpoints/last.ckpt``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import lightning as L
from lightning.pytorch.callbacks import EarlyStopping, LearningRateMonitor, ModelCheckpoint

from nser.core.errors import ConfigError
from nser.core.precision import resolve_train_precision
from nser.training.tracking import build_loggers, finish_loggers, patch_lightning_ddp_for_hydra

log = logging.getLogger(__name__)

__all__ = ["build_loggers", "fit"]

STRATEGIES_SUBPROCESS = (
    "ddp",
    "ddp_find_unused_parameters_true",
    "ddp_find_unused_parameters_false",
)


def _checkpoint_state(path: Path) -> dict[str, Any]:
    """Epoch and ModelCheckpoint state stored in a checkpoint: with ``ddp_spawn`` the trained
    state lives in the worker processes and only the best path comes back to this one."""
    import torch

    try:
        ck = torch.load(str(path), map_location="cpu", weights_only=False)
    except (OSError, RuntimeError, EOFError):
        return {}
    state = {"epoch": ck.get("epoch")}
    for key, cb in (ck.get("callbacks") or {}).items():
        if str(key).startswith("ModelCheckpoint") and isinstance(cb, dict):
            score = cb.get("best_model_score")
            state["best_model_score"] = float(score) if score is not None else None
    return state


DDP_ENV = ("MASTER_ADDR", "MASTER_PORT", "NODE_RANK", "LOCAL_RANK", "WORLD_SIZE")


def _end_distributed(env_before: dict[str, str | None]) -> None:
    """After a ``ddp`` fit that launched its own ranks: close the process group and drop the
    variables Lightning set, so the next job of a multirun (same process) starts a new group."""
    import os

    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()
    for key, value in env_before.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


def check_trainer(t: Mapping[str, Any]) -> None:
    """Clear errors for trainer settings this machine cannot run (before Lightning's own)."""
    acc = str(t.get("accelerator", "auto"))
    if acc in ("gpu", "cuda"):
        import torch

        if not torch.cuda.is_available():
            raise ConfigError(
                f"trainer.accelerator={acc} but no CUDA GPU is visible here; use trainer=cpu, "
                "trainer=auto, or trainer=ddp_spawn_cpu to try data-parallel training on the CPU."
            )
    if bool(t.get("sync_batchnorm", False)) and acc == "cpu":
        raise ConfigError(
            "trainer.sync_batchnorm=true synchronises batch norm across GPUs only; set "
            "trainer.sync_batchnorm=false with trainer.accelerator=cpu."
        )
    if int(t.get("num_nodes", 1)) < 1:
        raise ConfigError(f"trainer.num_nodes={t.get('num_nodes')!r} must be >= 1.")


def fit(
    module: L.LightningModule,
    datamodule: L.LightningDataModule,
    cfg: Mapping[str, Any],
    out: Path,
    monitor: str,
    mode: str = "min",
    early_stopping: Mapping[str, Any] | None = None,
    finish: bool = True,
) -> dict[str, Any]:
    """Train with checkpoints in ``out/checkpoints`` and return the best score and paths.

    ``finish=False`` leaves the loggers open (returned under ``"loggers"``, to be popped) so the
    caller can log held-out results into the same run before :func:`finish_loggers`."""
    t = dict(cfg["trainer"])
    check_trainer(t)
    ckdir = out / "checkpoints"
    callbacks: list = [
        ModelCheckpoint(
            dirpath=str(ckdir),
            filename="best",
            monitor=monitor,
            mode=mode,
            save_last=True,
            save_top_k=1,
        )
    ]
    if early_stopping and early_stopping.get("enabled", False):
        callbacks.append(
            EarlyStopping(
                monitor=monitor,
                mode=mode,
                patience=int(early_stopping["patience"]),
                min_delta=float(early_stopping["min_delta"]),
            )
        )
    loggers = build_loggers(cfg.get("logger"), out, str(cfg.get("experiment_name", "train")), cfg)
    if loggers:
        callbacks.append(LearningRateMonitor(logging_interval="epoch"))
    strategy = t.get("strategy", "auto")
    if str(strategy) in STRATEGIES_SUBPROCESS:
        # ranks > 0 re-run this job alone, not the whole command line (multirun, sweeps)
        patch_lightning_ddp_for_hydra(str(cfg.get("entry_module", "nser.train")))
    precision = resolve_train_precision(t.get("precision", "32-true"), t.get("accelerator", "auto"))
    if str(t.get("precision")) == "auto":
        log.info("trainer.precision=auto -> %s", precision)
    trainer = L.Trainer(
        accelerator=t.get("accelerator", "auto"),
        devices=t.get("devices", "auto"),
        strategy=strategy,
        num_nodes=int(t.get("num_nodes", 1)),
        sync_batchnorm=bool(t.get("sync_batchnorm", False)),
        precision=precision,
        max_epochs=int(t["max_epochs"]),
        min_epochs=int(t.get("min_epochs", 1)),
        limit_train_batches=t.get("limit_train_batches", 1.0),
        limit_val_batches=t.get("limit_val_batches", 1.0),
        log_every_n_steps=int(t.get("log_every_n_steps", 10)),
        deterministic=t.get("deterministic", False),
        enable_progress_bar=bool(t.get("progress_bar", True)),
        logger=loggers or False,
        callbacks=callbacks,
        default_root_dir=str(out),
        gradient_clip_val=t.get("gradient_clip_val"),
        num_sanity_val_steps=int(t.get("num_sanity_val_steps", 0)),
    )
    last = ckdir / "last.ckpt"
    ckpt_path = str(last) if last.is_file() and t.get("resume", True) else None
    if ckpt_path:
        log.info("resuming from %s", ckpt_path)
    import os

    env_before = {k: os.environ.get(k) for k in DDP_ENV}
    launches_ranks = str(strategy) in STRATEGIES_SUBPROCESS and env_before["LOCAL_RANK"] is None
    status = "failed"
    try:
        trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt_path)
        status = "success"
    finally:
        if finish or status != "success":
            finish_loggers(loggers, status)
        if launches_ranks:
            _end_distributed(env_before)
    ck = callbacks[0]
    score = ck.best_model_score
    epochs = int(trainer.current_epoch)
    best_path = ck.best_model_path or (str(last) if last.is_file() else None)
    if score is None and best_path and Path(best_path).is_file():  # ddp_spawn: read it back
        state = _checkpoint_state(Path(best_path))
        score = state.get("best_model_score")
        if last.is_file():
            epochs = max(epochs, int(_checkpoint_state(last).get("epoch") or 0) + 1)
    best = float(score) if score is not None and math.isfinite(float(score)) else None
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if v.numel() == 1}
    return {
        "best_checkpoint": best_path,
        "last_checkpoint": str(last) if last.is_file() else None,
        "monitor": monitor,
        "best_score": best,
        "epochs": epochs,
        "strategy": str(strategy),
        "precision": str(precision),
        "world_size": int(trainer.world_size),
        "metrics": metrics,
        "objective": best,
        "global_rank": trainer.global_rank,
        **({} if finish else {"loggers": loggers}),
    }
