"""The paper's termination rules on synthetic error / command streams."""

from __future__ import annotations

import numpy as np
import pytest

from nser.core.errors import ConfigError
from nser.ibvs.termination import Termination, TerminationConfig

DT = 1 / 15
ZERO = np.zeros(3, int)


def feed(term: Termination, errors, cmds=None, found=None, t0: float = 0.0):
    """Feed frames at 15 Hz; return (status, time) of the first termination or (None, t)."""
    t = t0
    for i, e in enumerate(errors):
        c = ZERO if cmds is None else np.asarray(cmds[i])
        f = True if found is None else found[i]
        s = term.update(t, e, c, found=f)
        if s:
            return s, t
        t += DT
    return None, t


def test_hard_fires_after_three_seconds_below_40px():
    term = Termination(TerminationConfig(), "teacher", 640)
    errors = [200.0] * 30 + [35.0] * 100
    status, t = feed(term, errors, cmds=[[5, 0, 0]] * 130)
    assert status == "hard"
    # below-threshold median from frame 32 (3 of the last 5 ≤ 40), held 3 s
    assert t == pytest.approx((32 + 45) * DT, abs=1.5 * DT)


def test_soft_needs_all_zero_commands_and_median_below_80():
    term = Termination(TerminationConfig(), "teacher", 640)
    status, _ = feed(term, [70.0] * 100, cmds=[[1, 0, 0]] * 100)
    assert status is None  # 70 px with non-zero commands: keep flying
    term = Termination(TerminationConfig(), "teacher", 640)
    status, t = feed(term, [70.0] * 100, cmds=[[0, 0, 0]] * 100)
    assert status == "soft" and t == pytest.approx(4 * DT + 3.0, abs=1.5 * DT)


def test_a_break_restarts_the_hold_timer():
    term = Termination(TerminationConfig(), "teacher", 640)
    errors = [30.0] * 40 + [None] * 5 + [30.0] * 60  # 2.7 s, a lost target, then again
    status, t = feed(term, errors, found=[e is not None for e in errors])
    assert status == "hard" and t > (45 + 4) * DT + 3.0 - 1e-6


def test_thresholds_scale_with_width():
    term = Termination(TerminationConfig(), "teacher", 320)  # 40 px at 640 → 20 px at 320
    status, _ = feed(term, [30.0] * 100, cmds=[[3, 0, 0]] * 100)
    assert status is None
    term = Termination(TerminationConfig(), "teacher", 320)
    assert feed(term, [19.0] * 100, cmds=[[3, 0, 0]] * 100)[0] == "hard"


def test_timeout_at_75s():
    term = Termination(TerminationConfig(), "teacher", 640)
    status, t = feed(term, [300.0] * 2000, cmds=[[10, 0, 0]] * 2000)
    assert status == "timeout" and t == pytest.approx(75.0, abs=DT)


def test_lost_target_hovers_then_gives_up():
    term = Termination(TerminationConfig(lost_timeout_s=10.0), "teacher", 640)
    n = 400
    status, t = feed(term, [None] * n, found=[False] * n)
    assert status == "lost" and t == pytest.approx(10.0, abs=DT)


def test_student_rule_on_small_commands():
    term = Termination(TerminationConfig(), "student", 640)
    cmds = [[5, -3, 2]] * 30 + [[1, -1, 0]] * 100
    status, t = feed(term, [None] * 130, cmds=cmds)
    assert status == "student" and t == pytest.approx((34 + 45) * DT, abs=1.5 * DT)
    term = Termination(TerminationConfig(), "student", 640)
    assert feed(term, [None] * 100, cmds=[[2, 0, 0]] * 100)[0] is None


def test_unknown_rule():
    with pytest.raises(ConfigError, match="rule"):
        Termination(TerminationConfig(), "pilot", 640)
