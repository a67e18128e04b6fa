"""The command line as a user drives it: ``--help`` of every job, tab completion, job names,
Trainer flags and callbacks from config, debug runs, required keys, and multiruns whose failed
jobs are recorded while the others run (basic sweeper and Optuna).

Everything runs in-process (Hydra's app called with a patched ``sys.argv``) on 12 synthetic
32² student frames, one epoch."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import yaml
from hydra.core.global_hydra import GlobalHydra
from lightning.pytorch.callbacks import Callback
from omegaconf import OmegaConf

from nser.app.job import CONF_DIR, command_name
from nser.core.errors import ConfigError

# every job: a top-level module of the package whose main() is a Hydra entry point (nser.app.job.cli)
JOBS = tuple(
    sorted(
        f.stem
        for f in (Path(CONF_DIR).parent / "nser").glob("*.py")
        if "return cli(" in f.read_text()
    )
)


def run_app(job: str, *args: str, monkeypatch) -> int:
    """``nser-<job> args`` in this process; returns its exit status."""
    import importlib

    mod = importlib.import_module(f"nser.{job}")
    GlobalHydra.instance().clear()
    monkeypatch.setattr(sys, "argv", [f"nser-{job}", *args])
    try:
        mod.main()
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    finally:
        GlobalHydra.instance().clear()
    return code


@pytest.fixture(scope="module")
def frames(tmp_path_factory) -> Path:
    from test_student import write_frames

    return write_frames(tmp_path_factory.mktemp("frames"))


def student(table: Path, *extra: str) -> list[str]:
    return [
        "experiment=student_pretrain_sim",
        f"data.labels=[{table}]",
        "model.arch=student_fast",
        "data.image_size=32",
        "data.batch_size=6",
        "data.num_workers=0",
        "data.copies=1",
        "trainer.max_epochs=1",
        "trainer.enable_progress_bar=false",
        "trainer.precision=32-true",
        "trainer.limit_val_batches=1",
        *extra,
    ]


# --- help, names, completion -------------------------------------------------------------------
@pytest.mark.parametrize("job", JOBS)
def test_help_of_every_job_exits_0_and_lists_its_groups(job, monkeypatch, capsys):
    assert run_app(job, "--help", monkeypatch=monkeypatch) == 0
    out = capsys.readouterr().out
    cmd = command_name(job)
    assert out.startswith(f"{cmd}: ") and f"Usage: {cmd} [OVERRIDES]" in out
    assert "powered by Hydra" not in out and "Traceback" not in out
    assert "-sc install=bash" in out


def test_train_help_lists_experiments_and_groups_without_an_experiment(monkeypatch, capsys):
    assert run_app("train", "--help", monkeypatch=monkeypatch) == 0
    out = capsys.readouterr().out
    for group in ("trainer: auto, cpu*", "callbacks: default*", "debug: fast_dev_run", "logger:"):
        assert group in out
    for exp in ("splitter_sim", "student_finetune_real", "student_pretrain_sim", "yolo_sim"):
        assert f"  {exp}: " in out  # with its one-line description
    assert "experiment_base" not in out  # the shared student settings are no experiment
    assert "choose experiment=NAME" in out
    # with an experiment: its composed configuration
    assert run_app("train", "--help", "experiment=yolo_sim", monkeypatch=monkeypatch) == 0
    assert "task: yolo" in capsys.readouterr().out


def test_tab_completion_of_a_console_command(monkeypatch, capsys):
    """Hydra's bash completion query for ``nser-train trainer=<TAB>`` (what the installed
    completion function asks)."""
    monkeypatch.setenv("COMP_LINE", "nser-train trainer=")
    assert run_app("train", "-sc", "query=bash", monkeypatch=monkeypatch) == 0
    assert set(capsys.readouterr().out.split()) == {
        "trainer=auto",
        "trainer=cpu",
        "trainer=ddp",
        "trainer=ddp_spawn_cpu",
    }
    assert run_app("train", "-sc", "install=bash", monkeypatch=monkeypatch) == 0
    assert "complete -o nospace -o default -F hydra_bash_completion nser-train" in (
        capsys.readouterr().out
    )


def test_console_scripts_cover_every_job():
    import tomllib

    root = Path(CONF_DIR).parent
    scripts = tomllib.loads((root / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts == {command_name(j): f"nser.{j}:main" for j in JOBS}


# --- Trainer and callbacks from config --------------------------------------------------------
class Probe(Callback):
    """A callback given on the command line (+callbacks.probe._target_=test_cli.Probe): writes
    what the Trainer it runs in was built with."""

    def __init__(self, path: str) -> None:
        self.path = Path(path)

    def on_train_start(self, trainer, pl_module) -> None:
        seen = {
            "accumulate_grad_batches": trainer.accumulate_grad_batches,
            "reload_dataloaders_every_n_epochs": trainer.reload_dataloaders_every_n_epochs,
            "callbacks": [type(c).__name__ for c in trainer.callbacks],
        }
        self.path.write_text(json.dumps(seen))


@pytest.mark.slow
def test_any_trainer_flag_and_a_config_callback_reach_the_trainer(frames, tmp_path, monkeypatch):
    """One tiny training: flags given with and without +, a callback from the command line; the
    job is named after the job (its log is train.log)."""
    out, probe = tmp_path / "run", tmp_path / "probe.json"
    code = run_app(
        "train",
        *student(frames),
        "trainer.accumulate_grad_batches=2",  # listed in conf/trainer
        "+trainer.reload_dataloaders_every_n_epochs=3",  # not listed: +
        "+callbacks.probe._target_=test_cli.Probe",
        f"+callbacks.probe.path={probe}",
        f"hydra.run.dir={out}",
        monkeypatch=monkeypatch,
    )
    assert code == 0
    seen = json.loads(probe.read_text())
    assert seen["accumulate_grad_batches"] == 2 and seen["reload_dataloaders_every_n_epochs"] == 3
    # the default group's callbacks plus the experiment's early stopping and the probe
    assert {"ModelCheckpoint", "EarlyStopping", "LearningRateMonitor", "Probe"} <= set(
        seen["callbacks"]
    )
    assert "RichProgressBar" not in seen["callbacks"]  # enable_progress_bar=false
    hp = yaml.safe_load((out / "csv" / "hparams.yaml").read_text())  # logged hyperparameters
    assert hp["config"]["trainer"]["accumulate_grad_batches"] == 2
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trainer"]["accumulate_grad_batches"] == 2
    assert (out / "train.log").is_file() and not (out / "job.log").exists()
    hydra_cfg = yaml.safe_load((out / ".hydra" / "hydra.yaml").read_text())["hydra"]
    assert hydra_cfg["job"]["name"] == "train"


def test_plus_sets_a_trainer_flag_that_conf_trainer_lists(monkeypatch, capsys):
    """``+trainer.accumulate_grad_batches=2`` works although the key exists (Hydra alone would
    refuse the +): the composed job config has it."""
    args = ("experiment=splitter_sim", "+trainer.accumulate_grad_batches=2", "--cfg", "job")
    assert run_app("train", *args, monkeypatch=monkeypatch) == 0
    assert yaml.safe_load(capsys.readouterr().out)["trainer"]["accumulate_grad_batches"] == 2


def test_trainer_and_callback_config_errors_name_the_key(tmp_path):
    from nser.training.lightning_runner import build_callbacks, trainer_kwargs

    with pytest.raises(ConfigError, match="trainer.acumulate_grad_batches is not an argument"):
        trainer_kwargs({"accelerator": "cpu", "acumulate_grad_batches": 2})
    with pytest.raises(ConfigError, match="trainer.callbacks is set by the job"):
        trainer_kwargs({"accelerator": "cpu", "callbacks": []})
    kw = trainer_kwargs(
        {"_target_": "x", "resume": True, "precision": "32-true", "min_epochs": None}
    )
    assert kw == {"precision": "32-true"}  # nser's keys and nulls (Lightning's defaults) left out
    with pytest.raises(ConfigError, match="callbacks.bad needs a _target_"):
        build_callbacks({"bad": {"patience": 1}}, tmp_path, "val/loss", "min", True, True)
    with pytest.raises(ConfigError, match="callbacks.es cannot be built"):
        build_callbacks(
            {"es": {"_target_": "lightning.pytorch.callbacks.EarlyStopping", "nope": 1}},
            tmp_path,
            "val/loss",
            "min",
            True,
            True,
        )
    with pytest.raises(ConfigError, match="no ModelCheckpoint"):
        build_callbacks({}, tmp_path, "val/loss", "min", True, True)
    cbs = build_callbacks(
        OmegaConf.to_container(OmegaConf.load(Path(CONF_DIR) / "callbacks" / "default.yaml")),
        tmp_path,
        "val/iou_parts",
        "max",
        with_logger=False,
        progress_bar=True,
    )
    names = [type(c).__name__ for c in cbs]
    assert names == ["ModelCheckpoint", "RichProgressBar"]  # no logger: no lr monitor
    assert cbs[0].monitor == "val/iou_parts" and cbs[0].mode == "max"
    assert Path(cbs[0].dirpath) == tmp_path


def test_every_trainer_config_key_is_a_trainer_argument():
    import inspect

    import lightning as L

    allowed = set(inspect.signature(L.Trainer.__init__).parameters) | {"_target_", "resume"}
    for f in sorted((Path(CONF_DIR) / "trainer").glob("*.yaml")):
        keys = {k for k in yaml.safe_load(f.read_text()) if k != "defaults"}
        assert keys <= allowed, (f.name, keys - allowed)


@pytest.mark.slow
def test_debug_fast_dev_run_trains_one_batch(frames, tmp_path, monkeypatch):
    out = tmp_path / "dbg"
    code = run_app(
        "train",
        *student(frames),
        "debug=fast_dev_run",
        f"hydra.run.dir={out}",
        monkeypatch=monkeypatch,
    )
    assert code == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "ok" and s["trainer"]["fast_dev_run"] is True
    assert s["output_dir"] == str(out)


@pytest.mark.slow
def test_debug_profiler_writes_its_report_into_the_run_folder(frames, tmp_path, monkeypatch):
    out = tmp_path / "prof"
    code = run_app(
        "train",
        *student(frames),
        "debug=profiler",
        "trainer.limit_train_batches=1",
        "trainer.limit_val_batches=1",
        f"hydra.run.dir={out}",
        monkeypatch=monkeypatch,
    )
    assert code == 0
    report = (out / "fit-profile.txt").read_text()
    assert "run_training_epoch" in report or "Action" in report
    assert json.loads((out / "summary.json").read_text())["trainer"]["profiler"] == "SimpleProfiler"


def _compose(*overrides: str):
    from hydra import compose, initialize_config_dir

    GlobalHydra.instance().clear()
    with initialize_config_dir(CONF_DIR, version_base="1.3"):
        return compose("train", overrides=list(overrides))


def test_required_init_checkpoint_of_fine_tuning_stays_required():
    from omegaconf import MissingMandatoryValue

    cfg = _compose("experiment=student_finetune_real")
    assert OmegaConf.is_missing(cfg, "init_checkpoint")
    with pytest.raises(MissingMandatoryValue):
        OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)
    assert _compose("experiment=student_pretrain_sim").init_checkpoint is None
    # the two student experiments still share their settings
    ft = _compose("experiment=student_finetune_real", "init_checkpoint=x.ckpt")
    assert ft.callbacks.early_stopping.patience == 3 and ft.model.arch == "student"
    from nser.app.job import check_required

    with pytest.raises(ConfigError, match=r"init_checkpoint must be set.*init_checkpoint=VALUE"):
        check_required(cfg)
    check_required(ft)  # given: fine
    for debug in ("fast_dev_run", "overfit", "profiler"):
        assert _compose("experiment=splitter_sim", f"debug={debug}").trainer.resume is False


# --- multiruns with a failed job --------------------------------------------------------------
@pytest.mark.slow
def test_multirun_records_a_failed_job_and_runs_the_others(frames, tmp_path, monkeypatch, capsys):
    """Job 0 is a user error (bounds from a checkpoint that is not given); job 1 trains."""
    sweep = tmp_path / "m"
    code = run_app(
        "train",
        "-m",
        *student(frames),
        "data.bounds=checkpoint,computed",
        f"hydra.sweep.dir={sweep}",
        monkeypatch=monkeypatch,
    )
    assert code == 2
    failed = json.loads((sweep / "0" / "summary.json").read_text())
    assert failed["status"] == "error" and "data.bounds=checkpoint" in failed["error"]
    assert "data.bounds=checkpoint" in (sweep / "0" / "train.log").read_text()
    ok = json.loads((sweep / "1" / "summary.json").read_text())
    assert ok["status"] == "ok" and isinstance(ok["objective"], float)
    err = capsys.readouterr().err
    assert "1 job(s) of the multirun failed" in err and "Traceback" not in err


@pytest.mark.slow
def test_evaluate_multirun_runs_the_second_job_and_marks_the_first_failed(
    tmp_path, monkeypatch, capsys
):
    sweep = tmp_path / "ev"
    code = run_app(
        "evaluate",
        "-m",
        "preset=quick",
        "eval.poses=[left]",
        "eval.runs_per_pose=-1,1",
        "eval.workers=1",
        "eval.progress=false",
        "camera.width=160",
        "camera.height=90",
        f"hydra.sweep.dir={sweep}",
        monkeypatch=monkeypatch,
    )
    assert code == 2
    first = json.loads((sweep / "0" / "summary.json").read_text())
    assert first["status"] == "error" and "eval.runs_per_pose=-1" in first["error"]
    assert json.loads((sweep / "1" / "summary.json").read_text())["status"] == "ok"
    assert (sweep / "1" / "evaluate.log").is_file()
    assert "1 job(s) of the multirun failed" in capsys.readouterr().err


# an hparams_search config of the test's own: Optuna's random sampler over data.bounds; with
# seed 10 it draws checkpoint (fails: no init_checkpoint given), then computed
SEARCH = """# @package _global_
defaults:
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: random
hydra:
  mode: MULTIRUN
  sweep:
    subdir: trial_${hydra.job.num}
  sweeper:
    study_name: search
    storage: sqlite:///${nser.mkdir:${hydra.sweep.dir}}/optuna.db
    direction: minimize
    n_trials: %d
    max_failure_rate: %s
    sampler:
      seed: 10
    params:
      data.bounds: choice(%s)
