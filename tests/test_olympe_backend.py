"""The Olympe backend without Olympe: frame conversion, command mapping, the safety state machine,
wall-clock pacing, full flights against scripted drone doubles (one flown in the twin), recording
in the shared run format, and the clear error when Olympe is missing. No network, no drone."""

from __future__ import annotations

import dataclasses
import inspect
import math
import subprocess
import sys
import threading
import time

import cv2
import numpy as np
import pandas as pd
import pytest
from conftest import ROOT, load_conf

from nser.core.errors import ConfigError, DataError
from nser.data.runs import check_run, read_table
from nser.flight.backends import TwinBackend
from nser.flight.controllers import TeacherController
from nser.flight.goal import capture_goal
from nser.flight.loop import fly
from nser.flight.olympe_backend import (
    DRONE_ENV_HINT,
    OlympeBackend,
    OlympeConfig,
    pcmd_to_piloting,
    yuv_to_bgr,
)
from nser.flight.safety import Safety, SafetyConfig, SafetyStop, State, clamp_pcmd
from nser.flight.types import STUDENT_TERMINATION, TEACHER_TERMINATION, Decision
from nser.geometry.camera import Intrinsics
from nser.ibvs.commands import CommandConfig, to_pcmd
from nser.perception.base import Observation
from nser.perception.oracle import OraclePerception
from nser.sim.drone import DroneParams, DroneState, KinematicDrone
from nser.sim.poses import start_pose

FLIGHT = {
    "gimbal_deg": 45,
    "frame_period_s": 1 / 15,
    "command_duration_s": 0.15,
    "termination": {"timeout_s": 75, "lost_timeout_s": 10},
}


# ---- doubles ---------------------------------------------------------------------------------


