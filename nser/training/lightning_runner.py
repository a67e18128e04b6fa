"""Fit a LightningModule from config: the Trainer and its callbacks built with
``hydra.utils.instantiate`` (the Lightning + Hydra way), loggers, checkpoints, resume.

- ``trainer=cpu|auto|ddp|ddp_spawn_cpu``: ``conf/trainer`` holds ``lightning.pytorch.Trainer``
  arguments under ``_target_``; any flag reaches the Trainer (``trainer.accumulate_grad_batches=2``,
  ``+trainer.FLAG=value`` for one the file does not list); null means Lightning's default;
- ``callbacks=default|tqdm`` (``conf/callbacks``): one ``_target_`` a callback; a null
  ``monitor``/``mode`` is the experiment's, a checkpoint's null ``dirpath`` ``<run dir>/checkpoints``;
- ``debug=fast_dev_run|overfit|profiler`` (``conf/debug``) set Trainer flags for a quick check;
- ``logger=[csv,tensorboard,wandb]`` may select several trackers (:mod:`nser.training.tracking`).

A run interrupted and started again with the same ``hydra.run.dir`` resumes from
``checkpoints/last.ckpt`` (``trainer.resume``).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import lightning as L
from lightning.pytorch.callbacks import LearningRateMonitor, ModelCheckpoint, ProgressBar

from nser.core.errors import ConfigError
from nser.core.precision import resolve_train_precision
from nser.training.tracking import build_loggers, finish_loggers, patch_lightning_ddp_for_hydra

log = logging.getLogger(__name__)

__all__ = ["build_callbacks", "build_loggers", "fit", "trainer_kwargs"]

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


NSER_TRAINER_KEYS = ("_target_", "resume")  # in conf/trainer, but not Trainer arguments


def trainer_kwargs(t: Mapping[str, Any]) -> dict[str, Any]:
    """The Trainer arguments of a ``trainer`` config: nser's own keys and nulls (Lightning's
    defaults) left out, ``precision=auto`` resolved for this machine. An unknown flag is a
    ConfigError naming it (not a TypeError from deep inside Lightning)."""
    import inspect

    kw = {k: v for k, v in t.items() if k not in NSER_TRAINER_KEYS and v is not None}
    allowed = set(inspect.signature(L.Trainer.__init__).parameters) - {"self"}
    unknown = sorted(set(kw) - allowed - {"logger", "callbacks", "default_root_dir"})
    if unknown:
        raise ConfigError(
            f"trainer.{unknown[0]} is not an argument of lightning.pytorch.Trainer; see "
            "https://lightning.ai/docs/pytorch/stable/common/trainer.html#trainer-flags for the flags."
        )
    for key in ("logger", "callbacks", "default_root_dir"):
        if key in kw:
            raise ConfigError(
                f"trainer.{key} is set by the job (the logger and callbacks groups, the run folder); "
                "use logger=..., callbacks=... or hydra.run.dir=... instead."
            )
    precision = resolve_train_precision(t.get("precision", "32-true"), t.get("accelerator", "auto"))
    if str(t.get("precision")) == "auto":
        log.info("trainer.precision=auto -> %s", precision)
    kw["precision"] = precision
    for key, value in kw.items():  # objects given as {_target_: ...}: a profiler, a strategy, ...
        if isinstance(value, Mapping) and "_target_" in value:
            from hydra.utils import instantiate

            try:
                kw[key] = instantiate(dict(value), _convert_="all")
            except Exception as exc:  # noqa: BLE001 - a wrong target or argument
                raise ConfigError(
                    f"trainer.{key} cannot be built ({exc.__cause__ or exc})."
                ) from exc
    return kw


def build_callbacks(
    cfg: Mapping[str, Any] | None,
    ckdir: Path,
    monitor: str,
    mode: str,
    with_logger: bool,
    progress_bar: bool,
) -> list:
    """The ``callbacks`` group's callbacks, instantiated (null entries skipped). A null
    ``monitor``/``mode`` takes the experiment's, a checkpoint's null ``dirpath`` is ``ckdir``;
    the learning-rate monitor needs a logger and a progress bar ``enable_progress_bar``."""
    from hydra.utils import instantiate

    if cfg is not None and not isinstance(cfg, Mapping):
        raise ConfigError(f"callbacks must be a mapping NAME: {{_target_: ...}} (got {cfg!r}).")
    out: list = []
    for name, c in (cfg or {}).items():
        if c is None:
            continue
        if not isinstance(c, Mapping) or "_target_" not in c:
            raise ConfigError(
                f"callbacks.{name} needs a _target_ (a callback class, e.g. "
                "lightning.pytorch.callbacks.EarlyStopping), or null to leave it out."
            )
        c = dict(c)
        for key, value in (("monitor", monitor), ("mode", mode), ("dirpath", str(ckdir))):
            if key in c and c[key] is None:
                c[key] = value
        try:
            cb = instantiate(c, _convert_="all")
        except Exception as exc:  # noqa: BLE001 - a wrong target or argument is a config error
            cause = exc.__cause__ or exc
            raise ConfigError(f"callbacks.{name} cannot be built ({cause}).") from exc
        if isinstance(cb, LearningRateMonitor) and not with_logger:
            continue
        if isinstance(cb, ProgressBar) and not progress_bar:
            continue
        out.append(cb)
    if not any(isinstance(cb, ModelCheckpoint) for cb in out):
        raise ConfigError(
            "callbacks has no ModelCheckpoint (callbacks.model_checkpoint): the job reports its "
            "best checkpoint and resumes from the last one; put it back (callbacks=default)."
        )
    return out


def fit(
    module: L.LightningModule,
    datamodule: L.LightningDataModule,
    cfg: Mapping[str, Any],
    out: Path,
    monitor: str,
    mode: str = "min",
    finish: bool = True,
) -> dict[str, Any]:
    """Train with checkpoints in ``out/checkpoints`` and return the best score and paths.

    ``finish=False`` leaves the loggers open (returned under ``"loggers"``, to be popped) so the
    caller can log held-out results into the same run before :func:`finish_loggers`."""
    from hydra.utils import get_class

    t = dict(cfg["trainer"])
    check_trainer(t)
    kw = trainer_kwargs(t)
    ckdir = out / "checkpoints"
    loggers = build_loggers(cfg.get("logger"), out, str(cfg.get("experiment_name", "train")), cfg)
    callbacks = build_callbacks(
        cfg.get("callbacks"),
        ckdir,
        monitor,
        mode,
        with_logger=bool(loggers),
        progress_bar=bool(kw.get("enable_progress_bar", True)),
    )
    strategy = kw.get("strategy", "auto")
    if str(strategy) in STRATEGIES_SUBPROCESS:
        # ranks > 0 re-run this job alone, not the whole command line (multirun, sweeps)
        patch_lightning_ddp_for_hydra(str(cfg.get("entry_module", "nser.train")))
    target = get_class(str(t.get("_target_", "lightning.pytorch.Trainer")))
    trainer = target(**kw, logger=loggers or False, callbacks=callbacks, default_root_dir=str(out))
    precision = kw["precision"]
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
    ck = next(cb for cb in callbacks if isinstance(cb, ModelCheckpoint))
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
        "trainer": {
            k: v if isinstance(v, str | int | float | bool) else type(v).__name__
            for k, v in kw.items()
        },
        "world_size": int(trainer.world_size),
        "metrics": metrics,
        "objective": best,
        "global_rank": trainer.global_rank,
        **({} if finish else {"loggers": loggers}),
    }