"""


def optuna_search(tmp_path, frames, monkeypatch, n: int, bounds: str, max_failure_rate: float):
    import optuna

    searchpath = tmp_path / "conf"
    (searchpath / "hparams_search").mkdir(parents=True)
    text = SEARCH % (n, max_failure_rate, bounds)
    (searchpath / "hparams_search" / "search.yaml").write_text(text)
    sweep = tmp_path / "sweep"
    code = run_app(
        "train",
        *student(frames),
        "hparams_search=search",
        f"hydra.searchpath=[file://{searchpath}]",
        f"hydra.sweep.dir={sweep}",
        monkeypatch=monkeypatch,
    )
    study = optuna.load_study(study_name="search", storage=f"sqlite:///{sweep}/optuna.db")
    return code, study, sweep


@pytest.mark.slow
def test_optuna_marks_a_failed_trial_failed_and_finishes_the_others(frames, tmp_path, monkeypatch):
    from optuna.trial import TrialState

    code, study, sweep = optuna_search(
        tmp_path, frames, monkeypatch, 2, "checkpoint, computed", 1.0
    )
    assert code == 0  # max_failure_rate=1.0 tolerates the failed trial
    trials = [(t.params["data.bounds"], t.state) for t in study.trials]
    assert trials == [
        ("checkpoint", TrialState.FAIL),
        ("computed", TrialState.COMPLETE),  # the trial after the failed one ran
    ]
    status = [
        json.loads((sweep / f"trial_{i}" / "summary.json").read_text())["status"] for i in range(2)
    ]
    assert status == ["error", "ok"]


@pytest.mark.slow
def test_optuna_max_failure_rate_stops_the_study_with_the_trial_failed(
    frames, tmp_path, monkeypatch
):
    from optuna.trial import TrialState

    code, study, _ = optuna_search(tmp_path, frames, monkeypatch, 1, "checkpoint", 0.0)
    assert code == 2  # a user error, said once, no traceback
    assert [t.state for t in study.trials] == [TrialState.FAIL]  # not left RUNNING


def test_single_run_user_error_still_exits_2(tmp_path, monkeypatch, capsys):
    out = tmp_path / "e"
    code = run_app(
        "train",
        "experiment=student_pretrain_sim",
        f"data.labels=[{tmp_path / 'missing.csv'}]",
        f"hydra.run.dir={out}",
        monkeypatch=monkeypatch,
    )
    assert code == 2
    assert "nser.train: error: the label table" in capsys.readouterr().err
    assert json.loads((out / "summary.json").read_text())["status"] == "error"