class VClock:
    """Virtual monotonic time: ``sleep`` advances it and lets the drone double stream frames."""

    def __init__(self, t: float = 100.0) -> None:
        self.t = t
        self.listeners: list = []

    def now(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        end = self.t + max(0.0, float(dt))
        while self.t < end - 1e-12:
            self.t = min(end, self.t + 1 / 120)
            for f in self.listeners:
                f(self.t)


def i420(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2YUV_I420)


def nv12_of(i420_frame: np.ndarray, w: int, h: int) -> np.ndarray:
    """NV12 (Y plane, then interleaved U/V) with the same planes as an I420 frame."""
    y = i420_frame[:h]
    u = i420_frame[h : h + h // 4].reshape(-1)
    v = i420_frame[h + h // 4 :].reshape(-1)
    uv = np.empty(u.size * 2, np.uint8)
    uv[0::2], uv[1::2] = u, v
    return np.vstack([y, uv.reshape(h // 2, w)])


class TimedCalls(list):
    """A call log that also notes the clock time of each call (in ``times``)."""

    def __init__(self, clock, times):
        super().__init__()
        self.clock, self.times = clock, times

    def append(self, item):
        self.times.append(self.clock.t)
        super().append(item)


class ScriptedLink:
    """A drone double with the OlympeLink methods: streams synthetic frames on a virtual clock
    and records every call. ``stall_at`` stops the stream; ``flying`` can be scripted."""

    def __init__(self, clock: VClock, w: int = 320, h: int = 180, fps: float = 30.0) -> None:
        self.clock, self.w, self.h, self.fps = clock, w, h, fps
        self.call_times: list[float] = []  # the clock time of each call
        self.calls: list[tuple] = TimedCalls(clock, self.call_times)
        self.on_frame = None
        self.next_frame_t = None
        self.stall_at: float | None = None
        self.takeoff_ok = True
        self.flying_state = "landed"
        self.land_after: float | None = None  # the drone lands by itself at this time
        self.frames_sent = 0
        self.fmt = "I420"
        self.gimbal_ok = True
        self.piloting_ok = True  # False: drone.piloting refuses (the link is down)
        self.drone_limits = {
            "max_tilt_deg": {"current": 20.0, "min": 1.0, "max": 40.0},
            "max_rotation_speed_dps": {"current": 200.0, "min": 3.0, "max": 200.0},
        }
        clock.listeners.append(self.tick)

    # DroneLink
    def connect(self) -> None:
        self.calls.append(("connect",))

    def start_video(self, on_frame) -> None:
        self.calls.append(("start_video",))
        self.on_frame = on_frame
        self.next_frame_t = self.clock.t

    def limits(self) -> dict:
        return {k: dict(v) for k, v in self.drone_limits.items()}

    def set_limit(self, key: str, value: float, timeout: float) -> bool:
        self.calls.append(("set_limit", key, value))
        self.drone_limits[key]["current"] = float(value)
        return True

    def takeoff(self, timeout: float) -> bool:
        self.calls.append(("takeoff",))
        self.clock.sleep(1.0)
        if self.takeoff_ok:
            self.flying_state = "hovering"
        return self.takeoff_ok

    def set_gimbal(self, pitch_deg: float, timeout: float) -> bool:
        self.calls.append(("gimbal", pitch_deg))
        return self.gimbal_ok

    def piloting(self, roll, pitch, yaw, gaz, duration) -> bool:
        self.calls.append(("piloting", roll, pitch, yaw, gaz, duration))
        return self.piloting_ok

    def hover(self) -> None:
        self.calls.append(("hover",))

    def land(self, timeout: float) -> bool:
        self.calls.append(("land",))
        self.flying_state = "landed"
        return True

    def telemetry(self) -> dict:
        return {
            "speed_x": 0.0,
            "speed_y": 0.0,
            "speed_z": 0.0,
            "roll": 0.0,
            "pitch": 0.0,
            "yaw_ned": 0.0,
            "altitude": 1.1,
            "battery": 90.0,
            "flying_state": self.flying_state,
        }

    def close(self) -> None:
        self.calls.append(("close",))

    # streaming
    def image(self, t: float) -> np.ndarray:
        img = np.full((self.h, self.w, 3), 90, np.uint8)
        cv2.rectangle(
            img, (self.w // 3, self.h // 3), (self.w // 2, self.h // 2), (200, 30, 30), -1
        )
        return img

    def tick(self, t: float) -> None:
        if self.land_after is not None and t >= self.land_after:
            self.flying_state = "landed"
        if self.on_frame is None or (self.stall_at is not None and t >= self.stall_at):
            return
        while self.next_frame_t <= t + 1e-9:
            yuv = i420(self.image(self.next_frame_t))
            if self.fmt == "NV12":
                yuv = nv12_of(yuv, self.w, self.h)
            self.frames_sent += 1
            self.on_frame(yuv, self.fmt)
            self.next_frame_t += 1.0 / self.fps

    def names(self) -> list[str]:
        return [c[0] for c in self.calls]

    def pilots(self) -> np.ndarray:
        return np.array([c[1:5] for c in self.calls if c[0] == "piloting"]).reshape(-1, 4)


class ScriptedController:
    """Decides from the frame index: ``plan(i) -> (pcmd, valid)``; may raise at frame ``fail_at``."""

    termination = TEACHER_TERMINATION
    needs_rgb = True

    def __init__(self, plan, fail_at: int | None = None, exc: BaseException | None = None):
        self.plan, self.fail_at, self.exc, self.i = plan, fail_at, exc, 0
        self.seen: list[Observation] = []

    def reset(self) -> None:
        self.i = 0

    def __call__(self, obs: Observation) -> Decision:
        if self.fail_at is not None and self.i == self.fail_at:
            raise self.exc
        self.seen.append(obs)
        pcmd, valid = self.plan(self.i)
        self.i += 1
        pcmd = np.asarray(pcmd, dtype=np.int64)
        return Decision(pcmd, np.zeros(3), None, None, 200.0 if valid else None, 1.0, valid)


def make_backend(
    link, clock, tmp_path=None, safety: dict | None = None, **backend
) -> OlympeBackend:
    b = {"address": "10.202.0.1", "confirm": False, "gimbal_settle_s": 0.5, **backend}
    if tmp_path is not None:
        b.setdefault("record", {"enabled": True, "root": str(tmp_path), "name": "flight"})
    cfg = OlympeConfig.from_cfg(b)
    # the watchdog runs on the wall clock: a generous bound keeps a loaded CI machine from
    # tripping it in tests that are not about it
    safety = {"watchdog_s": 20.0, **(safety or {})}
    sc = SafetyConfig.from_cfg(safety, dry_run=cfg.dry_run, watch_target=not cfg.record_only)
    intr = Intrinsics.from_hfov(160, 90)
    return OlympeBackend(link, intr, cfg, sc, now=clock.now, sleep=clock.sleep)


GOAL = np.array([[70.0, 40], [90, 40], [90, 60], [70, 60]])


def fly_scripted(backend, ctrl, flight=FLIGHT):
    return fly(backend, ctrl, GOAL, flight, "left", 0)


# ---- the interface ---------------------------------------------------------------------------

PROTOCOL = ("start", "observe", "send", "advance", "land", "report", "state", "close")


def test_both_backends_satisfy_the_backend_protocol():
    from nser.flight.backends import Backend

    for name in PROTOCOL:
        ref = inspect.signature(getattr(Backend, name))
        for cls in (TwinBackend, OlympeBackend):
            sig = inspect.signature(getattr(cls, name))
            assert list(sig.parameters)[: len(ref.parameters)] == list(ref.parameters), (cls, name)
    assert TwinBackend.clock == "sim" and OlympeBackend.clock == "wall"
    clock = VClock()
    b = make_backend(ScriptedLink(clock), clock)
    assert isinstance(b.intr, Intrinsics) and b.intr.width == 160


# ---- frames ----------------------------------------------------------------------------------


def synthetic_bgr(w: int = 1280, h: int = 720) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.stack([(xx * 255 // w), (yy * 255 // h), ((xx + yy) * 255 // (w + h))], -1)
    img = img.astype(np.uint8)
    cv2.circle(img, (w // 2, h // 2), h // 4, (20, 200, 240), -1)
    return img


@pytest.mark.parametrize("fmt", ["I420", "NV12"])
def test_yuv_frames_become_bgr_at_640x360_as_cv2_converts_them(fmt):
    bgr = synthetic_bgr()
    yuv = cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_I420)
    if fmt == "NV12":
        yuv = nv12_of(yuv, 1280, 720)
    out = yuv_to_bgr(yuv, fmt, 640, 360)
    assert out.shape == (360, 640, 3) and out.dtype == np.uint8
    code = cv2.COLOR_YUV2BGR_I420 if fmt == "I420" else cv2.COLOR_YUV2BGR_NV12
    ref = cv2.resize(cv2.cvtColor(yuv, code), (640, 360), interpolation=cv2.INTER_AREA)
    np.testing.assert_array_equal(out, ref)
    # and it is the picture: close to the original, colours in BGR order (the disc is yellow)
    small = cv2.resize(bgr, (640, 360), interpolation=cv2.INTER_AREA)
    assert np.abs(out.astype(int) - small).mean() < 4.0
    b, g, r = out[180, 320]
    assert r > 180 and g > 150 and b < 80
    # a stream already at 640×360 is not resized
    same = cv2.cvtColor(small, cv2.COLOR_BGR2YUV_I420)
    np.testing.assert_array_equal(
        yuv_to_bgr(same, "I420"), cv2.cvtColor(same, cv2.COLOR_YUV2BGR_I420)
    )


def test_bad_yuv_input_is_a_clear_error():
    with pytest.raises(ValueError, match="YV12"):
        yuv_to_bgr(np.zeros((540, 640), np.uint8), "YV12")
    with pytest.raises(ValueError, match="shape"):
        yuv_to_bgr(np.zeros((361, 640), np.uint8), "I420")


# ---- commands --------------------------------------------------------------------------------


def test_pcmd_maps_to_piloting_arguments_clamped_with_our_sign_conventions():
    assert pcmd_to_piloting([10, -20, 5]) == (10, -20, 5, 0)
    assert pcmd_to_piloting([100, -100, 100], (30, 30, 40)) == (30, -30, 40, 0)
    assert pcmd_to_piloting([-55, 55, -55], (30, 30, 40)) == (-30, 30, -40, 0)
    assert pcmd_to_piloting([np.nan, 1, 2]) == (0, 0, 0, 0)
    assert pcmd_to_piloting([1, 2]) == (0, 0, 0, 0)
    assert all(isinstance(v, int) for v in pcmd_to_piloting(np.array([3.0, 4.0, 5.0])))
    cfg = CommandConfig()
    # camera x right → roll right (+); camera y down = backwards for a pitched-down gimbal →
    # pitch − (backward); +ωz about the down-looking optical axis → yaw + (clockwise from above)
    roll, pitch, yaw, gaz = pcmd_to_piloting(to_pcmd([0.2, 0.0, 0.0], cfg))
    assert roll == 10 and pitch == 0 and yaw == 0 and gaz == 0
    assert pcmd_to_piloting(to_pcmd([0.0, 0.2, 0.0], cfg))[1] == -10
    assert pcmd_to_piloting(to_pcmd([0.0, 0.0, math.radians(30)], cfg))[2] == 50
    np.testing.assert_array_equal(clamp_pcmd([250, -3.4, 7.6]), [100, -3, 8])


# ---- the safety state machine ----------------------------------------------------------------


def flying(**kw) -> Safety:
    s = Safety(SafetyConfig(**kw))
    s.start(0.0)
    assert s.state is State.TAKING_OFF and s.command([5, 5, 5]) is None
    s.airborne(2.0)
    s.frame(2.0)
    assert s.state is State.TRACKING
    return s


def assert_landing(s: Safety, reason: str) -> None:
    assert s.state is State.LANDING and s.reason == reason and s.must_land
    assert s.command([10, 10, 10]) is None  # no more piloting once landing
    with pytest.raises(SafetyStop) as e:
        s.check()
    assert e.value.status == reason
    s.landed(True, 99.0)
    assert s.state is State.LANDED


def test_tracking_commands_are_clamped_and_zero_while_the_target_is_lost():
    s = flying(bounds=(30, 30, 40))
    np.testing.assert_array_equal(s.command([50, -50, 60]), [30, -30, 40])
    s.frame(3.0)
    s.target(False, 3.0)
    assert s.state is State.HOVER_LOST
    np.testing.assert_array_equal(s.command([50, -50, 60]), [0, 0, 0])
    s.frame(4.0)
    s.target(True, 4.0)
    assert s.state is State.TRACKING and s.command([1, 2, 3]).tolist() == [1, 2, 3]
    s.check()  # nothing ended the flight


def test_every_landing_trigger():
    s = flying()
    s.error("ValueError: boom", 3.0)
    assert_landing(s, "error")
    s = flying()
    s.interrupt(3.0)
    assert_landing(s, "interrupted")
    s = flying(max_flight_s=10.0)
    s.frame(11.9)
    s.tick(11.9)
    assert s.state is State.TRACKING
    s.frame(12.0)
    s.tick(12.0)
    assert_landing(s, "timeout")
    s = flying(lost_timeout_s=3.0)
    s.frame(5.0)
    s.target(False, 5.0)
    s.frame(7.9)
    s.target(False, 7.9)
    assert s.state is State.HOVER_LOST
    s.frame(8.0)
    s.target(False, 8.0)
    assert_landing(s, "lost")
    s = flying(stall_timeout_s=1.0)
    s.frame(5.0)
    s.tick(5.9)
    assert s.state is State.TRACKING
    s.tick(6.0)
    assert_landing(s, "stall")
    s = Safety(SafetyConfig(takeoff_timeout_s=5.0))
    s.start(0.0)
    s.frame(5.0)
    s.tick(5.0)
    assert_landing(s, "takeoff_timeout")
    s = flying()
    s.flying_state("hovering", 3.0)
    s.flying_state("landed", 4.0)
    assert_landing(s, "drone_landed")
    s = flying()
    s.flying_state("emergency", 3.0)
    assert_landing(s, "emergency")
    s = flying()
    s.finish("hard", 20.0)
    assert s.state is State.LANDING and s.reason == "hard"


def test_first_trigger_wins_and_failures_before_take_off_land_nothing():
    s = flying()
    s.frame(3.0)
    s.tick(10.0)  # stall
    s.interrupt(10.1)
    s.finish("hard", 10.2)
    assert s.reason == "stall"
    s.landed(False)
    assert s.state is State.ABORTED  # a landing that was not confirmed
    s = Safety(SafetyConfig())
    s.error("could not connect")
    assert s.state is State.ABORTED and not s.must_land


def test_dry_run_never_pilots_nor_lands():
    s = Safety(SafetyConfig(dry_run=True))
    s.start(0.0)
    assert s.state is State.TRACKING and not s.took_off
    assert s.command([10, 10, 10]) is None and not s.may_pilot
    s.flying_state("landed", 1.0)  # on the ground all along: not a landing
    assert s.state is State.TRACKING
    s.frame(1.0)
    s.tick(2.5)
    assert s.state is State.LANDING and s.reason == "stall" and not s.must_land
    # record-only: the pilot is in charge, a lost target does not end the recording
    s = Safety(SafetyConfig(dry_run=True, watch_target=False, lost_timeout_s=1.0))
    s.start(0.0)
    for t in np.arange(0.0, 5.0, 0.1):
        s.frame(t)
        s.target(False, t)
    assert s.state is State.HOVER_LOST and s.reason is None


def test_safety_config_errors_name_the_key():
    with pytest.raises(ConfigError, match=r"backend\.safety\.bounds"):
        SafetyConfig.from_cfg({"bounds": [30, 30]})
    with pytest.raises(ConfigError, match=r"backend\.safety\.stall_timeout_s"):
        SafetyConfig.from_cfg({"stall_timeout_s": 0})
    with pytest.raises(ConfigError, match="unknown keys"):
        SafetyConfig.from_cfg({"stal_timeout_s": 1})
    with pytest.raises(ConfigError, match=r"backend\.address"):
        OlympeConfig.from_cfg({"address": None})


# ---- wall-clock pacing -----------------------------------------------------------------------


def test_advance_sleeps_until_the_next_processed_frame_is_due():
    clock = VClock()
    link = ScriptedLink(clock)
    b = make_backend(link, clock)
    b.start("left", 0, 45.0)
    obs = b.observe()
    t_obs = clock.t
    clock.sleep(0.02)  # processing took 20 ms
    b.advance(1 / 15)
    assert clock.t == pytest.approx(t_obs + 1 / 15, abs=1e-6)
    obs2 = b.observe()
    assert 0.05 < obs2.t - obs.t < 0.1  # the newest frame, one period later
    clock.sleep(0.2)  # processing slower than the period: no sleep, no debt
    t = clock.t
    b.advance(1 / 15)
    assert clock.t == pytest.approx(t) and b.overruns == 1
    assert obs2.rgb.shape == (90, 160, 3) and obs2.pose["z"] == pytest.approx(1.1)
    b.close()


def test_real_time_pacing_with_a_streaming_thread():
    """On the real monotonic clock: frames from another thread, the loop paced at 20 Hz."""
    stop = threading.Event()

    class ThreadLink(ScriptedLink):
        def start_video(self, on_frame):
            frame = i420(self.image(0.0))

            def run():
                while not stop.is_set():
                    on_frame(frame, "I420")
                    time.sleep(1 / 60)

            threading.Thread(target=run, daemon=True).start()

        def takeoff(self, timeout):
            self.flying_state = "hovering"
            return True

    link = ThreadLink(VClock())
    cfg = OlympeConfig.from_cfg({"address": "10.202.0.1", "confirm": False, "gimbal_settle_s": 0})
    b = OlympeBackend(link, Intrinsics.from_hfov(160, 90), cfg, SafetyConfig())
    try:
        b.start("left", 0, 45.0)
        t0 = time.monotonic()
        ts = []
        for _ in range(6):
            ts.append(b.observe().t)
            b.send(np.array([1, 2, 3]), 0.15)
            b.advance(0.05)
        elapsed = time.monotonic() - t0
        assert 0.28 <= elapsed < 3.0, elapsed  # paced (≥ 6 × 50 ms), not a speed check
        assert all(0.02 < d < 0.2 for d in np.diff(ts))
    finally:
        stop.set()
        b.close()
    assert link.names()[-2:] == ["land", "close"]


# ---- whole flights against scripted doubles --------------------------------------------------


def test_scripted_flight_takes_off_pilots_and_lands_on_the_loop_timeout(tmp_path):
    clock = VClock()
    link = ScriptedLink(clock)
    b = make_backend(link, clock, tmp_path, safety={"bounds": [30, 30, 40]})
    ctrl = ScriptedController(lambda i: ([60, -5, -70], True))
    flight = dict(FLIGHT, termination={"timeout_s": 2.0, "lost_timeout_s": 10})
    res = fly_scripted(b, ctrl, flight)
    b.close()
    assert res.status == "timeout" and res.error is None
    names = link.names()
    assert names[:4] == ["connect", "start_video", "takeoff", "gimbal"]
    assert link.calls[3] == ("gimbal", 45.0)
    assert names[-3:] == ["hover", "land", "close"]
    p = link.pilots()
    assert len(p) == len(res.rows) and (p == [30, -5, -40, 0]).all()
    assert all(c[5] == pytest.approx(0.15) for c in link.calls if c[0] == "piloting")
    assert 28 <= len(res.rows) <= 32  # 2 s at 15 Hz
    assert b.safety.state is State.LANDED and b.safety.reason == "timeout"
    meta = check_run(tmp_path / "runs" / "flight")
    assert meta["n_frames"] == len(res.rows) and meta["status"] == "timeout"
    assert meta["intrinsics"]["width"] == 160 and meta["gimbal_deg"] == 45.0
    assert meta["source"] == "sphinx" and not meta["ground_truth"]
    df = read_table(tmp_path / "runs" / "flight")
    assert {"frame", "t", "cmd_roll", "sent_roll", "speed_x", "altitude", "flying_state"} <= set(
        df.columns
    )
    assert (df["cmd_roll"] == 60).all() and (df["sent_roll"] == 30).all()
    img = cv2.imread(str(tmp_path / "runs" / "flight" / "images" / "000000.jpg"))
    assert img.shape == (90, 160, 3)


@pytest.mark.parametrize(
    ("script", "status"),
    [
        ("exception", "error"),
        ("timeout", "timeout"),
        ("lost", "lost"),
        ("stall", "stall"),
        ("drone_landed", "drone_landed"),
    ],
)
def test_every_trigger_lands_the_drone(script, status, tmp_path):
    clock = VClock()
    link = ScriptedLink(clock)
    safety = {"lost_timeout_s": 0.5, "stall_timeout_s": 0.3, "max_flight_s": 1.0}
    plan, fail = (lambda i: ([10, 10, 10], True)), None
    if script == "exception":
        fail = 5
    elif script == "lost":
        plan = lambda i: ([0, 0, 0], i < 3)  # noqa: E731
    elif script == "stall":
        link.stall_at = clock.t + 2.0
    elif script == "drone_landed":
        link.land_after = clock.t + 2.0
    if script != "timeout":
        safety["max_flight_s"] = 30.0
    b = make_backend(link, clock, tmp_path, safety=safety)
    ctrl = ScriptedController(plan, fail_at=fail, exc=RuntimeError("perception crashed"))
    res = fly_scripted(b, ctrl)
    b.close()
    assert res.status == status, (res.status, res.error)
    assert "land" in link.names() and b.safety.state is State.LANDED
    assert link.names().index("land") > link.names().index("takeoff")
    if script == "exception":
        assert "perception crashed" in res.error and len(res.rows) == 5
    if script == "lost":
        assert (link.pilots()[3:] == 0).all()  # hovering while lost
    assert check_run(tmp_path / "runs" / "flight")["status"] == status


def test_ctrl_c_lands_then_propagates(tmp_path):
    clock = VClock()
    link = ScriptedLink(clock)
    b = make_backend(link, clock, tmp_path)
    ctrl = ScriptedController(lambda i: ([5, 5, 5], True), fail_at=4, exc=KeyboardInterrupt())
    with pytest.raises(KeyboardInterrupt):
        fly_scripted(b, ctrl)
    assert link.names()[-1] == "land" and b.safety.reason == "interrupted"
    b.close()
    assert check_run(tmp_path / "runs" / "flight")["n_frames"] == 4  # the frames are kept


def test_failed_take_off_or_interrupted_start_lands_and_raises():
    clock = VClock()
    link = ScriptedLink(clock)
    link.takeoff_ok = False
    b = make_backend(link, clock)
    with pytest.raises(SafetyStop, match="take-off"):
        b.start("left", 0, 45.0)
    assert link.names()[-1] == "land" and b.safety.reason == "takeoff_timeout"

    class Interrupted(ScriptedLink):
        def set_gimbal(self, pitch_deg, timeout):
            raise KeyboardInterrupt

    link = Interrupted(clock)
    b = make_backend(link, clock)
    with pytest.raises(KeyboardInterrupt):
        b.start("left", 0, 45.0)
    assert link.names()[-1] == "land" and b.safety.reason == "interrupted"


def test_dry_run_and_record_only_never_send_flight_commands(tmp_path):
    for mode in ("dry_run", "record_only"):
        clock = VClock()
        link = ScriptedLink(clock)
        link.fmt = "NV12"
        b = make_backend(link, clock, tmp_path / mode, **{mode: True})
        ctrl = ScriptedController(lambda i: ([20, 20, 20], True))
        flight = dict(FLIGHT, termination={"timeout_s": 1.0, "lost_timeout_s": 10})
        res = fly_scripted(b, ctrl, flight)
        b.close()
        assert res.status == "timeout" and len(res.rows) >= 14
        assert set(link.names()) == {"connect", "start_video", "gimbal", "close"}
        meta = check_run(tmp_path / mode / "runs" / "flight")
        assert meta["dry_run"] and meta["record_only"] == (mode == "record_only")
        df = read_table(tmp_path / mode / "runs" / "flight")
        assert (df["cmd_roll"] == 20).all() and (df["sent_roll"] == 0).all()
        assert ctrl.seen[0].rgb.shape == (90, 160, 3)  # NV12 decoded


def test_confirm_asks_before_take_off():
    clock = VClock()
    link = ScriptedLink(clock)
    cfg = OlympeConfig.from_cfg({"address": "192.168.42.1", "gimbal_settle_s": 0})
    asked = []
    b = OlympeBackend(
        link,
        Intrinsics.from_hfov(160, 90),
        cfg,
        SafetyConfig(),
        now=clock.now,
        sleep=clock.sleep,
        ask=lambda msg: asked.append((msg, list(link.names()))) or "",
    )
    b.start("down_left", 0, 45.0)
    assert "down_left" in asked[0][0] and "takeoff" not in asked[0][1]
    b.close()


class TwinLink(ScriptedLink):
    """A drone double flown in the digital twin: PCMD → kinematic Anafi → rendered frames.

    The frames are synthetic pictures of the twin's exact part map (car front red, back blue);
    the part map of each streamed frame is kept so an oracle perception can stand in for YOLO.
    """

    def __init__(self, clock, twin, sim_cfg, drone_cfg, pose: str):
        super().__init__(clock, twin.intr.width, twin.intr.height)
        self.twin = twin
        self.params = DroneParams(**drone_cfg)
        p = start_pose(pose, sim_cfg["poses"])
        self.drone = KinematicDrone(self.params, DroneState(p.x, p.y, self.params.altitude, p.yaw))
        self.cmd, self.cmd_until, self.last_t = np.zeros(3), 0.0, clock.t
        self.parts: dict[int, np.ndarray] = {}

    def piloting(self, roll, pitch, yaw, gaz, duration):
        super().piloting(roll, pitch, yaw, gaz, duration)
        self.cmd, self.cmd_until = np.array([roll, pitch, yaw], float), self.clock.t + duration

    def tick(self, t):
        if self.flying_state == "hovering" and t > self.last_t:
            self.drone.step(
                self.cmd if t <= self.cmd_until + 1e-9 else np.zeros(3), t - self.last_t
            )
        self.last_t = t
        super().tick(t)

    def image(self, t):
        s = self.drone.s
        part = self.twin.render(s.x, s.y, s.z, s.yaw, rgb=False).part
        self.parts[self.frames_sent + 1] = part  # the backend's frame sequence number
        palette = np.array([[90, 90, 90], [200, 40, 40], [40, 40, 200]], np.uint8)
        return palette[part]

    def telemetry(self):
        s, tel = self.drone.s, super().telemetry()
        vx = s.v_forward * math.cos(s.yaw) + s.v_right * math.sin(s.yaw)
        vy = s.v_forward * math.sin(s.yaw) - s.v_right * math.cos(s.yaw)
        tel.update(speed_x=vx, speed_y=-vy, yaw_ned=-s.yaw, altitude=s.z)  # NED
        return tel


class LinkOracle:
    """The oracle perception on the part map of the frame the backend streamed."""

    needs_rgb = True

    def __init__(self, link: TwinLink, width: int):
        self.link, self.oracle = link, OraclePerception(width)

    def reset(self):
        self.oracle.reset()

    def __call__(self, obs):
        part = self.link.parts[obs.extra["frame_seq"]]
        return self.oracle(Observation(obs.t, obs.rgb, part=part))


@pytest.mark.slow
def test_full_flight_in_the_twin_through_the_olympe_backend(tmp_path, sim_cfg, drone_cfg):
    from nser.sim.twin import Twin

    cam = dict(load_conf("camera", "anafi"), width=160, height=90)
    twin = Twin(sim_cfg, cam, quality="low")
    twin.set_gimbal(45.0)
    ctrl_cfg = load_conf("controller", "teacher")
    try:
        ref = TwinBackend(sim_cfg, cam, drone_cfg, twin=twin)
        goal = capture_goal(ref, OraclePerception(160), 45.0)
        clock = VClock()
        link = TwinLink(clock, twin, sim_cfg, drone_cfg, "down_left")
        b = make_backend(link, clock, tmp_path, safety={"bounds": [30, 30, 40]})
        ctrl = TeacherController(LinkOracle(link, 160), b.intr, goal, ctrl_cfg, 1.1, 45.0)
        flight = dict(load_conf("flight", "default"))
        res = fly(b, ctrl, goal, flight, "down_left", 0)
        b.close()
    finally:
        twin.close()
    assert res.status in ("hard", "soft"), (res.status, res.error)
    names = link.names()
    assert names[:4] == ["connect", "start_video", "takeoff", "gimbal"]
    assert names[-3:] == ["hover", "land", "close"]
    p = link.pilots()
    assert np.abs(p[:, 0]).max() <= 30 and np.abs(p[:, 2]).max() <= 40 and (p[:, 3] == 0).all()
    assert np.abs(p).sum() > 0
    df = pd.DataFrame(res.rows)
    assert df["error_px"].iloc[-1] < 15 and df["t"].iloc[-1] < 60
    # dead-reckoned odometry from the NED speeds matches the twin's flown distance
    assert df["distance"].iloc[-1] == pytest.approx(link.drone.distance, rel=0.1)
    meta = check_run(tmp_path / "runs" / "flight")
    assert meta["n_frames"] == len(df) and meta["status"] == res.status


@pytest.mark.slow
def test_heading_order_flies_on_the_drone_s_telemetry_yaw(tmp_path, sim_cfg, drone_cfg):
    """controller.keypoint_order=heading on the real backend: the yaw is the telemetry's
    (-yaw_ned), the car's heading comes from goal.heading_deg, and a split that names the other
    end in flight than at the goal still arrives."""
    from nser.flight.session import configured_heading
    from nser.sim.twin import Twin

    cam = dict(load_conf("camera", "anafi"), width=160, height=90)
    twin = Twin(sim_cfg, cam, quality="low")
    twin.set_gimbal(45.0)
    ctrl_cfg = dict(load_conf("controller", "teacher"), keypoint_order="heading")
    try:
        ref = TwinBackend(sim_cfg, cam, drone_cfg, twin=twin)
        goal = capture_goal(ref, OraclePerception(160), 45.0)
        clock = VClock()
        link = TwinLink(clock, twin, sim_cfg, drone_cfg, "left")
        b = make_backend(link, clock, tmp_path, safety={"bounds": [30, 30, 40]})
        swapped = SwappedInFlight(LinkOracle(link, 160))
        heading = configured_heading({"heading_deg": 0.0})  # the twin's car faces +x
        ctrl = TeacherController(swapped, b.intr, goal, ctrl_cfg, 1.1, 45.0, heading)
        res = fly(b, ctrl, goal, dict(load_conf("flight", "default")), "left", 0)
        b.close()
    finally:
        twin.close()
    assert res.status in ("hard", "soft"), (res.status, res.error)
    assert ctrl.reordered > 10 and ctrl.unanchored == 0
    assert pd.DataFrame(res.rows)["error_px"].iloc[-1] < 15


class SwappedInFlight:
    """A perception whose keypoints come with front and back exchanged."""

    def __init__(self, inner) -> None:
        self.inner, self.needs_rgb = inner, inner.needs_rgb

    def reset(self) -> None:
        self.inner.reset()

    def __call__(self, obs):
        res = self.inner(obs)
        if res.keypoints is None:
            return res
        return dataclasses.replace(res, keypoints=np.roll(res.keypoints, 2, axis=0))


# ---- configuration and the missing-Olympe error ----------------------------------------------


def fly_cfg(*overrides: str) -> dict:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="fly", overrides=["backend=olympe", *overrides])
    cfg = OmegaConf.to_container(cfg, resolve=False)
    cfg.pop("hydra", None)
    return OmegaConf.to_container(OmegaConf.create(cfg), resolve=True)


def test_backend_olympe_without_olympe_is_a_clear_config_error(monkeypatch):
    from nser.flight.session import build_backend

    monkeypatch.setitem(sys.modules, "olympe", None)  # as if not installed
    cfg = fly_cfg()
    assert cfg["backend"]["address"] == "192.168.42.1"
    with pytest.raises(ConfigError) as e:
        build_backend(cfg)
    msg = str(e.value)
    assert "parrot-olympe" in msg and '".[drone]"' in msg and ".venv-drone" in msg
    assert msg == DRONE_ENV_HINT and "\n" not in msg


def test_fly_job_with_backend_olympe_exits_with_the_install_hint(tmp_path):
    import importlib.util

    from conftest import run_job

    if importlib.util.find_spec("olympe") is not None:
        pytest.skip("olympe is installed here (the drone environment)")
    res = run_job("fly", "backend=olympe", f"hydra.run.dir={tmp_path / 'fly'}", timeout=120)
    assert res.returncode == 2, res.stderr[-2000:]
    assert '".[drone]"' in res.stderr and "Traceback" not in res.stderr


def test_olympe_config_checks(monkeypatch):
    link = ScriptedLink(VClock())
    with pytest.raises(ConfigError, match="perception=learned"):
        OlympeBackend.from_config(fly_cfg(), link=link)
    cfg = fly_cfg("perception=learned", "backend.dry_run=true", "camera.width=320")
    cfg["eval"] = {"workers": 2}
    with pytest.raises(ConfigError, match="eval.workers=1"):
        OlympeBackend.from_config(cfg, link=link)
    cfg["eval"] = {"workers": 1}
    b = OlympeBackend.from_config(cfg, link=link)
    assert b.cfg.dry_run and b.safety_cfg.dry_run and b.intr.width == 320
    assert b.safety_cfg.bounds == (30, 30, 40)
    with pytest.raises(ConfigError, match="goal.file"):
        b.start("goal", 0, 45.0)


def test_importing_nser_and_twin_jobs_never_import_olympe():
    code = (
        "import sys, importlib.abc\n"
        "class Block(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path, target=None):\n"
        "        if name.split('.')[0] in ('olympe', 'olympe_deps'):\n"
        "            raise ImportError('olympe imported')\n"
        "sys.meta_path.insert(0, Block())\n"
        "import nser, nser.flight.olympe_backend, nser.flight.olympe_link, nser.flight.session, nser.flight.loop, nser.fly\n"
        "print('ok')\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0 and "ok" in res.stdout, res.stderr[-2000:]


# ---- landing that cannot be skipped, watchdog, refused commands, PCMD scale ------------------


def test_a_failing_hover_does_not_skip_the_landing(tmp_path):
    clock = VClock()

    class HoverFails(ScriptedLink):
        def hover(self):
            super().hover()
            raise RuntimeError("piloting interface gone")

    link = HoverFails(clock)
    b = make_backend(link, clock, tmp_path)
    ctrl = ScriptedController(lambda i: ([5, 5, 5], True))
    res = fly_scripted(b, ctrl, dict(FLIGHT, termination={"timeout_s": 1.0, "lost_timeout_s": 10}))
    b.close()
    assert res.status == "timeout"
    assert link.names()[-3:] == ["hover", "land", "close"]
    assert b.safety.state is State.LANDED


@pytest.fixture
def job_sigterm():
    """The job layer's SIGTERM handler (nser.app.job): SIGTERM unwinds as SystemExit(143)."""
    import signal

    old = signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))
    yield signal
    signal.signal(signal.SIGTERM, old)


def test_a_second_sigterm_while_landing_is_held_until_the_drone_has_landed(job_sigterm):
    """First SIGTERM in the loop, the second one arrives (a real signal) during the hover."""
    signal = job_sigterm
    clock = VClock()

    class SecondSignal(ScriptedLink):
        def hover(self):
            super().hover()
            signal.raise_signal(signal.SIGTERM)

    link = SecondSignal(clock)
    b = make_backend(link, clock)
    ctrl = ScriptedController(
        lambda i: ([5, 5, 5], True), fail_at=4, exc=SystemExit(128 + signal.SIGTERM)
    )
    with pytest.raises(SystemExit):
        fly_scripted(b, ctrl)
    assert link.names()[-2:] == ["hover", "land"]
    assert b.safety.state is State.LANDED and b.safety.reason == "interrupted"


def test_a_second_ctrl_c_while_landing_is_held_until_the_landing_is_confirmed():
    """A real SIGINT during the Landing: it is held, the Landing is confirmed and recorded, then
    the KeyboardInterrupt goes on (Python raises a signal at the next bytecode, which could be
    after the confirmation: without holding, the state was sometimes left unfinished)."""
    import signal

    clock = VClock()

    class CtrlCOnce(ScriptedLink):
        def land(self, timeout):
            first = "land" not in self.names()
            out = super().land(timeout)
            if first:
                signal.raise_signal(signal.SIGINT)
            return out

    before = signal.getsignal(signal.SIGINT)
    link = CtrlCOnce(clock)
    b = make_backend(link, clock)
    ctrl = ScriptedController(lambda i: ([5, 5, 5], True), fail_at=4, exc=KeyboardInterrupt())
    for _ in range(20):  # the race it guards against depended on where the signal landed
        with pytest.raises(KeyboardInterrupt):
            fly_scripted(b, ctrl)
        assert link.names()[-2:] == ["hover", "land"] and link.names().count("land") == 1
        assert b.safety.state is State.LANDED and b.safety.reason == "interrupted"
        assert signal.getsignal(signal.SIGINT) is before  # the handler is given back
        link = CtrlCOnce(clock)
        b = make_backend(link, clock)
        ctrl = ScriptedController(lambda i: ([5, 5, 5], True), fail_at=4, exc=KeyboardInterrupt())


def test_a_landing_call_that_raises_keyboardinterrupt_is_sent_again():
    """An interruption raised by the link itself (not a signal) during the Landing: retried."""
    clock = VClock()

    class RaisesOnce(ScriptedLink):
        def land(self, timeout):
            first = "land" not in self.names()
            out = super().land(timeout)
            if first:
                raise KeyboardInterrupt
            return out

    link = RaisesOnce(clock)
    b = make_backend(link, clock)
    ctrl = ScriptedController(lambda i: ([5, 5, 5], True), fail_at=4, exc=KeyboardInterrupt())
    with pytest.raises(KeyboardInterrupt):
        fly_scripted(b, ctrl)
    assert link.names()[-3:] == ["hover", "land", "land"]
    assert b.safety.state is State.LANDED and b.safety.reason == "interrupted"


def test_a_second_sigterm_after_a_normal_ending_is_raised_after_the_landing(job_sigterm):
    signal = job_sigterm
    clock = VClock()

    class SignalInLanding(ScriptedLink):
        signalled = False

        def land(self, timeout):
            if not self.signalled:  # SystemExit before the first Landing goes out
                self.signalled = True
                signal.raise_signal(signal.SIGTERM)
            return super().land(timeout)

    link = SignalInLanding(clock)
    b = make_backend(link, clock)
    ctrl = ScriptedController(lambda i: ([5, 5, 5], True))
    with pytest.raises(SystemExit):
        fly_scripted(b, ctrl, dict(FLIGHT, termination={"timeout_s": 0.5, "lost_timeout_s": 10}))
    assert link.names().count("land") == 1 and b.safety.state is State.LANDED


def test_watchdog_lands_while_a_controller_call_hangs(tmp_path):
    """The controller blocks (real time) on frame 5; the watchdog thread lands the drone
    while it is still blocked, and nothing is piloted after the landing."""
    clock = VClock()
    link = ScriptedLink(clock)
    b = make_backend(link, clock, tmp_path, safety={"watchdog_s": 1.0, "watchdog_first_s": 10.0})
    release = threading.Event()
    landed_while_hung: list[bool] = []

    class Hangs(ScriptedController):
        def __call__(self, obs):
            if self.i == 5:
                t0 = time.monotonic()
                while not release.is_set() and time.monotonic() - t0 < 8.0:
                    if b.safety.state is State.LANDED:
                        landed_while_hung.append(True)
                        break
                    time.sleep(0.01)
            return super().__call__(obs)

    ctrl = Hangs(lambda i: ([10, 0, 0], True))
    t0 = time.monotonic()
    res = fly_scripted(b, ctrl)
    b.close()
    assert landed_while_hung == [True] and time.monotonic() - t0 < 7.0
    assert res.status == "watchdog" and b.watchdog.fired >= 1.0
    names = link.names()
    assert names.count("land") == 1 and "piloting" not in names[names.index("land") :]
    assert len(link.pilots()) == 5
    meta = check_run(tmp_path / "runs" / "flight")
    assert meta["status"] == "watchdog" and meta["watchdog_s"] == 1.0


def test_watchdog_stays_quiet_on_a_normal_flight():
    clock = VClock()
    link = ScriptedLink(clock)
    b = make_backend(link, clock, safety={"watchdog_s": 1.0, "watchdog_first_s": 2.0})
    ctrl = ScriptedController(lambda i: ([3, 0, 0], True))
    res = fly_scripted(b, ctrl, dict(FLIGHT, termination={"timeout_s": 2.0, "lost_timeout_s": 10}))
    b.close()
    assert res.status == "timeout" and b.watchdog.fired is None


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_commands_are_never_sent_and_the_flight_lands_with_error(bad, tmp_path):
    clock = VClock()
    link = ScriptedLink(clock)
    b = make_backend(link, clock, tmp_path)

    class Garbage(ScriptedController):
        def __call__(self, obs):
            d = super().__call__(obs)
            if self.i > 3:
                return Decision(
                    np.array([bad, 5.0, 5.0]), np.zeros(3), None, None, 200.0, 1.0, True
                )
            return d

    res = fly_scripted(b, Garbage(lambda i: ([5, 5, 5], True)))
    b.close()
    p = link.pilots()
    assert np.isfinite(p).all() and (np.abs(p[:, :3]) <= 30).all()
    assert (p[3:] == 0).all()  # the garbage command went out as a hover
    assert res.status == "error" and b.safety.state is State.LANDED
    assert link.names()[-3:] == ["hover", "land", "close"]


def test_the_student_turns_non_finite_outputs_into_a_hover():
    from nser.flight.student_controller import StudentController

    class Net:
        def predict_pcmd(self, rgb, rounded=True):
            return np.array([np.nan, 3.0, np.inf])

    for q in ("round", "error_feedback"):
        d = StudentController(Net(), q)(Observation(0.0, np.zeros((8, 8, 3), np.uint8)))
        assert (d.pcmd == 0).all() and d.pcmd.dtype.kind == "i"


def test_refused_piloting_commands_are_counted_and_land_the_drone(tmp_path):
    """The link drops mid-flight: drone.piloting returns False; 3 in a row end the flight."""
    clock = VClock()
    link = ScriptedLink(clock)
    b = make_backend(link, clock, tmp_path)

    class Drop(ScriptedController):
        def __call__(self, obs):
            if self.i == 6:
                link.piloting_ok = False
            return super().__call__(obs)

    res = fly_scripted(b, Drop(lambda i: ([5, 5, 5], True)))
    b.close()
    assert res.status == "piloting_failed", (res.status, res.error)
    assert b.sent_count == 6 and b.piloting_failures == 3
    assert link.names()[-3:] == ["hover", "land", "close"]
    meta = check_run(tmp_path / "runs" / "flight")
    assert meta["commands_sent"] == 6 and meta["piloting_failures"] == 3
    df = read_table(tmp_path / "runs" / "flight")
    assert (df["sent_roll"].iloc[6:] == 0).all()  # refused commands are not recorded as sent


def test_an_unconfirmed_gimbal_angle_lands_before_tracking():
    clock = VClock()
    link = ScriptedLink(clock)
    link.gimbal_ok = False
    b = make_backend(link, clock)
    with pytest.raises(SafetyStop, match="gimbal"):
        b.start("left", 0, 45.0)
    assert link.names()[-2:] == ["hover", "land"] and b.safety.reason == "gimbal"
    assert "piloting" not in link.names()


def test_pcmd_scale_is_read_recorded_and_settable(tmp_path, caplog):
    clock = VClock()
    link = ScriptedLink(clock)
    b = make_backend(link, clock, tmp_path / "read")
    fly_scripted(
        b,
        ScriptedController(lambda i: ([1, 0, 0], True)),
        dict(FLIGHT, termination={"timeout_s": 0.3, "lost_timeout_s": 10}),
    )
    b.close()
    assert "set_limit" not in link.names()
    meta = check_run(tmp_path / "read" / "runs" / "flight")
    assert meta["max_tilt_deg"] == 20.0 and meta["max_rotation_speed_dps"] == 200.0
    assert meta["drone_limits"]["max_tilt_deg"] == {"current": 20.0, "min": 1.0, "max": 40.0}

    link = ScriptedLink(clock)
    b = make_backend(link, clock, tmp_path / "set", max_tilt_deg=10, max_rotation_speed_dps=60)
    fly_scripted(
        b,
        ScriptedController(lambda i: ([1, 0, 0], True)),
        dict(FLIGHT, termination={"timeout_s": 0.3, "lost_timeout_s": 10}),
    )
    b.close()
    assert ("set_limit", "max_tilt_deg", 10.0) in link.calls
    assert ("set_limit", "max_rotation_speed_dps", 60.0) in link.calls
    assert link.names().index("set_limit") < link.names().index("takeoff")
    meta = check_run(tmp_path / "set" / "runs" / "flight")
    assert meta["max_tilt_deg"] == 10.0 and meta["max_rotation_speed_dps"] == 60.0

    link = ScriptedLink(clock)
    b = make_backend(link, clock, record_only=True, max_rotation_speed_dps=60)
    b.start("left", 0, 45.0)
    b.close()
    assert "set_limit" not in link.names()  # the pilot's drone is left as it is

    link = ScriptedLink(clock)
    b = make_backend(link, clock)
    b.info["twin_max_yaw_rate_deg"] = 60.0
    with caplog.at_level("WARNING"):
        b.start("left", 0, 45.0)
    b.close()
    assert "200 °/s, but the twin's commands assume 60 °/s" in caplog.text

    link = ScriptedLink(clock)
    b = make_backend(link, clock, max_rotation_speed_dps=500)
    with pytest.raises(ConfigError, match=r"max_rotation_speed_dps=500 is outside .*\[3, 200\]"):
        b.start("left", 0, 45.0)
    assert "takeoff" not in link.names()
    with pytest.raises(ConfigError, match="max_tilt_deg"):
        OlympeConfig.from_cfg({"address": "10.202.0.1", "max_tilt_deg": "steep"})


# ---- the student's lost-target rule off the twin ---------------------------------------------


class RedCar:
    """A visibility perception double: the target is 'found' when red pixels are in view
    (the scripted frames draw the car as a red box)."""

    needs_rgb = True

    def __init__(self):
        self.calls = 0

    def reset(self):
        pass

    def __call__(self, obs):
        from nser.perception.base import PerceptionResult

        self.calls += 1
        rgb = obs.rgb.astype(int)
        mask = (rgb[..., 0] > 150) & (rgb[..., 1] < 80)
        if mask.sum() < 10:
            return PerceptionResult(None)
        ys, xs = np.nonzero(mask)
        box = np.array(
            [
                [xs.min(), ys.min()],
                [xs.max(), ys.min()],
                [xs.max(), ys.max()],
                [xs.min(), ys.max()],
            ],
            float,
        )
        return PerceptionResult(box)


class CarLeaves(ScriptedLink):
    def __init__(self, clock, leave_at):
        super().__init__(clock)
        self.leave_at = leave_at

    def image(self, t):
        if t < self.leave_at:
            return super().image(t)
        return np.full((self.h, self.w, 3), 90, np.uint8)


class StudentLike(ScriptedController):
    termination = STUDENT_TERMINATION  # no perception: its decision is always "valid"


def test_student_off_the_twin_hovers_within_1s_of_losing_the_car_then_lands(tmp_path):
    clock = VClock()
    leave_at = clock.t + 3.0
    link = CarLeaves(clock, leave_at)
    watch = RedCar()
    cfg = OlympeConfig.from_cfg(
        {
            "address": "10.202.0.1",
            "confirm": False,
            "gimbal_settle_s": 0.5,
            "record": {"enabled": True, "root": str(tmp_path), "name": "flight"},
        }
    )
    b = OlympeBackend(
        link,
        Intrinsics.from_hfov(160, 90),
        cfg,
        SafetyConfig(),
        now=clock.now,
        sleep=clock.sleep,
        visibility=watch,
    )
    res = fly_scripted(b, StudentLike(lambda i: ([20, 20, 20], True)))
    b.close()
    assert res.status == "lost", (res.status, res.error)
    pil = [(c, t) for c, t in zip(link.calls, link.call_times, strict=True) if c[0] == "piloting"]
    moving = [t for c, t in pil if any(c[1:4])]
    hover = [t for c, t in pil if not any(c[1:4])]
    assert moving and hover and max(moving) < leave_at + 1.0  # hovering within 1 s
    assert min(hover) > leave_at
    land_t = link.call_times[link.names().index("land")]
    assert 3.0 <= land_t - leave_at <= 4.0  # backend.safety.lost_timeout_s = 3 s after that
    frames = len(res.rows)
    assert 0 < watch.calls < frames / 2  # a low-rate watch, not every frame
    df = read_table(tmp_path / "runs" / "flight")
    assert df["target_visible"].iloc[0] and not df["target_visible"].iloc[-1]


def test_student_on_a_real_drone_needs_a_visibility_perception():
    link = ScriptedLink(VClock())
    cfg = fly_cfg("controller=student", "backend.dry_run=true")
    with pytest.raises(ConfigError, match="perception=learned"):
        OlympeBackend.from_config(cfg, link=link)
    off = fly_cfg("controller=student", "backend.dry_run=true", "backend.visibility_every_s=0")
    assert OlympeBackend.from_config(off, link=link).visibility is None
    ok = fly_cfg("controller=student", "perception=learned", "backend.dry_run=true")
    with pytest.raises(DataError, match="perception.yolo_weights is not set"):
        OlympeBackend.from_config(ok, link=link)  # the watch is YOLO: its weights are needed
    b = OlympeBackend.from_config(ok, link=link, visibility=RedCar())
    assert isinstance(b.visibility, RedCar) and b.cfg.visibility_every_s == 0.25


def test_target_visibility_is_the_yolo_mask_large_enough():
    from types import SimpleNamespace

    from nser.flight.student_controller import TargetVisibility

    masks = iter([None, np.ones((4, 4), bool), np.ones((40, 40), bool)])

    def segmenter(rgb):
        m = next(masks)
        return None if m is None else SimpleNamespace(mask=m, confidence=0.9)

    watch = TargetVisibility(segmenter, width=640)
    rgb = np.zeros((360, 640, 3), np.uint8)
    seen = [watch(Observation(0.0, rgb)) for _ in range(3)]
    assert seen == [False, False, True] and watch.min_pixels == 60
    with pytest.raises(DataError, match="RGB"):
        watch(Observation(0.0, None))


@pytest.mark.slow
def test_target_visibility_runs_a_real_yolo_model(tmp_path):
    """The watch built from perception=learned's config over a real (untrained) YOLO11n-seg:
    it finds nothing at the confidence gate, so the car counts as out of view."""
    from nser._offline import ensure_offline
    from nser.flight.student_controller import TargetVisibility

    ensure_offline()
    from ultralytics import YOLO

    weights = tmp_path / "untrained.pt"
    YOLO("yolo11n-seg.yaml", task="segment").save(str(weights))
    watch = TargetVisibility.from_config(
        {"yolo_weights": str(weights), "imgsz": 64}, Intrinsics.from_hfov(160, 90)
    )
    assert watch(Observation(0.0, np.full((90, 160, 3), 90, np.uint8))) is False


def test_olympe_backend_uses_the_camera_calibration(tmp_path):
    """A real camera's calibration file sets the backend's intrinsics (and lens), as in the twin."""
    cal = tmp_path / "cam.json"
    cal.write_text(
        '{"width": 1280, "height": 720, "K": [[900, 0, 650], [0, 900, 350], [0, 0, 1]],'
        ' "dist": [-0.1, 0.01, 0, 0, 0]}'
    )
    link = ScriptedLink(VClock())
    cfg = fly_cfg("perception=learned", "backend.dry_run=true", f"camera.calibration={cal}")
    b = OlympeBackend.from_config(cfg, link=link)
    assert b.intr.f == pytest.approx(450.0) and b.intr.cx == pytest.approx(325.0)
    assert b.intr.lens is not None
    assert b._meta()["intrinsics"]["lens"]
