"""Student: networks (params, FLOPs), label normalisation, data with ×5 augmentation, training."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import torch

from nser.core.errors import ConfigError, DataError
from nser.data.normalization import (
    CommandBounds,
    denormalize,
    normalize,
    resolve_bounds,
    round_pcmd,
    to_pcmd,
)
from nser.data.student_data import (
    CMD_COLUMNS,
    IMAGENET_MEAN,
    IMAGENET_STD,
    MIRROR_SIGNS,
    StudentDataModule,
    StudentDataset,
    load_label_tables,
    preprocess,
    read_rgb,
    split_by_run,
)
from nser.models import count_parameters
from nser.models.student import (
    StudentFast,
    StudentModule,
    StudentNet,
    build_student,
    count_flops,
)

SIM = CommandBounds.preset("sim")
CMDS = list(CMD_COLUMNS)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


# --- synthetic teacher-labelled frames --------------------------------------------------------
def _square_commands(cx: float, cy: float) -> tuple[int, int, int]:
    """Commands as a function of the square's centre (what the student has to learn)."""
    u, v = (cx - 32) / 20, (cy - 32) / 20  # in [-1, 1]
    return int(round(14 * u)), int(round(8 * v)), int(round(20 * u - 10 * v))


def write_frames(root: Path, n_runs: int = 4, per_run: int = 3, seed: int = 0) -> Path:
    """``n_runs × per_run`` 64×64 frames with a red square on textured grey; returns the table."""
    rng = np.random.default_rng(seed)
    (root / "images").mkdir(parents=True, exist_ok=True)
    rows = []
    positions = rng.permutation(list(itertools.product(range(12, 53, 10), range(12, 53, 10))))
    for i in range(n_runs * per_run):
        cx, cy = positions[i]
        img = rng.integers(90, 130, size=(64, 64, 3), dtype=np.uint8)
        cv2.rectangle(img, (cx - 7, cy - 7), (cx + 7, cy + 7), (30, 30, 220), -1)  # BGR red
        path = root / "images" / f"{i:04d}.png"
        cv2.imwrite(str(path), img)
        r, p, y = _square_commands(cx, cy)
        rows.append(
            {
                "image": str(path.resolve()),
                "run": f"run_{i // per_run:02d}",
                "cmd_roll": r,
                "cmd_pitch": p,
                "cmd_yaw": y,
                "valid": True,
            }
        )
    rows.append(  # an invalid row whose image does not even exist: must be skipped
        {
            "image": str(root / "gone.png"),
            "run": "run_00",
            "cmd_roll": 99,
            "cmd_pitch": 0,
            "cmd_yaw": 0,
            "valid": False,
        }
    )
    table = root / "labels.csv"
    pd.DataFrame(rows).to_csv(table, index=False)
    return table


@pytest.fixture(scope="module")
def table(tmp_path_factory) -> Path:
    return write_frames(tmp_path_factory.mktemp("student_frames"))


# --- networks ---------------------------------------------------------------------------------
def test_student_net_has_the_papers_parameter_count():
    assert count_parameters(StudentNet()) == 1_715_843


def test_flops_student_and_fast():
    flops = count_flops(StudentNet())
    assert abs(flops - 8.45e9) / 8.45e9 < 0.03
    fast = count_flops(StudentFast())
    assert fast * 5 <= flops
    assert count_parameters(StudentFast()) < count_parameters(StudentNet())


@pytest.mark.parametrize("arch", ["student", "student_fast"])
def test_outputs_are_tanh_bounded(arch):
    net = build_student(arch).eval()
    x = torch.randn(2, 3, 224, 224) * 50
    with torch.no_grad():
        y = net(x)
    assert y.shape == (2, 3)
    assert torch.all(y.abs() <= 1.0)


def test_build_student_rejects_unknown_names():
    with pytest.raises(ConfigError, match="student_fast"):
        build_student("resnet")


