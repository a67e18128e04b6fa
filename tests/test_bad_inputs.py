"""Bad input through the jobs, in-process: exit 2, one paragraph naming the key and what is
allowed, nothing written but the run folder's summary.json; the hangs refused in under a second;
the annotation page answers every bad request with JSON and keeps serving."""

from __future__ import annotations

import json
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import ROOT
from inprocess import run_in_process

from nser.app.schema import RULES, Real, problems, register, validate_config
from nser.core.errors import ConfigError

TINY = ["camera.width=64", "camera.height=36"]
GEN = ["preset=quick", *TINY, "generate.progress=false", "generate.workers=1"]
EVAL = [*TINY, "eval.progress=false", "eval.workers=1", "eval.poses=[left]", "eval.runs_per_pose=1"]
LABEL = [*TINY, "label.progress=false"]

# (job, overrides, the key the message must name, a word of what is allowed)
CASES = [
    ("evaluate", ["eval.runs_per_pose=abc"], "eval.runs_per_pose", "integer"),
    ("evaluate", ["eval.runs_per_pose=1.5"], "eval.runs_per_pose", "integer"),
    ("evaluate", ["eval.runs_per_pose=0"], "eval.runs_per_pose", "[1, 100000]"),
    ("evaluate", ["eval.poses=[]"], "eval.poses", "at least 1"),
    ("evaluate", ["eval.poses=[nowhere]"], "eval.poses", "known poses"),
    ("evaluate", ["eval.poses=[left,left]"], "eval.poses", "twice"),
    ("evaluate", ["eval.workers=two"], "eval.workers", "integer"),
    ("evaluate", ["eval.run_offset=-1"], "eval.run_offset", ">= 0"),
    ("evaluate", ["camera.width=wide"], "camera.width", "integer"),
    ("evaluate", ["camera.hfov_deg=0"], "camera.hfov_deg", "(0, 180)"),
    ("evaluate", ["camera.hfov_deg=nan"], "camera.hfov_deg", "finite"),
    ("evaluate", ["camera.far=0.01"], "camera.far", "greater than camera.near"),
    ("evaluate", ["flight.frame_period_s=0"], "flight.frame_period_s", "(0,"),
    ("evaluate", ["flight.frame_period_s=-0.1"], "flight.frame_period_s", "(0,"),
    ("evaluate", ["flight.command_duration_s=-1"], "flight.command_duration_s", "(0,"),
    ("evaluate", ["flight.termination.timeout_s=nan"], "flight.termination.timeout_s", "finite"),
    ("evaluate", ["flight.termination.timeout_s=-5"], "flight.termination.timeout_s", "(0,"),
    ("evaluate", ["flight.termination.hard_px=inf"], "flight.termination.hard_px", "finite"),
    ("evaluate", ["flight.termination.window=0"], "flight.termination.window", "[1, 1000]"),
    ("evaluate", ["flight.gimbal_deg=10"], "flight.gimbal_deg", "[30, 90]"),
    ("evaluate", ["drone.dt=0"], "drone.dt", "(0,"),
    ("evaluate", ["drone.altitude=nan"], "drone.altitude", "finite"),
    ("evaluate", ["controller.ibvs.gains.far=[1,2]"], "controller.ibvs.gains.far", "3 items"),
    ("evaluate", ["controller.ibvs.gains.near=[nan,0,0]"], "controller.ibvs.gains.near", "finite"),
    ("evaluate", ["controller.commands.rounding=up"], "controller.commands.rounding", "symmetric"),
    ("evaluate", ["sim.poses.left.x=abc"], "sim.poses.left.x", "finite number"),
    ("evaluate", ["sim.goal.yaw_deg=nan"], "sim.goal.yaw_deg", "finite"),
    ("evaluate", ["sim.carpet.style=plaid"], "sim.carpet.style", "persian"),
    ("fly", ["flight.frame_period_s=0"], "flight.frame_period_s", "(0,"),
    ("fly", ["fly.seed=x"], "fly.seed", "integer"),
    ("generate", ["generate.workers=two"], "generate.workers", "integer"),
    ("generate", ["generate.train_runs=1.5"], "generate.train_runs", "integer"),
    ("generate", ["generate.frames_per_run=0"], "generate.frames_per_run", ">= 1"),
    ("generate", ["generate.gimbals=[]"], "generate.gimbals", "at least 1"),
    ("generate", ["generate.gimbals=[20,45]"], "generate.gimbals", "[30, 90]"),
    ("generate", ["generate.qualities=[ultra]"], "generate.qualities", "low"),
    ("generate", ["generate.jpeg_quality=0"], "generate.jpeg_quality", "[1, 100]"),
    ("generate", ["generate.image_format=bmp"], "generate.image_format", "jpg"),
    (
        "generate",
        ["generate.train_runs=0", "generate.val_runs=0"],
        "generate.train_runs",
        "nothing",
    ),
    ("generate", ["controller=teacher", "generate.teacher.poses=[moon]"], "teacher.poses", "known"),
    ("generate", ["generate.teacher.record_every=0"], "generate.teacher.record_every", ">= 1"),
    ("generate", ["generate.teacher.val_runs_per_pose=9"], "val_runs_per_pose", "at most"),
    ("label", ["label.progress=maybe"], "label.progress", "true or false"),
    ("label", ["controller.ibvs.z0=0"], "controller.ibvs.z0", "> 0"),
    (
        "train",
        ["experiment=student_pretrain_sim", "data.batch_size=abc"],
        "data.batch_size",
        "integer",
    ),
    (
        "train",
        ["experiment=student_pretrain_sim", "data.val_fraction=1"],
        "data.val_fraction",
        "[0, 1)",
    ),
    ("train", ["experiment=student_pretrain_sim", "model.lr=-1"], "model.lr", "(0,"),
    ("train", ["experiment=splitter_sim", "trainer.max_epochs=0"], "trainer.max_epochs", ">= 1"),
    (
        "annotate",
        ["annotate.source=x", "annotate.front_point=[nan,1]"],
        "annotate.front_point",
        "finite",
    ),
    (
        "annotate",
        ["annotate.source=x", "annotate.front_point=[1]"],
        "annotate.front_point",
        "2 items",
    ),
    ("annotate", ["annotate.port=99999"], "annotate.port", "65535"),
]
BASE = {"evaluate": EVAL, "fly": TINY, "generate": GEN, "label": LABEL, "train": [], "annotate": []}


