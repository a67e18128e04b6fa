"""DAgger data collection: the mixture pilot flies the student's or the teacher's command by
block, records the teacher's, ends on the teacher's rule; generate wires it per run."""

from __future__ import annotations

import numpy as np
import pytest

from nser.core.errors import ConfigError, DataError
from nser.flight.dagger import DaggerConfig, DaggerPilot
from nser.flight.types import STUDENT_TERMINATION, Decision, TerminationRule


def _decision(pcmd) -> Decision:
    return Decision(np.asarray(pcmd, np.int64), np.zeros(3), None, None, None, None, True)


class _Fixed:
    needs_rgb = False

    def __init__(self, pcmd, termination=STUDENT_TERMINATION) -> None:
        self.pcmd, self.termination, self.resets = pcmd, termination, 0

    def reset(self) -> None:
        self.resets += 1

    def __call__(self, obs) -> Decision:
        return _decision(self.pcmd)


def _fly(pilot: DaggerPilot, n: int) -> tuple[np.ndarray, np.ndarray]:
    labels, sent = [], []
    for _ in range(n):
        d = pilot(None)
        labels.append(d.pcmd)
        sent.append(pilot.sent(d.pcmd))
    return np.array(labels), np.array(sent)


def test_pilot_records_the_teacher_and_flies_blocks_of_either():
    rule = TerminationRule("teacher", own_view=True)
    teacher, student = _Fixed([5, 6, 7], rule), _Fixed([-1, -2, -3])
    pilot = DaggerPilot(teacher, student, DaggerConfig("s.ckpt", 0.5, 4), seed=3)
    assert pilot.termination is rule and pilot.needs_rgb
    labels, sent = _fly(pilot, 400)
    assert (labels == [5, 6, 7]).all()  # the label is always the teacher's command
    by_teacher = (sent == [5, 6, 7]).all(axis=1)
    assert ((sent == [-1, -2, -3]).all(axis=1) | by_teacher).all()
    blocks = by_teacher.reshape(-1, 4)
    assert (blocks == blocks[:, :1]).all()  # one pilot per block of hold_steps
    assert 0.35 < by_teacher.mean() < 0.65
    assert pilot.student_steps == int((~by_teacher).sum())
    pilot.reset()  # reproducible from the seed, and both controllers reset
    assert np.array_equal(_fly(pilot, 400)[1], sent)
    assert teacher.resets == student.resets == 2


@pytest.mark.parametrize(("beta", "teacher_share"), [(0.0, 0.0), (1.0, 1.0)])
def test_pilot_extremes(beta, teacher_share):
    pilot = DaggerPilot(_Fixed([9, 9, 9]), _Fixed([1, 1, 1]), DaggerConfig("s", beta, 5), 0)
    _, sent = _fly(pilot, 50)
    assert (sent == [9, 9, 9]).all(axis=1).mean() == teacher_share


def test_dagger_config_checks():
    assert not DaggerConfig.from_config(None).active
    assert not DaggerConfig.from_config({"student": None}).active
    assert DaggerConfig.from_config({"student": "a.ckpt", "beta": 1}).beta == 1.0
    with pytest.raises(ConfigError, match="dagger.beta"):
        DaggerConfig.from_config({"student": "a.ckpt", "beta": 1.5})
    with pytest.raises(ConfigError, match="dagger.hold_steps"):
        DaggerConfig.from_config({"student": "a.ckpt", "hold_steps": 0})


