"""A student told the car's heading (``model.heading_input``): its input, network, data, flight."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pandas as pd
import pytest
import torch

from nser.core.errors import ConfigError, DataError
from nser.data.normalization import CommandBounds
from nser.data.student_data import (
    HEADING_MIRROR,
    StudentDataset,
    heading_input,
    read_label_table,
)
from nser.models import count_parameters
from nser.models.student import HeadingTold, StudentModule, build_student, count_flops

SIM = CommandBounds.preset("sim")


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_heading_input_is_the_yaw_relative_to_the_nose():
    np.testing.assert_allclose(heading_input(0.4, 0.4), [1.0, 0.0], atol=1e-7)  # behind: 0
    np.testing.assert_allclose(heading_input(math.pi + 0.2, 0.2), [-1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(heading_input(-3.0, 3.0), heading_input(2 * math.pi - 6.0, 0.0))
    h = heading_input(np.array([0.1, 0.5]), np.zeros(2))
    assert h.shape == (2, 2) and h.dtype == np.float32
    # a mirrored view mirrors the angle
    np.testing.assert_allclose(heading_input(0.3, 0.0) * HEADING_MIRROR, heading_input(-0.3, 0.0))


@pytest.mark.parametrize("arch", ["student", "student_fast"])
def test_the_told_network_adds_a_small_embedding_and_uses_the_heading(arch):
    torch.manual_seed(0)
    plain, told = build_student(arch), build_student(arch, heading_input=True)
    assert isinstance(told, HeadingTold)
    extra = (2 * 32 + 32) + 32 * 256  # the embedding and the head's wider first layer
    assert count_parameters(told) == count_parameters(plain) + extra
    told.eval()
    x = torch.rand(1, 3, 64, 64)
    behind = told(x, torch.tensor([[1.0, 0.0]]))
    front = told(x, torch.tensor([[-1.0, 0.0]]))
    assert behind.shape == (1, 3) and not torch.allclose(behind, front)
    assert count_flops(told, (1, 3, 64, 64)) > count_flops(plain, (1, 3, 64, 64))


def _table(tmp_path, with_heading=True, nan=False):
    rgb = np.random.default_rng(0).integers(0, 255, (32, 32, 3), np.uint8)
    cv2.imwrite(str(tmp_path / "a.png"), rgb)
    df = pd.DataFrame(
        {
            "image": ["a.png"] * 4,
            "run": ["r0", "r0", "r1", "r1"],
            "cmd_roll": [1, 2, 3, 4],
            "cmd_pitch": [0, 1, 0, 1],
            "cmd_yaw": [5, 6, 7, 8],
        }
    )
    if with_heading:
        df["yaw"] = [0.1, 0.2, 3.0, -3.0]
        df["car_heading"] = [0.0, 0.0, 0.0, np.nan if nan else 0.0]
    path = tmp_path / "labels.csv"
    df.to_csv(path, index=False)
    return path


def test_dataset_items_carry_the_heading_mirrored_with_the_frame(tmp_path):
    t = read_label_table(_table(tmp_path), heading=True)
    plain = StudentDataset(t, SIM, image_size=32)
    assert len(plain[0]) == 3  # an image-only student's items are unchanged
    ds = StudentDataset(t, SIM, image_size=32, heading=True)
    x, _, cmd, h = ds[1]
    np.testing.assert_allclose(h.numpy(), heading_input(0.2, 0.0))
    mirrored = StudentDataset(t, SIM, image_size=32, heading=True, hflip=1.0)
    xm, _, cmdm, hm = mirrored[1]
    np.testing.assert_allclose(hm.numpy(), heading_input(-0.2, 0.0))
    np.testing.assert_allclose(cmdm.numpy(), cmd.numpy() * [-1, 1, -1])
    assert torch.equal(xm, x.flip(-1))


def test_tables_without_a_heading_are_refused_by_name(tmp_path):
    with pytest.raises(DataError, match=r"labels\.csv has no column.*yaw.*car_heading"):
        read_label_table(_table(tmp_path, with_heading=False), heading=True)
    with pytest.raises(DataError, match=r"no finite yaw or car_heading.*goal\.heading_deg"):
        read_label_table(_table(tmp_path, nan=True), heading=True)
    read_label_table(_table(tmp_path, nan=True))  # an image-only student never reads them


def test_the_told_student_learns_what_the_image_cannot_show():
    """Frames that look alike, commands set by the heading alone (the nose and the tail of a car
    whose shape the student never saw): told the heading it fits them, the image alone cannot."""
    torch.manual_seed(0)
    n = 32
    ang = torch.linspace(-math.pi, math.pi, n + 1)[:-1]
    heads = torch.stack([ang.cos(), ang.sin()], 1)
    y = torch.stack([0.8 * ang.sin(), 0.5 * ang.cos(), -0.6 * ang.sin()], 1)
    x = torch.rand(1, 3, 32, 32).expand(n, -1, -1, -1).contiguous()
    losses = {}
    for told in (False, True):
        m = StudentModule(arch="student_fast", heading_input=told, image_size=32)
        opt = torch.optim.Adam(m.parameters(), 3e-3)
        for _ in range(60):
            opt.zero_grad()
            loss = m.loss_fn(m(x, heads if told else None), y)
            loss.backward()
            opt.step()
        losses[told] = float(loss.detach())
    assert losses[True] < 0.05 * losses[False]


class _Told:
    heading_input = True

    def __init__(self):
        self.seen = []

    def predict_pcmd(self, rgb, rounded=True, heading=None):
        self.seen.append(heading)
        return np.array([1.0, 2.0, 3.0])


def test_the_controller_gives_the_heading_and_hovers_without_a_yaw():
    from nser.flight.student_controller import StudentController
    from nser.perception.base import Observation

    with pytest.raises(ConfigError, match="goal.heading_deg"):
        StudentController(_Told())
    m = _Told()
    ctl = StudentController(m, heading=0.5)
    rgb = np.zeros((8, 8, 3), np.uint8)
    d = ctl(Observation(0.0, rgb, pose={"yaw": 0.5 + math.pi}))
    assert d.valid and list(d.pcmd) == [1, 2, 3]
    np.testing.assert_allclose(m.seen[-1], [-1.0, 0.0], atol=1e-6)
    for pose in (None, {"yaw": float("nan")}):
        lost = ctl(Observation(0.1, rgb, pose=pose))
        assert not lost.valid and list(lost.pcmd) == [0, 0, 0]


def test_paths_that_take_the_image_alone_refuse_a_told_student(tmp_path):
    m = StudentModule(arch="student_fast", heading_input=True, image_size=32)
    with pytest.raises(ConfigError, match="conv=direct"):
        m.set_inference_precision("fp32", "winograd")
    from nser.deploy.onnx import export_student_onnx

    with pytest.raises(ConfigError, match="runtime=torch"):
        export_student_onnx(m, tmp_path / "s.onnx")
    assert not (tmp_path / "s.onnx").exists()
    rgb = np.zeros((32, 32, 3), np.uint8)
    assert m.predict_pcmd(rgb, heading=heading_input(0.0, 0.0)).shape == (3,)
    with pytest.raises(DataError, match="heading"):
        m.predict_pcmd(rgb)
