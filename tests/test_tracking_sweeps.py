"""Experiment tracking (csv/tensorboard/wandb offline), Optuna sweeps with sqlite storage,
DDP on the CPU, evaluation fan-out + merge, and evaluating a checkpoint from its run's config.

Everything is tiny (32² student frames, 1 epoch, 160×90 flights, 1 run a pose) and offline."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
import yaml
from conftest import CONF, ROOT, run_job
from omegaconf import OmegaConf

from nser.core.errors import ConfigError


@pytest.fixture(scope="module")
def frames(tmp_path_factory) -> Path:
    """12 synthetic teacher-labelled frames; the folder also says which sim/camera made them
    (as a label run's saved config would), for the checkpoint → config test."""
    from test_student import write_frames

    root = tmp_path_factory.mktemp("frames")
    table = write_frames(root)
    sim = OmegaConf.to_container(OmegaConf.load(CONF / "sim" / "twin.yaml"), resolve=True)
    cam = OmegaConf.to_container(OmegaConf.load(CONF / "camera" / "anafi.yaml"), resolve=True)
    cam.update(width=96, height=54)
    (root / "resolved_config.yaml").write_text(yaml.safe_dump({"sim": sim, "camera": cam}))
    return table


def student_args(table: Path) -> list[str]:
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
    ]


@pytest.fixture(scope="module")
def wandb_run(frames, tmp_path_factory) -> Path:
    """One student run with csv + tensorboard + wandb, wandb offline, no credentials."""
    tmp = tmp_path_factory.mktemp("wandb")
    out = tmp / "run"
    with pytest.MonkeyPatch.context() as mp:
        mp.delenv("WANDB_API_KEY", raising=False)
        mp.setenv("WANDB_MODE", "offline")
        for var in ("WANDB_CONFIG_DIR", "WANDB_CACHE_DIR", "WANDB_DATA_DIR"):
            mp.setenv(var, str(tmp / var.lower()))
        res = run_job(
            "train", *student_args(frames), "logger=[csv,tensorboard,wandb]", f"hydra.run.dir={out}"
        )
    assert res.returncode == 0, res.stderr[-3000:]
    return out


# --- tracking ---------------------------------------------------------------------------------
@pytest.mark.slow
def test_wandb_offline_run_records_config_commit_and_metrics(wandb_run):
    from nser.app.job import git_commit

    commit = git_commit()
    s = json.loads((wandb_run / "summary.json").read_text())
    runs = list((wandb_run / "wandb").glob("offline-run-*"))
    assert len(runs) == 1  # one wandb run for the job, inside its output folder
    cfg = yaml.safe_load((runs[0] / "files" / "resolved_config.yaml").read_text())
    assert (
        cfg["experiment_name"] == "student_pretrain_sim" and cfg["model"]["arch"] == "student_fast"
    )
    assert cfg["_run"]["git_commit"] == commit == s["git_commit"]
    raw = next(runs[0].glob("*.wandb")).read_bytes()  # the run's record log (config + history)
    assert b"val/loss" in raw and b"git_commit" in raw
    if commit:
        assert commit.encode() in raw
    # the other two loggers of logger=[csv,tensorboard,wandb] record the same
    for hp in (wandb_run / "csv" / "hparams.yaml", wandb_run / "tensorboard" / "hparams.yaml"):
        assert yaml.safe_load(hp.read_text())["git_commit"] == commit
    assert "val/loss" in (wandb_run / "csv" / "metrics.csv").read_text().splitlines()[0]
    assert list((wandb_run / "tensorboard").glob("events.out.tfevents.*"))
    assert (wandb_run / "resolved_config.yaml").is_file()


def test_wandb_mode_and_logger_errors(monkeypatch, tmp_path):
    from nser.training import tracking

    _no_wandb_env(monkeypatch, tmp_path)  # no key, no ~/.netrc, no settings file
    assert tracking.wandb_mode("auto") == "offline"
    monkeypatch.setenv("WANDB_API_KEY", "x" * 40)
    assert tracking.wandb_mode("auto") == "online"
    assert tracking.wandb_mode("offline") == "offline"
    with pytest.raises(ConfigError, match="logger.wandb.mode"):
        tracking.wandb_mode("cloud")
    with pytest.raises(ConfigError, match="logger.x.kind"):
        tracking.build_loggers({"x": {"kind": "mlflow"}}, tmp_path, "t", {})