def test_generate_specs_carry_the_student_and_refuse_a_missing_one(tmp_path):
    from nser.generate import teacher_specs

    t = {
        "runs_per_pose": 2,
        "val_runs_per_pose": 1,
        "poses": ["left"],
        "gimbals": [45],
        "qualities": ["low"],
        "dagger": {"student": str(tmp_path / "none.ckpt"), "beta": 0.3, "hold_steps": 5},
    }
    g = {"seed": 0, "image_format": "jpg", "table_format": "csv"}
    with pytest.raises(DataError, match="none.ckpt does not exist"):
        teacher_specs(g, t)
    ckpt = tmp_path / "s.ckpt"
    ckpt.write_bytes(b"one")
    t["dagger"]["student"] = str(ckpt)
    a = teacher_specs(g, t)
    assert all(s["dagger"]["student"] == str(ckpt) and s["dagger"]["beta"] == 0.3 for s in a)
    ckpt.write_bytes(b"another student")  # a new student is new runs, never the old ones
    b = teacher_specs(g, t)
    assert a[0]["dagger"]["student_key"] != b[0]["dagger"]["student_key"]
    assert "dagger" not in teacher_specs(g, {**t, "dagger": {"student": None}})[0]


def test_dagger_rounds_train_the_architecture_of_the_given_student(tmp_path):
    """The paper's student stays the paper's student, whatever the preset's model.arch; a
    student told the heading stays told it."""
    import torch

    from nser.dagger import round_steps, student_model

    ck = tmp_path / "s.ckpt"
    torch.save({"hyper_parameters": {"arch": "student"}, "state_dict": {}}, ck)
    assert student_model(str(ck)) == ("student", False)
    d = {"seed": 1, "runs_per_pose": 2, "val_runs_per_pose": 1, "gimbals": [45]}
    d |= {"beta": 0.3, "hold_steps": 5}
    (_, job, args) = round_steps(d, 0, 2, str(ck), *student_model(str(ck)))[2]
    assert job == "train" and "model.arch=student" in args and "seed=0" in args
    assert not any("heading_input" in a for a in args)  # an image-only round's stage is as before
    flights = round_steps(d, 0, 2, str(ck), "student")[0][2]
    assert "generate.seed=2" in flights and not any(a.startswith("model.") for a in flights)
    told = tmp_path / "told.ckpt"
    torch.save({"hyper_parameters": {"arch": "student_fast", "heading_input": True}}, told)
    assert student_model(str(told)) == ("student_fast", True)
    assert "model.heading_input=true" in round_steps(d, 0, 1, str(told), "student_fast", True)[2][2]
    bad = tmp_path / "bad.ckpt"
    torch.save({"state_dict": {}}, bad)
    with pytest.raises(DataError, match="dagger.student=.*bad.ckpt"):
        student_model(str(bad))


def test_dagger_sim_goes_to_the_flights_and_labels_only(tmp_path, monkeypatch):
    """dagger.sim=twin_random: the round's flights fly randomised scenes and the labels rebuild
    them; the training job, which has no sim, is not given it."""
    import torch
    from omegaconf import OmegaConf

    import nser.dagger as dg

    ck, labels = tmp_path / "s.ckpt", tmp_path / "labels.csv"
    torch.save({"hyper_parameters": {"arch": "student_fast", "heading_input": True}}, ck)
    labels.write_text("image,run,cmd_roll,cmd_pitch,cmd_yaw\n")
    calls = []

    def step(out, r, name, job, args):
        calls.append((job, args))
        return {"dir": str(tmp_path / name), "labels_csv": str(labels), "best_checkpoint": str(ck)}

    monkeypatch.setattr(dg, "_step", step)
    monkeypatch.setattr(dg, "_task_overrides", lambda: ["preset=quick"])
    d = {"student": str(ck), "labels": [str(labels)], "rounds": 1, "sim": "twin_random"}
    d |= {"goal_file": None, "seed": 1, "runs_per_pose": 2, "val_runs_per_pose": 1}
    d |= {"gimbals": [45], "beta": 0.3, "hold_steps": 5}
    dg.run(OmegaConf.create({"dagger": d, "seed": 0}), tmp_path)
    jobs = dict(calls)
    assert "sim=twin_random" in jobs["generate"] and "sim=twin_random" in jobs["label"]
    assert not any(a.startswith("sim") for a in jobs["train"])
    assert "model.heading_input=true" in jobs["train"] and "preset=quick" in jobs["train"]
