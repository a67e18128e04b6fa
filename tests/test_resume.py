"""Resuming generate, label and evaluate folders: reused only when made with the same
configuration (else refused, naming what changed); a damaged run is found by its content."""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

import pytest
from inprocess import run_in_process

from nser.data.runs import DamagedRunError, check_run

SIZE = ["camera.width=160", "camera.height=90"]
GEN = [
    "preset=quick",
    *SIZE,
    "generate.train_runs=2",
    "generate.val_runs=0",
    "generate.frames_per_run=4",
    "generate.gimbals=[45]",
    "generate.qualities=[low]",
    "generate.progress=false",
    "generate.workers=1",
]
LABEL = [*SIZE, "label.progress=false"]
EVAL = [
    *SIZE,
    "eval.poses=[left]",
    "eval.runs_per_pose=1",
    "eval.workers=1",
    "eval.progress=false",
    "flight.termination.timeout_s=2",
]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("resume") / "ds"
    assert run_in_process("generate", out, *GEN) == 0
    return out


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _summary(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text())


# ---- generate ----------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(
    ("override", "key"),
    [
        pytest.param("camera.width=128", "camera.width", marks=pytest.mark.slow),
        ("camera.hfov_deg=60", "camera.hfov_deg"),
        ("sim.carpet.style=shag", "sim.carpet.style"),
        ("drone.max_speed=1.5", "drone.max_speed"),
        ("generate.jpeg_quality=80", "jpeg_quality"),
    ],
)
def test_generate_refuses_a_folder_of_another_configuration(
    dataset, tmp_path, capsys, override, key
):
    copy = _copy(dataset, tmp_path / "ds")
    before = (copy / "runs" / "train_0000" / "meta.json").read_text()
    assert run_in_process("generate", copy, *GEN, override) == 2
    err = capsys.readouterr().err
    assert "another configuration" in err and key in err and "train_0000" in err, err
    assert (copy / "runs" / "train_0000" / "meta.json").read_text() == before  # not touched


def test_generate_resumes_the_same_configuration(dataset, tmp_path):
    copy = _copy(dataset, tmp_path / "ds")
    assert run_in_process("generate", copy, *GEN) == 0
    assert _summary(copy)["skipped"] == 2 and _summary(copy)["generated"] == 0


@pytest.mark.parametrize(
    "damage",
    ["truncate_table", "empty_image", "cut_image", "garbage_mask", "drop_label"],
)
def test_a_damaged_run_is_found_and_regenerated(dataset, tmp_path, caplog, damage):
    copy = _copy(dataset, tmp_path / "ds")
    run = copy / "runs" / "train_0001"
    table = run / "frames.csv"
    if damage == "truncate_table":
        table.write_text("".join(table.read_text().splitlines(keepends=True)[:-2]))
    elif damage == "empty_image":
        (run / "images" / "000002.jpg").write_bytes(b"")
    elif damage == "cut_image":
        data = (run / "images" / "000001.jpg").read_bytes()
        (run / "images" / "000001.jpg").write_bytes(data[: len(data) // 2])
    elif damage == "garbage_mask":
        (run / "masks" / "000000.png").write_bytes(b"not a png file at all")
    else:
        (run / "labels" / "000003.txt").unlink()
    with pytest.raises(DamagedRunError):
        check_run(run)
    with caplog.at_level(logging.WARNING):
        assert run_in_process("generate", copy, *GEN) == 0
    assert any(
        "damaged" in r.getMessage() and "train_0001" in r.getMessage() for r in caplog.records
    )
    assert _summary(copy)["generated"] == 1 and _summary(copy)["skipped"] == 1
    check_run(run)  # whole again, and the same frames as before (deterministic)
    assert table.read_text() == (dataset / "runs" / "train_0001" / "frames.csv").read_text()


# ---- label -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def labels(dataset, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("resume_label") / "labels"
    assert run_in_process("label", out, *LABEL, f"label.source={dataset}") == 0
    return out


@pytest.mark.slow
def test_label_resumes_the_same_configuration(dataset, labels, tmp_path):
    copy = _copy(labels, tmp_path / "labels")
    assert run_in_process("label", copy, *LABEL, f"label.source={dataset}") == 0
    assert _summary(copy)["runs_resumed"] == 2
    assert (copy / "labels.csv").read_text() == (labels / "labels.csv").read_text()


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("controller.ibvs.gains.far=[0,0,0]", "controller.ibvs.gains.far"),
        ("controller.commands.yaw_dead_zone=8", "controller.commands.yaw_dead_zone"),
        ("perception.min_car_pixels=200", "perception.min_car_pixels"),
        ("perception=learned", "perception.name"),
        ("sim.goal.x=-1.0", "sim.goal.x"),
    ],
)
def test_label_refuses_a_folder_of_another_configuration(
    dataset, labels, tmp_path, capsys, override, key
):
    copy = _copy(labels, tmp_path / "labels")
    assert run_in_process("label", copy, *LABEL, f"label.source={dataset}", override) == 2
    err = capsys.readouterr().err
    assert "another configuration" in err and key in err, err
    assert (copy / "labels.csv").read_text() == (labels / "labels.csv").read_text()