def _no_wandb_env(monkeypatch, home: Path) -> None:
    for var in ("WANDB_API_KEY", "WANDB_MODE", "WANDB_BASE_URL", "WANDB_CONFIG_DIR", "NETRC"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(home)


def test_wandb_auto_is_online_with_a_netrc_login_and_no_api_key(monkeypatch, tmp_path, caplog):
    """`wandb login` leaves a netrc entry: auto resolves online (nothing contacted), although
    `import nser` ran without credentials and chose WANDB_MODE=offline itself."""
    import logging

    from nser import _offline
    from nser.training import tracking

    _no_wandb_env(monkeypatch, tmp_path)
    monkeypatch.setattr(_offline, "WANDB_MODE_SET_HERE", True)
    monkeypatch.setenv("WANDB_MODE", "offline")  # as nser's import set it
    (tmp_path / ".netrc").write_text("machine api.wandb.ai\n  login user\n  password " + "k" * 40)
    (tmp_path / ".netrc").chmod(0o600)
    with caplog.at_level(logging.INFO, logger="nser.training.tracking"):
        assert tracking.wandb_mode("auto") == "online"
    assert [r.getMessage() for r in caplog.records] == [
        f"logger.wandb.mode=auto -> online (wandb credentials in {tmp_path / '.netrc'} (api.wandb.ai))"
    ]
    # another host's entry is not a wandb login
    monkeypatch.setenv("WANDB_BASE_URL", "https://wandb.example.org")
    assert tracking.wandb_mode("auto") == "offline"
    monkeypatch.delenv("WANDB_BASE_URL")
    # a mode the user set wins over the credentials
    monkeypatch.setattr(_offline, "WANDB_MODE_SET_HERE", False)
    assert tracking.wandb_mode("auto") == "offline"


def test_wandb_auto_reads_a_settings_file_and_import_keeps_the_users_choice(monkeypatch, tmp_path):
    from nser import _offline
    from nser.training import tracking

    _no_wandb_env(monkeypatch, tmp_path)
    monkeypatch.setattr(_offline, "WANDB_MODE_SET_HERE", True)
    assert _offline.wandb_credentials() is None and tracking.wandb_mode("auto") == "offline"
    settings = tmp_path / ".config" / "wandb" / "settings"
    settings.parent.mkdir(parents=True)
    settings.write_text("[default]\nentity = me\n")  # no key: still no credentials
    assert _offline.wandb_credentials() is None
    settings.write_text("[default]\napi_key = " + "k" * 40 + "\n")
    assert _offline.wandb_credentials() == str(settings)
    assert tracking.wandb_mode("auto") == "online"
    # import nser sets WANDB_MODE=offline only without credentials and without a user choice
    monkeypatch.delenv("WANDB_MODE", raising=False)
    _offline.default_wandb_mode()
    assert "WANDB_MODE" not in os.environ and _offline.WANDB_MODE_SET_HERE is False
    settings.unlink()
    _offline.default_wandb_mode()
    assert os.environ["WANDB_MODE"] == "offline" and _offline.WANDB_MODE_SET_HERE is True
    monkeypatch.setenv("WANDB_MODE", "online")  # the user's
    _offline.default_wandb_mode()
    assert os.environ["WANDB_MODE"] == "online" and _offline.WANDB_MODE_SET_HERE is False


@pytest.mark.slow
def test_yolo_epochs_go_through_the_same_loggers(tmp_path, caplog):
    """ultralytics' epochs land in nser's loggers (here the csv logger) via a trainer callback,
    and each epoch is one progress line in the log although YOLO_VERBOSE=false."""
    import logging
    import os

    import cv2
    import numpy as np
    from lightning.pytorch.loggers import CSVLogger

    from nser.training.tracking import finish_loggers
    from nser.training.yolo import train_yolo

    rng = np.random.default_rng(0)
    for split in ("train", "val"):
        (tmp_path / split / "images").mkdir(parents=True)
        (tmp_path / split / "labels").mkdir(parents=True)
        for i in range(4):
            img = rng.integers(90, 130, size=(64, 64, 3), dtype=np.uint8)
            x, y = (int(v) for v in rng.integers(10, 40, 2))
            cv2.rectangle(img, (x, y), (x + 16, y + 12), (30, 30, 220), -1)
            cv2.imwrite(str(tmp_path / split / "images" / f"{i}.png"), img)
            poly = [(x, y), (x + 16, y), (x + 16, y + 12), (x, y + 12)]
            coords = " ".join(f"{a / 64:.4f} {b / 64:.4f}" for a, b in poly)
            (tmp_path / split / "labels" / f"{i}.txt").write_text(f"0 {coords}\n")
    data = tmp_path / "dataset.yaml"
    data.write_text(
        yaml.safe_dump(
            {
                "path": str(tmp_path),
                "train": "train/images",
                "val": "val/images",
                "names": {0: "car"},
            }
        )
    )
    lg = CSVLogger(str(tmp_path / "out"), name="csv", version="")
    y = {"imgsz": 64, "epochs": 2, "batch": 4, "workers": 0, "mosaic": 0.0, "resume": False}
    assert os.environ["YOLO_VERBOSE"] == "false"
    with caplog.at_level(logging.INFO, logger="nser.training.tracking"):
        train_yolo(data, tmp_path / "out", y, loggers=[lg])
    finish_loggers([lg])
    lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("YOLO ")]
    assert [line.split(":")[0] for line in lines] == [
        "YOLO epoch 1/2",
        "YOLO epoch 2/2",
        "YOLO best.pt",
    ]
    assert "train box_loss " in lines[0] and "val mask mAP50 " in lines[0] and "left" in lines[0]
    import pandas as pd

    df = pd.read_csv(tmp_path / "out" / "csv" / "metrics.csv")
    assert {"train/seg_loss", "metrics/mAP50(M)", "lr/pg0", "best/metrics/mAP50(M)"} <= set(df)
    assert sorted(df.dropna(subset=["train/seg_loss"])["step"]) == [0, 1]