def _files(root: Path) -> set[Path]:
    return {p for p in root.rglob("*") if p.is_file()}


@pytest.mark.parametrize(("job", "overrides", "key", "allowed"), CASES)
def test_bad_override_is_one_paragraph_and_writes_nothing(
    tmp_path, capsys, job, overrides, key, allowed
):
    out = tmp_path / "run"
    t0 = time.perf_counter()
    code = run_in_process(job, out, *BASE[job], *overrides)
    elapsed = time.perf_counter() - t0
    err = capsys.readouterr().err
    assert code == 2, err
    msg = err.strip()
    assert msg.startswith(f"nser.{job}: error:") and "\n" not in msg  # one paragraph
    assert key in msg and allowed in msg, msg
    assert "Traceback" not in err
    # nothing written but the run folder's summary (no runs, flights, tables or goal files)
    assert _files(tmp_path) == {out / "summary.json"}
    assert json.loads((out / "summary.json").read_text())["status"] == "error"
    assert elapsed < 60.0  # refused before any work (a run of these configs takes minutes)


@pytest.mark.parametrize(
    "override",
    ["flight.frame_period_s=0", "flight.frame_period_s=-1", "flight.termination.timeout_s=nan"],
)
def test_the_two_hangs_are_refused_in_under_a_second(tmp_path, monkeypatch, capsys, override):
    """Timed from the job's start (the composed config in hand) to its refusal."""
    from inprocess import compose_job

    from nser.app.job import execute
    from nser.evaluate import run

    cfg = compose_job("evaluate", *EVAL, override)
    (tmp_path / "run").mkdir()
    monkeypatch.chdir(tmp_path / "run")
    t0 = time.perf_counter()
    with pytest.raises(SystemExit) as exc:
        execute("evaluate", cfg, run)
    assert time.perf_counter() - t0 < 1.0
    assert exc.value.code == 2 and override.split("=")[0] in capsys.readouterr().err