@pytest.mark.slow
def test_label_refuses_another_source_and_relabels_a_regenerated_run(
    dataset, labels, tmp_path, capsys, caplog
):
    other = _copy(dataset, tmp_path / "other_ds")
    copy = _copy(labels, tmp_path / "labels")
    assert run_in_process("label", copy, *LABEL, f"label.source={other}") == 2
    err = capsys.readouterr().err
    assert "another configuration" in err and "source" in err and "other_ds" in err, err
    # the same source whose run was regenerated (its meta changed): that run is labelled again
    src = _copy(dataset, tmp_path / "ds2")
    lab = tmp_path / "labels2"
    assert run_in_process("label", lab, *LABEL, f"label.source={src}") == 0
    meta = src / "runs" / "train_0000" / "meta.json"
    meta.write_text(meta.read_text().replace('"seed"', '"seed_note": 1, "seed"', 1))
    with caplog.at_level(logging.WARNING):
        assert run_in_process("label", lab, *LABEL, f"label.source={src}") == 0
    assert _summary(lab)["runs_resumed"] == 1
    assert any("labelling it again" in r.getMessage() for r in caplog.records)


def test_label_refuses_a_damaged_source_run(dataset, tmp_path, capsys):
    src = _copy(dataset, tmp_path / "ds")
    table = src / "runs" / "train_0000" / "frames.csv"
    table.write_text("".join(table.read_text().splitlines(keepends=True)[:2]))
    assert run_in_process("label", tmp_path / "lab", *LABEL, f"label.source={src}") == 2
    err = capsys.readouterr().err
    assert "frames.csv" in err and "damaged" in err and "train_0000" in err
    assert not (tmp_path / "lab" / "labels.csv").exists()


def test_label_folder_without_a_record_is_refused(dataset, labels, tmp_path, capsys):
    copy = _copy(labels, tmp_path / "labels")
    (copy / "resume.json").unlink()  # as made before records were kept
    assert run_in_process("label", copy, *LABEL, f"label.source={dataset}") == 2
    assert "no record" in capsys.readouterr().err


# ---- evaluate ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def evaluation(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("resume_eval") / "ev"
    assert run_in_process("evaluate", out, *EVAL) == 0
    return out


@pytest.mark.slow
def test_evaluate_resumes_and_extends_the_same_configuration(evaluation, tmp_path):
    copy = _copy(evaluation, tmp_path / "ev")
    flight = (copy / "flights" / "left_000.json").read_text()
    assert run_in_process("evaluate", copy, *EVAL, "eval.poses=[left,right]") == 0
    assert (copy / "flights" / "left_000.json").read_text() == flight  # reused, not re-flown
    assert (copy / "flights" / "right_000.json").is_file()
    # the wall-clock ceiling bounds a run, it does not change its flights
    assert run_in_process("evaluate", copy, *EVAL, "flight.wall_timeout_s=500") == 0


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("controller.ibvs.gains.far=[0,0,0]", "controller.ibvs.gains.far"),
        pytest.param(
            "controller.ibvs.gains.near=[0,0,0]",
            "controller.ibvs.gains.near",
            marks=pytest.mark.slow,
        ),
        pytest.param("camera.width=128", "camera.width", marks=pytest.mark.slow),
        pytest.param(
            "flight.termination.hard_px=10", "flight.termination.hard_px", marks=pytest.mark.slow
        ),
        ("eval.seed=3", "eval.seed"),
        pytest.param(
            "perception.min_car_pixels=100", "perception.min_car_pixels", marks=pytest.mark.slow
        ),
    ],
)
def test_evaluate_refuses_a_folder_of_another_configuration(
    evaluation, tmp_path, capsys, override, key
):
    copy = _copy(evaluation, tmp_path / "ev")
    metrics = (copy / "metrics.json").read_text()
    assert run_in_process("evaluate", copy, *EVAL, override) == 2
    err = capsys.readouterr().err
    assert "another configuration" in err and key in err, err
    assert (copy / "metrics.json").read_text() == metrics


@pytest.mark.slow
def test_evaluate_refuses_another_goal_source(evaluation, tmp_path, capsys):
    copy = _copy(evaluation, tmp_path / "ev")
    goal = tmp_path / "goal.json"
    shutil.copy(copy / "goal.json", goal)
    assert run_in_process("evaluate", copy, *EVAL, f"goal.file={goal}") == 2
    assert "goal.file" in capsys.readouterr().err
    # the same path with other content is another source too
    ev2 = tmp_path / "ev2"
    assert run_in_process("evaluate", ev2, *EVAL, f"goal.file={goal}") == 0
    doc = json.loads(goal.read_text())
    doc["points"][0][0] += 1.0
    goal.write_text(json.dumps(doc))
    assert run_in_process("evaluate", ev2, *EVAL, f"goal.file={goal}") == 2
    assert "sha1" in capsys.readouterr().err


# ---- interruptions: workers end with their parent; Ctrl-C is one line ----------------------

BIG = [*GEN, "generate.train_runs=6", "generate.frames_per_run=60", "generate.workers=2"]