# --- sweeps -----------------------------------------------------------------------------------
def test_optuna_sweep_returns_objective_stores_sqlite_and_resumes(frames, tmp_path):
    import optuna

    sweep = tmp_path / "sweep"
    args = [*student_args(frames), "hparams_search=student_optuna", f"hydra.sweep.dir={sweep}"]
    res = run_job("train", *args, "hydra.sweeper.n_trials=2")
    assert res.returncode == 0, res.stderr[-3000:]
    db = sweep / "optuna.db"
    assert db.is_file()
    objectives = []
    for n in (0, 1):
        s = json.loads((sweep / f"trial_{n}" / "summary.json").read_text())
        assert isinstance(s["objective"], float)
        objectives.append(s["objective"])
    study = optuna.load_study(study_name="student_optuna", storage=f"sqlite:///{db}")
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert sorted(t.value for t in done) == pytest.approx(sorted(objectives))
    assert all("model.lr" in t.params for t in done)  # sampled; batch_size etc. fixed above
    best = yaml.safe_load((sweep / "optimization_results.yaml").read_text())
    assert best["best_value"] == pytest.approx(min(objectives))
    # the same command again continues the study in new trial folders
    res = run_job("train", *args, "hydra.sweeper.n_trials=1")
    assert res.returncode == 0, res.stderr[-3000:]
    assert (sweep / "trial_2" / "summary.json").is_file()
    assert (
        len(optuna.load_study(study_name="student_optuna", storage=f"sqlite:///{db}").trials) == 3
    )


# --- scale-out --------------------------------------------------------------------------------
def test_ddp_spawn_on_cpu_trains_two_processes_and_checkpoints(frames, tmp_path):
    out = tmp_path / "ddp"
    res = run_job("train", *student_args(frames), "trainer=ddp_spawn_cpu", f"hydra.run.dir={out}")
    assert res.returncode == 0, res.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["strategy"] == "ddp_spawn" and s["world_size"] == 2
    assert Path(s["best_checkpoint"]).is_file() and isinstance(s["objective"], float)
    assert s["epochs"] == 1