@pytest.mark.slow
def test_flight_loop_has_a_wall_clock_ceiling(camera_cfg, sim_cfg, drone_cfg):
    """A flight whose sim clock does not reach its timeout still ends (status error)."""
    from conftest import load_conf

    from nser.flight.backends import TwinBackend
    from nser.flight.controllers import build_perception
    from nser.flight.loop import fly
    from nser.flight.session import build_controller

    cam = dict(camera_cfg, width=64, height=36)
    be = TwinBackend(sim_cfg, cam, drone_cfg)
    try:
        flight = dict(load_conf("flight", "default"), wall_timeout_s=0.3)
        flight["termination"] = dict(flight["termination"], timeout_s=1e6, lost_timeout_s=1e6)
        perception = build_perception({"name": "oracle"}, be.intr)
        goal = np.array([[0.0, 0.0], [60.0, 0.0], [60.0, 30.0], [0.0, 30.0]])
        ctrl = build_controller(
            load_conf("controller", "teacher"), perception, be.intr, goal, 1.1, 45.0
        )
        t0 = time.perf_counter()
        res = fly(be, ctrl, goal, flight, "left", 0)
        assert time.perf_counter() - t0 < 5.0
        assert res.status == "error" and "wall_timeout_s" in res.error
    finally:
        be.close()


# ---- inputs that are files: goal files, checkpoints, tables -------------------------------


@pytest.mark.parametrize(
    ("doc", "needle"),
    [
        ({"points": [["a", 1], [2, 3], [4, 5], [6, 7]], "width": 64, "height": 36}, "4 finite"),
        pytest.param(
            {"points": [[1, 1], [2, 3], [4, 5], [6, 7]], "width": 0, "height": 36},
            "positive",
            marks=pytest.mark.slow,
        ),
        pytest.param(
            {"points": [[1, 1], [2, 3], [4, 5], [6, 7]], "width": 64, "height": 64},
            "aspect",
            marks=pytest.mark.slow,
        ),
        pytest.param(
            {"points": [[5, 5]] * 4, "width": 64, "height": 36}, "distinct", marks=pytest.mark.slow
        ),
        pytest.param(
            {"points": [[1, 1], [2, 3], [4, 5], [600, 7]], "width": 64, "height": 36},
            "outside",
            marks=pytest.mark.slow,
        ),
        (b"\x89\xff\x00binary", "not valid JSON"),
    ],
)
def test_bad_goal_file_is_refused(tmp_path, capsys, doc, needle):
    goal = tmp_path / "goal.json"
    goal.write_bytes(doc if isinstance(doc, bytes) else json.dumps(doc).encode())
    code = run_in_process("evaluate", tmp_path / "run", *EVAL, f"goal.file={goal}")
    err = capsys.readouterr().err
    assert code == 2 and str(goal) in err and needle in err, err
    assert "Traceback" not in err


def test_ckpt_folder_is_refused(tmp_path, capsys):
    code = run_in_process("evaluate", tmp_path / "e", *EVAL, f"ckpt={tmp_path}")
    err = capsys.readouterr().err
    assert code == 2 and "is a folder" in err and "Traceback" not in err


def test_garbage_init_checkpoint_is_refused(tmp_path, capsys):
    garbage = tmp_path / "garbage.ckpt"
    garbage.write_bytes(b"not a checkpoint at all")
    labels = tmp_path / "labels.csv"
    labels.write_text("image,run,frame,cmd_roll,cmd_pitch,cmd_yaw,error_px\n")
    code = run_in_process(
        "train",
        tmp_path / "t",
        "experiment=student_finetune_real",
        f"data.labels=[{labels}]",
        f"init_checkpoint={garbage}",
        "logger=none",
    )
    err = capsys.readouterr().err
    assert code == 2 and "garbage.ckpt" in err and "cannot be read" in err, err
    assert "Traceback" not in err