def _start(out: Path):
    import signal
    import subprocess
    import sys

    from conftest import ROOT

    return subprocess.Popen(
        [sys.executable, "-m", "nser.generate", *BIG, f"hydra.run.dir={out}"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        # Ctrl-C as a terminal's job gets it, also when pytest runs as a shell's background job
        # (those start with SIGINT ignored, and a child inherits that)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def _children(pid: int) -> list[int]:
    import subprocess

    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def _wait_for_workers(proc, n: int = 2, timeout: float = 60.0) -> list[int]:
    import time

    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        kids = _children(proc.pid)
        workers = [k for k in kids if _children(k) == [] and _is_worker(k)]
        if len(workers) >= n:
            time.sleep(2.0)  # let them start flying
            return workers
        time.sleep(0.3)
    raise AssertionError("the worker processes did not start")


def _is_worker(pid: int) -> bool:
    try:
        return "spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
    except OSError:
        return False


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split()[2]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
def test_workers_end_when_the_parent_is_killed(tmp_path):
    import os
    import signal
    import time

    proc = _start(tmp_path / "ds")
    workers = _wait_for_workers(proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    t0 = time.monotonic()
    while any(_alive(w) for w in workers) and time.monotonic() - t0 < 10:
        time.sleep(0.2)
    left = [w for w in workers if _alive(w)]
    for w in left:  # (do not leave them running if the test fails)
        os.kill(w, signal.SIGKILL)
    assert not left, "workers outlived their parent"


@pytest.mark.slow
def test_ctrl_c_ends_the_job_with_one_line(tmp_path):
    import os
    import signal

    proc = _start(tmp_path / "ds")
    workers = _wait_for_workers(proc)
    os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C reaches the whole process group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-3000:]
    assert "nser.generate: interrupted" in err
    assert not any(_alive(w) for w in workers)


@pytest.mark.slow
def test_merge_refuses_parts_flown_with_different_goal_content(evaluation, tmp_path, capsys):
    goal = tmp_path / "goal.json"
    shutil.copy(evaluation / "goal.json", goal)
    a, b = tmp_path / "a", tmp_path / "b"
    assert run_in_process("evaluate", a, *EVAL, f"goal.file={goal}") == 0
    doc = json.loads(goal.read_text())
    doc["points"][0][0] += 1.0
    goal.write_text(json.dumps(doc))  # the same path, another goal
    assert run_in_process("evaluate", b, *EVAL, "eval.poses=[right]", f"goal.file={goal}") == 0
    assert run_in_process("merge", tmp_path / "m", f"merge.parts=[{a},{b}]") == 2
    err = capsys.readouterr().err
    assert "cannot merge" in err and "goal.file" in err, err


# ---- train -------------------------------------------------------------------------------


def test_train_refuses_to_resume_another_training(tmp_path, capsys):
    from inprocess import compose_job
    from omegaconf import OmegaConf

    from nser.core.resume import check_folder
    from nser.train import train_material

    missing = tmp_path / "no_labels.csv"
    args = ["experiment=student_pretrain_sim", "logger=none", f"data.labels=[{missing}]"]
    out = tmp_path / "t"
    (out / "checkpoints").mkdir(parents=True)
    (out / "checkpoints" / "last.ckpt").write_bytes(b"a checkpoint of an earlier training")
    assert run_in_process("train", out, *args) == 2
    assert "no record" in capsys.readouterr().err  # made before records were kept
    c = OmegaConf.to_container(compose_job("train", *args), resolve=True)
    check_folder(out, "train", train_material(c), has_results=False, hint="")
    assert run_in_process("train", out, *args, "model.lr=0.01") == 2
    err = capsys.readouterr().err
    assert "another configuration" in err and "model.lr" in err, err
    # more epochs is the same training, resumed (it then stops on the missing label table)
    assert run_in_process("train", out, *args, "trainer.max_epochs=99") == 2
    assert "no_labels.csv" in capsys.readouterr().err
    # starting over is asked for explicitly
    assert run_in_process("train", out, *args, "model.lr=0.01", "trainer.resume=false") == 2
    assert "no_labels.csv" in capsys.readouterr().err


def test_check_folder_records_refuses_and_replaces_an_empty_record(tmp_path):
    from nser.core.errors import ConfigError
    from nser.core.resume import check_folder, config_diff

    a = {"camera": {"width": 160}, "goal": {"file": None}}
    b = {"camera": {"width": 320}, "goal": {"file": None}}
    assert check_folder(tmp_path, "job", a, has_results=False, hint="") == check_folder(
        tmp_path, "job", a, has_results=True, hint=""
    )
    with pytest.raises(ConfigError, match=r"camera\.width: 160 → 320.*HINT"):
        check_folder(tmp_path, "job", b, has_results=True, hint="HINT")
    check_folder(tmp_path, "job", b, has_results=False, hint="")  # stopped before any result
    check_folder(tmp_path, "job", b, has_results=True, hint="")
    assert config_diff({"x": [1, 2]}, {"x": [1, 2], "y": 0}) == ["y: (absent) → 0"]