@pytest.mark.slow
def test_ddp_inside_a_multirun_keeps_one_folder_per_job(frames, tmp_path):
    """Rank 1 re-runs only its own job in its job's folder, not the whole sweep."""
    sweep = tmp_path / "m"
    res = run_job(
        "train",
        "-m",
        *student_args(frames),
        "trainer=ddp",
        "trainer.accelerator=cpu",
        "trainer.devices=2",
        "trainer.precision=32-true",
        "trainer.sync_batchnorm=false",
        "model.lr=1e-3,5e-4",
        f"hydra.sweep.dir={sweep}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    assert sorted(p.name for p in sweep.iterdir() if p.is_dir()) == ["0", "1"]
    for job in ("0", "1"):
        s = json.loads((sweep / job / "summary.json").read_text())
        assert s["world_size"] == 2 and s["global_rank"] == 0
        assert (sweep / job / "train_ddp_rank1.log").is_file()


def test_ddp_child_command_reruns_only_this_job():
    from nser.training.tracking import ddp_child_command

    cmd, _ = ddp_child_command("nser.train", 1)
    assert cmd[1:3] == ["-m", "nser.train"]
    assert "hydra.mode=RUN" in cmd and "hydra.output_subdir=null" in cmd
    assert not any(c in ("-m", "--multirun") for c in cmd[3:])


def test_sync_batchnorm_on_cpu_is_a_clear_error():
    from nser.training.lightning_runner import check_trainer

    with pytest.raises(ConfigError, match="trainer.sync_batchnorm"):
        check_trainer({"accelerator": "cpu", "sync_batchnorm": True})


# --- evaluation fan-out -----------------------------------------------------------------------
EVAL = [
    "eval.runs_per_pose=1",
    "eval.workers=1",
    "eval.progress=false",
    "camera.width=160",
    "camera.height=90",
]


@pytest.fixture(scope="module")
def eval_parts(tmp_path_factory) -> Path:
    sweep = tmp_path_factory.mktemp("fanout") / "sweep"
    res = run_job("evaluate", "-m", "eval.poses=[left],[right]", *EVAL, f"hydra.sweep.dir={sweep}")
    assert res.returncode == 0, res.stderr[-3000:]
    return sweep


def test_fan_out_parts_merge_into_one_suite(eval_parts, tmp_path):
    parts = [json.loads((eval_parts / j / "metrics.json").read_text()) for j in ("0", "1")]
    assert [list(p["poses"]) for p in parts] == [["left"], ["right"]]
    out = tmp_path / "merged"
    res = run_job("merge", f"merge.sweep={eval_parts}", f"hydra.run.dir={out}")
    assert res.returncode == 0, res.stderr[-3000:]
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["runs"] == sum(p["runs"] for p in parts) == 2
    assert list(doc["poses"]) == ["left", "right"] and doc["controller"] == "teacher"
    for pose, part in zip(("left", "right"), parts, strict=True):
        assert doc["poses"][pose] == part["poses"][pose]
    assert len(list((out / "flights").glob("*.csv"))) == 2
    for f in ("table.md", "trajectories.png", "evolution.png"):
        assert (out / f).is_file()
    # the same flights as the suite run as one job (seeds depend on seed, pose and run only)
    whole = tmp_path / "whole"
    res = run_job("evaluate", "eval.poses=[left,right]", *EVAL, f"hydra.run.dir={whole}")
    assert res.returncode == 0, res.stderr[-3000:]
    one = json.loads((whole / "metrics.json").read_text())
    assert one["mean"]["error_px"] == pytest.approx(doc["mean"]["error_px"])
    assert one["mean"]["time_s"] == pytest.approx(doc["mean"]["time_s"])


def test_merge_refuses_duplicates_and_different_configs(eval_parts, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(eval_parts / "0", copy)
    res = run_job(
        "merge", f"merge.parts=[{eval_parts / '0'},{copy}]", f"hydra.run.dir={tmp_path / 'a'}"
    )
    assert res.returncode == 2 and "run 0 of pose left" in res.stderr, res.stderr[-2000:]
    other = tmp_path / "other"
    shutil.copytree(eval_parts / "1", other)
    cfg = yaml.safe_load((other / "resolved_config.yaml").read_text())
    cfg["controller"]["commands"]["yaw_dead_zone"] = 8
    (other / "resolved_config.yaml").write_text(yaml.safe_dump(cfg))
    res = run_job(
        "merge", f"merge.parts=[{eval_parts / '0'},{other}]", f"hydra.run.dir={tmp_path / 'b'}"
    )
    assert res.returncode == 2 and "controller.commands.yaw_dead_zone" in res.stderr
    assert "Traceback" not in res.stderr
    res = run_job("merge", f"hydra.run.dir={tmp_path / 'c'}")
    assert res.returncode == 2 and "merge.parts" in res.stderr


# --- a checkpoint evaluates from its own run's config -------------------------------------------
def test_checkpoint_alone_picks_student_and_its_training_domain(wandb_run, tmp_path):
    ckpt = json.loads((wandb_run / "summary.json").read_text())["best_checkpoint"]
    out = tmp_path / "ev"
    res = run_job(
        "evaluate",
        f"ckpt={ckpt}",
        "eval.poses=[left]",
        "eval.runs_per_pose=1",
        "eval.workers=1",
        "eval.progress=false",
        "flight.termination.timeout_s=1",
        f"hydra.run.dir={out}",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["controller"] == "student" and doc["runs"] == 1
    assert doc["checkpoint_run"]["run_dir"] == str(wandb_run)
    used = yaml.safe_load((out / "resolved_config.yaml").read_text())
    assert (used["camera"]["width"], used["camera"]["height"]) == (96, 54)  # from the label folder


@pytest.mark.slow
def test_checkpoint_config_precedence_and_errors(wandb_run):
    from nser.evaluate import from_checkpoint

    ckpt = str(wandb_run / "checkpoints" / "best.ckpt")

    def base() -> dict:
        from hydra import compose, initialize_config_dir

        with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
            return OmegaConf.to_container(compose("evaluate", [f"ckpt={ckpt}"]), resolve=True)

    c = base()
    c["camera"]["width"] = 320
    c = from_checkpoint(c, [f"ckpt={ckpt}", "camera.width=320"])
    assert c["controller"]["name"] == "student" and c["controller"]["checkpoint"] == ckpt
    assert (c["camera"]["width"], c["camera"]["height"]) == (320, 54)  # the command line wins
    with pytest.raises(ConfigError, match="controller=teacher"):
        from_checkpoint(base(), [f"ckpt={ckpt}", "controller=teacher"])
