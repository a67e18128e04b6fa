"""Experiment tracking shared by every trainer: loggers from the ``logger`` group, provenance
(resolved config + git commit) in each run, YOLO epochs through the same loggers, and the glue
that keeps Lightning ``ddp`` and Hydra sweeps from stepping on each other.

- ``logger=csv|tensorboard|wandb`` or several at once (``logger=[csv,wandb]``): each file of
  ``conf/logger`` is packaged at ``logger.<name>``, so a list composes into one mapping;
- every run writes ``resolved_config.yaml`` (the resolved config and the git commit) into its
  run folder and logs the same as hyperparameters in each logger;
- wandb (``logger.wandb.mode=auto``) runs online when credentials are configured
  (``WANDB_API_KEY``, ``wandb login``'s netrc entry or a wandb settings file) and offline
  otherwise, said in the log; one wandb run per Hydra job, its folder inside the job's folder.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import shutil
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml
from omegaconf import OmegaConf

from nser.core.errors import ConfigError
from nser.core.io import atomic_write_text
from nser.core.paths import git_commit

log = logging.getLogger(__name__)

RESOLVED_CONFIG = "resolved_config.yaml"
LOGGER_KINDS = ("csv", "tensorboard", "wandb")
WANDB_MODES = ("auto", "online", "offline", "disabled")


# --- provenance -------------------------------------------------------------------------------
def provenance(config: Mapping[str, Any]) -> dict[str, Any]:
    """What each logger records as hyperparameters: the resolved config and the commit."""
    return {"config": dict(config), "git_commit": git_commit()}


def write_resolved_config(out: Path, config: Mapping[str, Any], job: str) -> Path:
    """``resolved_config.yaml`` in the run folder: Hydra's ``.hydra/config.yaml`` keeps the
    interpolations (``${now:...}``, ``${oc.select:...}``); this is what the run actually used,
    and what ``nser.evaluate ckpt=...`` and ``nser.merge`` read back."""
    doc = {**dict(config), "_run": {"job": job, "git_commit": git_commit(), "output_dir": str(out)}}
    path = Path(out) / RESOLVED_CONFIG
    atomic_write_text(path, yaml.safe_dump(doc, sort_keys=False, allow_unicode=True))
    return path


def read_run_config(run_dir: Path) -> dict[str, Any] | None:
    """The config a run used: ``resolved_config.yaml``, else Hydra's ``.hydra/config.yaml``
    (resolved here; None when neither exists or it cannot be resolved)."""
    run_dir = Path(run_dir)
    p = run_dir / RESOLVED_CONFIG
    if p.is_file():
        return yaml.safe_load(p.read_text()) or {}
    p = run_dir / ".hydra" / "config.yaml"
    if not p.is_file():
        return None
    from omegaconf import OmegaConf

    try:
        return OmegaConf.to_container(OmegaConf.load(p), resolve=True)  # type: ignore[return-value]
    except Exception as exc:  # noqa: BLE001 - an unresolvable saved config is reported, not fatal
        log.warning("cannot resolve %s (%s); using it unresolved", p, exc)
        return OmegaConf.to_container(OmegaConf.load(p), resolve=False)  # type: ignore[return-value]


# --- Hydra context ----------------------------------------------------------------------------
def hydra_context() -> dict[str, Any]:
    """Mode and folders of the current Hydra job (empty outside Hydra): names wandb runs/groups."""
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        hc = HydraConfig.get()
    except (ImportError, ValueError):
        return {}
    multirun = hc.mode == RunMode.MULTIRUN
    return {
        "multirun": multirun,
        "sweep_dir": str(hc.sweep.dir) if multirun else None,
        "job_num": int(hc.job.num) if multirun and hc.job.get("num") is not None else None,
        # None for a config composed by Hydra's compose API (no run folder: the working directory)
        "output_dir": OmegaConf.select(hc, "runtime.output_dir", default=None),
        "task_overrides": list(hc.overrides.task),
    }


# --- loggers ----------------------------------------------------------------------------------
def wandb_mode(requested: str) -> str:
    """``auto``: the user's ``WANDB_MODE`` when they set one, else online with credentials
    (:func:`nser._offline.wandb_credentials`) and offline without; said in one log line."""
    from nser import _offline

    requested = str(requested or "auto")
    if requested not in WANDB_MODES:
        raise ConfigError(
            f"logger.wandb.mode={requested!r} is unknown; choose one of {', '.join(WANDB_MODES)}."
        )
    if requested != "auto":
        return requested
    env = os.environ.get("WANDB_MODE")
    if env in ("online", "offline", "disabled", "dryrun") and not _offline.WANDB_MODE_SET_HERE:
        mode = "offline" if env == "dryrun" else env
        log.info("logger.wandb.mode=auto -> %s (WANDB_MODE=%s)", mode, env)
        return mode
    source = _offline.wandb_credentials()
    if source:
        log.info("logger.wandb.mode=auto -> online (wandb credentials in %s)", source)
        return "online"
    log.info(
        "logger.wandb.mode=auto -> offline (no wandb credentials: WANDB_API_KEY, ~/.netrc or a "
        "wandb settings file; `wandb login` to log online, `wandb sync` uploads offline runs)"
    )
    return "offline"


def _run_names(out: Path, experiment: str) -> tuple[str, str | None]:
    """(run name, group): ``<experiment>/<run folder>``; a multirun groups by its sweep folder."""
    ctx = hydra_context()
    if ctx.get("multirun"):
        sweep = Path(ctx["sweep_dir"]).name
        return f"{experiment}/{sweep}/{Path(out).name}", f"{experiment}/{sweep}"
    return f"{experiment}/{Path(out).name}", None


def wandb_logger(lc: Mapping[str, Any], out: Path, name: str):
    """A Lightning ``WandbLogger`` whose run lives in ``<out>/wandb``: one run per Hydra job
    (its id derives from the output folder, so a resumed job continues its own run)."""
    try:
        import wandb  # noqa: F401
        from lightning.pytorch.loggers import WandbLogger
    except ImportError as exc:
        raise ConfigError(
            "logger=wandb needs the wandb package: `pip install -e '.[dev]'` (or `pip install wandb`),"
            " or choose logger=csv / logger=tensorboard."
        ) from exc
    mode = wandb_mode(lc.get("mode", "auto"))
    os.environ["WANDB_MODE"] = mode  # the run's mode, also for wandb code that reads the variable
    os.environ.setdefault("WANDB_SILENT", "true")
    run_name, group = _run_names(out, name)
    run_id = lc.get("id") or hashlib.sha1(str(Path(out).resolve()).encode()).hexdigest()[:16]
    kw: dict[str, Any] = {}
    for key in ("entity", "tags", "notes", "job_type"):
        if lc.get(key):
            kw[key] = list(lc[key]) if key == "tags" else lc[key]
    (Path(out) / "wandb").mkdir(parents=True, exist_ok=True)
    log.info("wandb run %s (%s) in %s", run_name, mode, Path(out) / "wandb")
    return WandbLogger(
        name=lc.get("name") or run_name,
        save_dir=str(out),
        project=str(lc.get("project") or "nser"),
        id=run_id,
        group=lc.get("group") or group,
        log_model=lc.get("log_model", False),
        mode=mode,
        resume="allow",
        **kw,
    )


def _csv_logger(out: Path):
    from lightning.pytorch.loggers import CSVLogger

    return CSVLogger(str(out), name="csv", version="")


def _tensorboard_logger(out: Path):
    from lightning.pytorch.loggers import TensorBoardLogger

    return TensorBoardLogger(str(out), name="tensorboard", version="", default_hp_metric=False)


def build_loggers(
    cfg: Mapping[str, Any] | None, out: Path, name: str, config: Mapping[str, Any]
) -> list:
    """Loggers selected in the ``logger`` group; each records the resolved config and commit,
    and ``resolved_config.yaml`` is written into the run folder (and into the wandb run)."""
    if cfg is not None and not isinstance(cfg, Mapping):
        raise ConfigError(
            f"logger must be a mapping of logger configs (got {cfg!r}); select them with "
            "logger=csv, logger=tensorboard, logger=wandb or logger=[csv,wandb]."
        )
    loggers = []
    for key, lc in (cfg or {}).items():
        if not lc or not lc.get("enabled", True):
            continue
        kind = lc.get("kind", key)
        if kind == "csv":
            lg = _csv_logger(out)
        elif kind == "tensorboard":
            lg = _tensorboard_logger(out)
        elif kind == "wandb":
            lg = wandb_logger(lc, out, name)
        else:
            raise ConfigError(
                f"logger.{key}.kind={kind!r} is unknown; choose one of {', '.join(LOGGER_KINDS)}."
            )
        loggers.append(lg)
    if not _is_rank_zero():
        return loggers  # Lightning's loggers are rank-zero only; nothing to record here
    cfg_file = write_resolved_config(out, config, "train")
    hp = provenance(config)
    for lg in loggers:
        lg.log_hyperparams(hp)
        if _is_wandb(lg):
            _save_into_wandb_run(lg.experiment, cfg_file)
    return loggers


def _save_into_wandb_run(run: Any, path: Path) -> None:
    """A copy of ``path`` in the wandb run's files (self-contained offline folder; ``wandb sync``
    uploads it)."""
    files = getattr(run, "dir", None)
    if not files or not hasattr(run, "save"):
        return  # a disabled run
    target = Path(files) / path.name
    shutil.copyfile(path, target)
    run.save(str(target), base_path=str(files), policy="now")


def _is_wandb(lg: Any) -> bool:
    return type(lg).__name__ == "WandbLogger"


def _is_rank_zero() -> bool:
    from lightning.pytorch.utilities.rank_zero import rank_zero_only

    return int(getattr(rank_zero_only, "rank", 0) or 0) == 0


def log_metrics(loggers: Sequence[Any], metrics: Mapping[str, Any], step: int) -> None:
    """Log finite scalars to every logger (for trainers outside Lightning, e.g. ultralytics)."""
    clean = {}
    for k, v in metrics.items():
        try:
            f = float(v)
        except (TypeError, ValueError):
            continue
        if math.isfinite(f):
            clean[str(k)] = f
    if not clean:
        return
    for lg in loggers:
        lg.log_metrics(clean, step=step)
        if hasattr(lg, "save"):
            lg.save()


def finish_loggers(loggers: Sequence[Any], status: str = "success") -> None:
    """Flush every logger and close the wandb run, so the next job of a multirun (same process)
    opens its own run instead of reusing this one."""
    for lg in loggers:
        try:
            lg.finalize(status)
        except Exception as exc:  # noqa: BLE001 - a logger that fails to flush must not fail the job
            log.warning("logger %s did not finalize: %s", type(lg).__name__, exc)
    if any(_is_wandb(lg) for lg in loggers):
        import wandb

        if wandb.run is not None:
            wandb.finish(exit_code=0 if status == "success" else 1)


# --- YOLO (ultralytics) through the same loggers -----------------------------------------------
def _yolo_epoch_metrics(trainer: Any) -> dict[str, float]:
    m: dict[str, float] = {}
    try:
        m.update(trainer.label_loss_items(trainer.tloss, prefix="train"))
    except Exception:  # noqa: BLE001 - the loss items are optional
        pass
    m.update(getattr(trainer, "metrics", None) or {})
    m.update(getattr(trainer, "lr", None) or {})
    m["epoch"] = int(trainer.epoch)
    return {k: float(v) for k, v in m.items() if _is_number(v)}


def _is_number(v: Any) -> bool:
    try:
        float(v)
        return True
    except (TypeError, ValueError):
        return False


def yolo_epoch_line(metrics: Mapping[str, float], epoch: int, epochs: int, seconds: float) -> str:
    """One progress line for a YOLO epoch (ultralytics prints nothing with YOLO_VERBOSE=false)."""
    train = " ".join(
        f"{k.split('/', 1)[1]} {metrics[k]:.3f}"
        for k in ("train/box_loss", "train/seg_loss", "train/cls_loss")
        if k in metrics
    )
    val = " ".join(
        f"{name} {metrics[k]:.3f}"
        for name, k in (("mAP50", "metrics/mAP50(M)"), ("mAP50-95", "metrics/mAP50-95(M)"))
        if k in metrics
    )
    left = max(0, epochs - epoch - 1) * seconds
    eta = f", about {left / 60:.0f} min left" if left >= 60 else f", about {left:.0f} s left"
    return (
        f"YOLO epoch {epoch + 1}/{epochs}: train {train or '-'} | val mask {val or '-'} | "
        f"{seconds:.1f} s{eta if epoch + 1 < epochs else ''}"
    )


class YoloTracking:
    """Ultralytics callbacks: one progress line an epoch in the log (losses, mask mAP, time
    left), and each epoch's losses, validation metrics and learning rates sent to nser's loggers
    (ultralytics' own wandb/tensorboard integrations stay off: one tracker).

    Multi-GPU YOLO runs train in ultralytics' own subprocesses where callbacks do not travel;
    :meth:`replay_results` then logs ``results.csv`` after training instead."""

    def __init__(self, loggers: Sequence[Any]) -> None:
        self.loggers = list(loggers)
        self.epochs_logged = 0
        self._t0: float | None = None

    def on_train_epoch_start(self, trainer: Any) -> None:
        import time

        self._t0 = time.perf_counter()

    def on_fit_epoch_end(self, trainer: Any) -> None:
        import time

        if int(getattr(trainer, "rank", -1) or -1) > 0:
            return
        epoch = int(trainer.epoch)
        epochs = int(getattr(trainer, "epochs", epoch + 1))
        if epoch >= epochs:
            # ultralytics' final validation of best.pt (it bumps the epoch past the last one)
            best = {f"best/{k}": v for k, v in (trainer.metrics or {}).items() if _is_number(v)}
            log.info(
                "YOLO best.pt: mask mAP50 %.3f, mAP50-95 %.3f",
                float(best.get("best/metrics/mAP50(M)", float("nan"))),
                float(best.get("best/metrics/mAP50-95(M)", float("nan"))),
            )
            log_metrics(self.loggers, best, step=epoch)
            return
        metrics = _yolo_epoch_metrics(trainer)
        seconds = time.perf_counter() - self._t0 if self._t0 is not None else float("nan")
        log.info("%s", yolo_epoch_line(metrics, epoch, epochs, seconds))
        log_metrics(self.loggers, metrics, step=epoch)
        self.epochs_logged += 1

    def attach(self, model: Any) -> None:
        model.add_callback("on_train_epoch_start", self.on_train_epoch_start)
        model.add_callback("on_fit_epoch_end", self.on_fit_epoch_end)

    def replay_results(self, results_csv: Path) -> None:
        """Log ultralytics' ``results.csv`` rows when no epoch came through the callback."""
        if self.epochs_logged or not self.loggers or not Path(results_csv).is_file():
            return
        import pandas as pd

        df = pd.read_csv(results_csv)
        df.columns = [c.strip() for c in df.columns]
        for i, row in df.iterrows():
            step = int(row["epoch"]) - 1 if "epoch" in row else int(i)
            log_metrics(self.loggers, row.to_dict(), step=step)


def disable_ultralytics_integrations() -> None:
    """Keep ultralytics from opening its own wandb/tensorboard/mlflow/... runs (we log for it)."""
    from ultralytics import settings

    keys = ("clearml", "comet", "dvc", "mlflow", "raytune", "tensorboard", "wandb")
    if any(settings.get(k, False) for k in keys):
        settings.update({k: False for k in keys})


# --- Lightning ddp inside Hydra ----------------------------------------------------------------
def ddp_child_command(module: str, local_rank: int) -> tuple[list[str], str]:
    """The command Lightning's ``ddp`` launcher starts for ranks > 0 under Hydra.

    Lightning re-runs ``sys.argv``: inside a multirun that re-launches the whole sweep (duplicate
    sweep folders, every trial trained again). Instead each child runs *this job* alone: the
    job's own overrides (sweep values already chosen), in run mode, in this job's output folder,
    without writing a second ``.hydra``."""
    ctx = hydra_context()
    overrides = [o for o in ctx.get("task_overrides", []) if not o.startswith(("-m", "--multirun"))]
    out = ctx.get("output_dir") or os.getcwd()
    cmd = [sys.executable, "-m", module, *overrides]
    cmd += [
        f"hydra.run.dir={_quote(out)}",
        f"hydra.job.name={module.rsplit('.', 1)[-1]}_ddp_rank{local_rank}",
        "hydra.output_subdir=null",
        "hydra.mode=RUN",
    ]
    return cmd, os.getcwd()


def _quote(value: str) -> str:
    """Quote an override value for Hydra's parser (paths with ``=``, ``,`` or spaces)."""
    return '"' + str(value).replace("\\", "\\\\").replace('"', '\\"') + '"'


def patch_lightning_ddp_for_hydra(module: str = "nser.train") -> None:
    """Route Lightning's Hydra-aware subprocess command through :func:`ddp_child_command`
    (both the fabric launcher and the pytorch one, which imports the function by name)."""
    import importlib

    def command(local_rank: int) -> tuple[list[str], str]:
        return ddp_child_command(module, local_rank)

    for name in (
        "lightning.fabric.strategies.launchers.subprocess_script",
        "lightning.pytorch.strategies.launchers.subprocess_script",
    ):
        try:
            mod = importlib.import_module(name)
        except ImportError:  # pragma: no cover - lightning is a dependency
            continue
        if hasattr(mod, "_hydra_subprocess_cmd"):
            mod._hydra_subprocess_cmd = command  # type: ignore[attr-defined]


# --- Optuna sweeps ------------------------------------------------------------------------------
def optuna_trial_number(cfg: Any, trial: Any) -> None:
    """``hydra.sweeper.custom_search_space`` hook: pass the study's trial number to the job as
    ``optuna_trial=N`` (a one-value int "distribution" that no sampler samples), so each trial
    writes ``trial_<N>`` and a resumed study never reuses an earlier trial's folder."""
    trial.suggest_int("optuna_trial", trial.number, trial.number)