# --- normalisation ----------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["sim", "real"])
def test_round_trip_over_the_whole_integer_grid(name):
    b = CommandBounds.preset(name)
    axes = [np.arange(int(lo), int(hi) + 1) for lo, hi in zip(b.lo, b.hi, strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    y = normalize(grid, b)
    assert y.min() == -1.0 and y.max() == 1.0
    np.testing.assert_array_equal(to_pcmd(y, b), grid)
    # the dataset stores float32 labels: still exact
    np.testing.assert_array_equal(to_pcmd(y.astype(np.float32), b), grid)


def test_normalize_clips_and_maps_the_ends():
    b = SIM
    np.testing.assert_allclose(normalize(b.lo, b), -1.0)
    np.testing.assert_allclose(normalize(b.hi, b), 1.0)
    np.testing.assert_allclose(normalize([[-100, 50, 0]], b)[0, :2], [-1.0, 1.0])
    np.testing.assert_array_equal(to_pcmd([[-3.0, 7.0, 1.0]], b), [[-24, 9, 40]])
    np.testing.assert_allclose(denormalize([0.0, 0.0, 0.0], b), (b.lo + b.hi) / 2)
    np.testing.assert_array_equal(
        round_pcmd([150.0, -100.6, 2.5, -2.5, 0.49]), [100, -100, 3, -3, 0]
    )
    c = np.array([[5.0, -3.0, 12.0]])
    normalize(c, b)
    np.testing.assert_array_equal(c, [[5.0, -3.0, 12.0]])  # never in place


def test_bounds_from_commands_presets_and_serialisation(tmp_path):
    cmds = np.array([[-5, 0, 3], [7, 0, -2], [1, 0, 10]])
    b = CommandBounds.from_commands(cmds)
    np.testing.assert_array_equal(b.lo, [-5, -1, -2])  # constant pitch axis widened by ±1
    np.testing.assert_array_equal(b.hi, [7, 1, 10])
    assert CommandBounds.from_dict(json.loads(b.to_json())) == b
    assert CommandBounds.load(b.save(tmp_path / "b.json")) == b
    assert resolve_bounds("computed", cmds) == b
    assert resolve_bounds(b.to_dict()) == b
    np.testing.assert_array_equal(CommandBounds.preset("real").hi, [30, 30, 40])
    with pytest.raises(ConfigError, match="preset"):
        CommandBounds.preset("mars")
    with pytest.raises(ConfigError, match="hi must exceed lo"):
        CommandBounds([0, 0, 0], [1, 0, 1])
    with pytest.raises(DataError):
        CommandBounds.from_commands(np.zeros((0, 3)))


# --- label tables and split -------------------------------------------------------------------
def test_load_tables_skips_invalid_rows(table):
    df = load_label_tables([table])
    assert len(df) == 12 and df["cmd_roll"].max() < 99


def test_missing_column_and_missing_file_name_the_culprit(tmp_path, table):
    bad = tmp_path / "bad.csv"
    pd.read_csv(table).drop(columns=["cmd_yaw"]).to_csv(bad, index=False)
    with pytest.raises(DataError, match=r"bad\.csv.*'cmd_yaw'"):
        load_label_tables([bad])
    with pytest.raises(DataError, match="nope.csv"):
        load_label_tables([tmp_path / "nope.csv"])


def test_split_by_run_never_shares_a_run():
    df = pd.DataFrame({"run": [f"r{i // 7}" for i in range(70)], "image": "x"})
    train, val = split_by_run(df, 0.3, seed=1)
    assert len(train) + len(val) == 70
    assert set(train["run"]).isdisjoint(val["run"])
    assert val["run"].nunique() == 3
    again, _ = split_by_run(df, 0.3, seed=1)
    assert again.equals(train)
    with pytest.raises(DataError, match="by run"):
        split_by_run(df[df["run"] == "r0"], 0.2, seed=0)


# --- dataset ----------------------------------------------------------------------------------
def test_dataset_x5_augmentation(table):
    df = load_label_tables([table])
    ds = StudentDataset(df, SIM, copies=4, seed=0)
    assert len(ds) == 5 * 12
    assert ds.frame_and_copy(7) == (1, 2)
    original, label, cmd = ds[5]
    np.testing.assert_array_equal(original.numpy(), preprocess(read_rgb(df["image"][1])).numpy())
    assert torch.equal(original, ds[5][0])  # copy 0 is never augmented
    copies = [ds[5 + k][0] for k in range(1, 5)]
    for a in copies:
        assert not torch.equal(a, original)
    assert not torch.equal(copies[0], copies[1])
    assert not torch.equal(ds[6][0], ds[6][0])  # re-drawn at every fetch (every epoch differs)
    cmd1 = df.loc[1, CMDS].to_numpy(float)
    np.testing.assert_allclose(label.numpy(), normalize(cmd1, SIM), atol=1e-6)
    np.testing.assert_array_equal(cmd.numpy(), cmd1)
    for _ in range(3):  # labels are not normalised again on each fetch (the authors' bug)
        assert torch.equal(ds[5][1], label)
    lo = (0 - IMAGENET_MEAN) / IMAGENET_STD
    hi = (1 - IMAGENET_MEAN) / IMAGENET_STD
    for x in [original, *copies]:
        assert x.shape == (3, 224, 224) and x.dtype == torch.float32
        for c in range(3):
            assert lo[c] - 1e-5 <= x[c].min() and x[c].max() <= hi[c] + 1e-5
    val = StudentDataset(df, SIM, copies=0)
    assert len(val) == 12 and torch.equal(val[1][0], original)


def test_dataset_mirror_flips_image_and_command(table):
    df = load_label_tables([table])
    plain = StudentDataset(df, SIM, copies=0)
    flip = StudentDataset(df, SIM, copies=0, seed=0, hflip=1.0)
    x0, y0, c0 = plain[3]
    x1, y1, c1 = flip[3]
    assert torch.equal(x1, torch.flip(x0, dims=[2]))  # left-right mirrored image
    np.testing.assert_array_equal(c1.numpy(), c0.numpy() * MIRROR_SIGNS)  # roll, yaw negated
    np.testing.assert_allclose(y1.numpy(), normalize(c0.numpy() * MIRROR_SIGNS, SIM), atol=1e-6)
    half = StudentDataset(df, SIM, copies=0, seed=0, hflip=0.5)
    flipped = [not torch.equal(half[3][0], x0) for _ in range(40)]
    assert 5 < sum(flipped) < 35  # redrawn at every fetch
    with pytest.raises(ConfigError, match="data.hflip"):
        StudentDataset(df, SIM, hflip=1.5)
    # computed bounds cover the mirrored commands
    dm = StudentDataModule([table], bounds="computed", num_workers=0, hflip=0.5)
    cmds = load_label_tables([table])[CMDS].to_numpy(float)
    assert np.all(dm.bounds.lo <= (cmds * MIRROR_SIGNS).min(0))
    assert np.all(dm.bounds.hi >= (cmds * MIRROR_SIGNS).max(0))


def test_dataset_augmentation_is_seeded_per_worker(table):
    df = load_label_tables([table])
    a, b = StudentDataset(df, SIM, copies=4, seed=3), StudentDataset(df, SIM, copies=4, seed=3)
    assert torch.equal(a[1][0], b[1][0])
    b.reseed(4)
    assert not torch.equal(a[2][0], b[2][0])


def test_bgr_frames_become_rgb(tmp_path):
    red = np.zeros((40, 60, 3), np.uint8)
    red[..., 2] = 255  # pure red, as OpenCV stores it (BGR)
    cv2.imwrite(str(tmp_path / "red.png"), red)
    x = preprocess(read_rgb(tmp_path / "red.png"))
    means = x.mean(dim=(1, 2))
    assert means.argmax() == 0 and means[0] > 2.0


def test_datamodule_computed_bounds_and_split(table):
    dm = StudentDataModule(
        [table], bounds="computed", val_fraction=0.25, batch_size=4, num_workers=0, copies=4, seed=0
    )
    dm.setup("fit")
    assert dm.bounds == CommandBounds.from_commands(load_label_tables([table])[CMDS])
    assert len(dm.train_set) == 5 * 9 and len(dm.val_set) == 3
    assert set(dm.train_table["run"]).isdisjoint(dm.val_table["run"])
    x, y, c = next(iter(dm.train_dataloader()))
    assert x.shape == (4, 3, 224, 224) and y.shape == (4, 3) and y.abs().max() <= 1


# --- training ---------------------------------------------------------------------------------
@pytest.mark.slow
def test_tiny_training_lowers_val_loss_and_checkpoint_predicts(table, tmp_path):
    import lightning as L

    L.seed_everything(0, verbose=False)
    # Validation on the training frames: with 12 frames this checks that the loop learns, not
    # that it generalises. Input 64² (the frames' own size; both students are size-agnostic)
    # keeps ~50 steps affordable on 2 CPU cores; eval-mode batch norm needs ~30 steps to settle.
    dm = StudentDataModule(
        [table],
        bounds="sim",
        batch_size=6,
        num_workers=0,
        copies=1,
        seed=0,
        val_label_tables=[table],
        image_size=64,
    )
    model = StudentModule(arch="student_fast", bounds=dm.bounds.to_dict(), image_size=64)
    kw = dict(
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
    )
    before = L.Trainer(**kw).validate(model, datamodule=dm, verbose=False)[0]["val/loss"]
    trainer = L.Trainer(max_epochs=12, num_sanity_val_steps=0, **kw)
    trainer.fit(model, datamodule=dm)
    after = trainer.validate(model, datamodule=dm, verbose=False)[0]
    assert after["val/loss"] < 0.3 * before
    assert {"val/mae_pcmd", "val/mae_pcmd_roll", "val/mae_pcmd_yaw"} <= set(after)

    ckpt = tmp_path / "student.ckpt"
    trainer.save_checkpoint(ckpt)
    loaded = StudentModule.load_from_checkpoint(ckpt, map_location="cpu")
    assert CommandBounds.from_dict(loaded.hparams.bounds) == SIM
    assert loaded.hparams.arch == "student_fast"
    rgb = read_rgb(load_label_tables([table])["image"][0])
    cmd = loaded.predict_pcmd(rgb)
    assert cmd.shape == (3,) and cmd.dtype == np.int64
    assert np.all(cmd >= SIM.lo) and np.all(cmd <= SIM.hi)
    model.train()
    np.testing.assert_array_equal(cmd, model.predict_pcmd(rgb))  # eval-mode BN inside
    assert model.training  # the caller's mode is restored


def test_module_rejects_bad_config():
    with pytest.raises(ConfigError):
        StudentModule(arch="big")
    with pytest.raises(ConfigError):
        StudentModule(bounds="mars")
    with pytest.raises(ConfigError, match="lr_schedule"):
        StudentModule(lr_schedule="step")


def test_cosine_schedule_anneals_over_max_epochs():
    import types

    m = StudentModule(arch="student_fast", lr=1e-3, lr_schedule="cosine")
    m.trainer = types.SimpleNamespace(max_epochs=4)  # only what configure_optimizers reads
    conf = m.configure_optimizers()
    opt, sched = conf["optimizer"], conf["lr_scheduler"]["scheduler"]
    lrs = []
    for _ in range(4):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    assert lrs[0] == pytest.approx(1e-3) and all(a > b for a, b in itertools.pairwise(lrs))
    assert opt.param_groups[0]["lr"] == pytest.approx(5e-5)  # 5 % after max_epochs
    assert isinstance(StudentModule(arch="student_fast").configure_optimizers(), torch.optim.Adam)


class _ConstantStudent:
    """A student that always asks for the same continuous command (PCMD percent)."""

    def __init__(self, cmd):
        self.cmd = np.asarray(cmd, float)

    def predict_pcmd(self, rgb, rounded=True):
        return round_pcmd(self.cmd) if rounded else self.cmd.copy()


def test_student_controller_quantisers():
    from nser.flight.student_controller import StudentController
    from nser.perception.base import Observation

    obs = Observation(0.0, np.zeros((8, 8, 3), np.uint8))
    want = [0.4, -2.25, 0.0]
    rounded = StudentController(_ConstantStudent(want), "round")
    assert all(np.array_equal(rounded(obs).pcmd, [0, -2, 0]) for _ in range(5))
    fb = StudentController(_ConstantStudent(want), "error_feedback")
    sent = np.array([fb(obs).pcmd for _ in range(20)])
    assert sent.dtype.kind == "i" and set(np.unique(sent[:, 0])) == {0, 1}
    np.testing.assert_allclose(sent.mean(0), want, atol=0.05)  # the mean is the asked command
    assert np.abs(np.cumsum(sent - np.array(want), axis=0)).max() <= 0.5 + 1e-9
    fb.reset()
    assert np.array_equal(fb(obs).pcmd, [0, -2, 0])  # the carried error is forgotten
    nan = StudentController(_ConstantStudent([np.nan, 1, 1]), "error_feedback")
    assert np.array_equal(nan(obs).pcmd, [0, 0, 0])  # garbage in: hover
    with pytest.raises(ConfigError, match="controller.quantize"):
        StudentController(_ConstantStudent(want), "dither")
