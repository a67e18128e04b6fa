"""Fit a LightningModule from config: trainer, loggers, checkpoints, early stopping, resume.

The trainer group (``trainer=cpu|gpu|ddp|ddp_spawn``) sets accelerator/devices/strategy; the
logger group (``logger=[csv,tensorboard,wandb]``) may select several trackers at once. A run
interrupted and started again with the same ``hydra.run.dir`` resumes from ``checkpoints/last.ckpt``.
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
from nser.core.job import git_commit

log = logging.getLogger(__name__)


def build_loggers(
    cfg: Mapping[str, Any] | None, out: Path, name: str, config: Mapping[str, Any]
) -> list:
    """Loggers selected in the ``logger`` group; each records the resolved config and commit."""
    loggers = []
    for key, lc in (cfg or {}).items():
        if not lc or not lc.get("enabled", True):
            continue
        kind = lc.get("kind", key)
        if kind == "csv":
            from lightning.pytorch.loggers import CSVLogger

            lg = CSVLogger(str(out), name="csv", version="")
        elif kind == "tensorboard":
            from lightning.pytorch.loggers import TensorBoardLogger

            lg = TensorBoardLogger(str(out), name="tensorboard", version="")
        elif kind == "wandb":
            from nser.training.tracking import wandb_logger

            lg = wandb_logger(lc, out, name)
        else:
            raise ConfigError(
                f"logger.{key}.kind={kind!r} is unknown; choose csv, tensorboard or wandb."
            )
        loggers.append(lg)
    hp = {"config": dict(config), "git_commit": git_commit()}
    for lg in loggers:
        lg.log_hyperparams(hp)
    return loggers


def fit(
    module: L.LightningModule,
    datamodule: L.LightningDataModule,
    cfg: Mapping[str, Any],
    out: Path,
    monitor: str,
    mode: str = "min",
    early_stopping: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Train with checkpoints in ``out/checkpoints`` and return the best score and paths."""
    t = dict(cfg["trainer"])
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
    trainer = L.Trainer(
        accelerator=t.get("accelerator", "auto"),
        devices=t.get("devices", "auto"),
        strategy=t.get("strategy", "auto"),
        num_nodes=int(t.get("num_nodes", 1)),
        precision=t.get("precision", "32-true"),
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
    trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt_path)
    ck = callbacks[0]
    score = ck.best_model_score
    best = float(score) if score is not None and math.isfinite(float(score)) else None
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if v.numel() == 1}
    return {
        "best_checkpoint": ck.best_model_path or (str(last) if last.is_file() else None),
        "last_checkpoint": str(last) if last.is_file() else None,
        "monitor": monitor,
        "best_score": best,
        "epochs": int(trainer.current_epoch),
        "metrics": metrics,
        "objective": best,
        "global_rank": trainer.global_rank,
    }