def _fake_run(root: Path, table: str) -> Path:
    run = root / "runs" / "r0"
    (run / "images").mkdir(parents=True)
    (run / "frames.csv").write_text(table)
    (run / "meta.json").write_text(
        json.dumps({"complete": True, "n_frames": 1, "ground_truth": False, "image_format": "png"})
    )
    cv2.imwrite(str(run / "images" / "000000.png"), np.zeros((36, 64, 3), np.uint8))
    return run


@pytest.mark.parametrize(("table", "needle"), [("", "cannot be read"), ("frame,t\n", "0 rows")])
def test_empty_frame_table_is_refused(tmp_path, capsys, table, needle):
    _fake_run(tmp_path / "src", table)
    code = run_in_process(
        "label", tmp_path / "lab", *LABEL, f"label.source={tmp_path / 'src'}", "perception=learned"
    )
    err = capsys.readouterr().err
    assert code == 2 and "frames.csv" in err and needle in err, err
    assert not (tmp_path / "lab" / "labels.csv").exists()


# ---- the validation layer itself ---------------------------------------------------------


@pytest.mark.slow
def test_every_shipped_configuration_is_valid(tmp_path, monkeypatch):
    from inprocess import compose_job
    from omegaconf import OmegaConf

    from nser.app.job import CONF_DIR
    from nser.sim.heldout import write_heldout

    # sim=heldout names files that `python -m nser.sim.heldout` writes (relative to the working
    # directory, like all data): a fresh checkout has them only after that command
    monkeypatch.chdir(tmp_path)
    write_heldout(tmp_path / "data" / "heldout_scene")
    # sim=twin_random's training cars ship in the checkout's data/training_cars
    (tmp_path / "data" / "training_cars").symlink_to(ROOT / "data" / "training_cars")

    conf = Path(CONF_DIR)
    combos = [  # every option of every group the flight jobs use, as shipped
        ("evaluate", [f"{g}={f.stem}"])
        for g in ("sim", "camera", "drone", "controller", "perception", "flight", "backend")
        for f in sorted((conf / g).glob("*.yaml"))
    ]
    combos += [
        (j, [f"preset={p}"]) for j in ("generate", "label", "fly") for p in ("quick", "paper")
    ]
    combos += [("generate", ["controller=teacher", "sim=twin_shifted", "perception=learned"])]
    combos += [
        ("train", [f"experiment={e}"])
        for e in (
            "yolo_sim",
            "splitter_sim",
            "student_pretrain_sim",
            "student_finetune_real",
            "student_dagger",
        )
    ]
    combos += [("annotate", []), ("benchmark", []), ("export", []), ("merge", []), ("dagger", [])]
    for job, ov in combos:
        c = OmegaConf.to_container(compose_job(job, *ov), resolve=True, throw_on_missing=False)
        assert problems(c) == [], (job, ov)


def test_unknown_keys_pass_and_rules_can_be_added():
    cfg = {"camera": {"width": 64, "brand_new_key": "anything"}, "new_group": {"x": [1, "a"]}}
    validate_config(cfg)
    try:
        register({"new_group.y": Real(gt=0)})
        validate_config(cfg)  # absent: not checked
        with pytest.raises(ConfigError, match=r"new_group\.y=0 .*> 0"):
            validate_config({**cfg, "new_group": {"y": 0}})
    finally:
        RULES.pop("new_group.y")
    with pytest.raises(ConfigError, match=r"sim\.poses\.a\.x.*sim\.poses\.b\.yaw_deg"):
        validate_config({"sim": {"poses": {"a": {"x": "?"}, "b": {"yaw_deg": float("nan")}}}})


# ---- the annotation page -----------------------------------------------------------------


@pytest.fixture
def page(tmp_path):
    from nser.annotate import Annotator, make_server

    run = tmp_path / "real"
    (run / "images").mkdir(parents=True)
    (run / "masks").mkdir()
    for i in range(3):
        mask = np.zeros((36, 64), np.uint8)
        cv2.rectangle(mask, (20, 10), (40, 25), 255, -1)
        cv2.imwrite(str(run / "images" / f"{i:06d}.png"), np.full((36, 64, 3), 60, np.uint8))
        if i < 2:  # frame 2 has no mask
            cv2.imwrite(str(run / "masks" / f"{i:06d}.png"), mask)
    server = make_server(Annotator(run), "127.0.0.1", 0)
    threading.Thread(target=server.serve_forever, args=(0.02,), daemon=True).start()
    yield run, server.server_address[1]
    server.shutdown()
    server.server_close()


def _post(port: int, body: bytes, headers: dict | None = None) -> tuple[int, dict]:
    req = urllib.request.Request(
        f"http://127.0.0.1:{port}/annotate",
        data=body,
        headers={"Content-Type": "application/json", **(headers or {})},
        method="POST",
    )
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


@pytest.mark.parametrize(
    ("body", "headers", "code"),
    [
        (b'{"i": -1, "x": 30, "y": 15}', None, 400),
        (b'{"i": 3, "x": 30, "y": 15}', None, 400),
        (b'{"i": 0.5, "x": 30, "y": 15}', None, 400),
        (b'{"i": 0, "x": NaN, "y": 15}', None, 400),
        (b'{"i": 0, "x": 1e309, "y": 15}', None, 400),
        (b'{"i": 0, "x": 500, "y": 15}', None, 400),
        (b'{"i": 0, "x": "30", "y": 15}', None, 400),
        (b"[1, 2]", None, 400),
        (b"null", None, 400),
        (b"{not json", None, 400),
        (b'{"i": 2, "x": 30, "y": 15}', None, 400),  # the frame has no mask
        (b'{"i": 0, "x": 30, "y": 15}' + b" " * 5000, None, 413),
        (b'{"i": 0, "x": 30, "y": 15}', {"Origin": "http://evil.example"}, 403),
        (b'{"i": 0, "x": 30, "y": 15}', {"Host": "evil.example"}, 403),
        (b'{"i": 0, "x": 30, "y": 15}', {"Content-Type": "text/plain"}, 415),
    ],
)
def test_annotation_page_rejects_bad_posts_and_keeps_serving(page, body, headers, code):
    run, port = page
    status, reply = _post(port, body, headers)
    assert status == code and "error" in reply
    assert not any((run / "parts").iterdir())  # nothing written
    status, reply = _post(port, b'{"i": 0, "x": 39, "y": 15}')  # the page still works
    assert status == 200 and reply["next"] == 1
    assert (run / "parts" / "000000.png").is_file()


def test_annotation_page_frame_index_is_checked(page):
    run, port = page
    for path, code in (("/frame/-1.png", 404), ("/frame/9.png", 404), ("/frame/2.png", 404)):
        with pytest.raises(urllib.error.HTTPError) as exc:
            urllib.request.urlopen(f"http://127.0.0.1:{port}{path}", timeout=10)
        assert exc.value.code == code and "error" in json.loads(exc.value.read())
    assert urllib.request.urlopen(f"http://127.0.0.1:{port}/frame/1.png").read()[:4] == b"\x89PNG"


def test_batch_annotation_checks_every_point_before_writing(tmp_path, capsys):
    run = tmp_path / "real"
    (run / "images").mkdir(parents=True)
    (run / "masks").mkdir()
    for i in range(2):
        cv2.imwrite(str(run / "images" / f"{i:06d}.png"), np.zeros((36, 64, 3), np.uint8))
        cv2.imwrite(str(run / "masks" / f"{i:06d}.png"), np.full((36, 64), 255, np.uint8))
    pts = tmp_path / "points.csv"
    pts.write_text("image,x,y\n000000.png,10,10\n000001.png,nan,3\n")
    code = run_in_process(
        "annotate", tmp_path / "o", f"annotate.source={run}", f"annotate.points_file={pts}"
    )
    err = capsys.readouterr().err
    assert code == 2 and "points_file" in err and "finite" in err
    assert not any((run / "parts").iterdir())
