"""The Olympe backend against the real `parrot-olympe` package (the drone environment).

Every message is built by Olympe's own classes with the backend's exact arguments (Olympe
validates message, argument and enum names when it builds them); ``OlympeLink`` is driven through
a whole flight over an autospecced ``olympe.Drone`` and the real Pdraw interface (autospec checks
every call against Olympe's real signatures); a real ``olympe.Drone`` connecting to 127.0.0.1
must fail with the clear error in bounded time. Skipped where Olympe is not installed (the main
environment): `.ci/run` runs this module in the drone environment.
"""

from __future__ import annotations

import inspect
import time
from unittest import mock

import cv2
import numpy as np
import pytest

olympe = pytest.importorskip("olympe")

from nser.core.errors import NserError  # noqa: E402
from nser.flight.loop import fly  # noqa: E402
from nser.flight.olympe_backend import OlympeBackend, OlympeConfig  # noqa: E402
from nser.flight.olympe_link import (  # noqa: E402
    LIMIT_MESSAGES,
    TELEMETRY_MESSAGES,
    OlympeLink,
    _message,
)
from nser.flight.safety import SafetyConfig, State  # noqa: E402
from nser.flight.types import TEACHER_TERMINATION  # noqa: E402
from nser.geometry.camera import Intrinsics  # noqa: E402

try:  # Olympe 8.x
    from olympe.features.video.pdraw import Pdraw
except ImportError:  # Olympe 7.x
    from olympe.video.pdraw import Pdraw

from olympe.messages.ardrone3.Piloting import PCMD  # noqa: E402

MAJOR = int(olympe.__version__.split(".")[0])


# ---- an Olympe drone with only its transport faked -------------------------------------------


def flatten(exp) -> list[tuple[str, str, dict]]:
    """(kind, message name, arguments) of every part of an Olympe expectation, in order."""
    if getattr(exp, "command_message", None) is not None:
        return [("command", exp.command_message.fullName, dict(exp.command_args))]
    if getattr(exp, "expected_message", None) is not None:
        return [("event", exp.expected_message.fullName, dict(exp.expected_args))]
    subs = [exp._check_expectation] if hasattr(exp, "_check_expectation") else None
    if subs is not None:  # check_wait: a state check, then the same as an event wait
        return flatten(exp._check_expectation)
    out: list[tuple[str, str, dict]] = []
    for e in getattr(exp, "expectations", []):
        out += flatten(e)
    return out


class FakeDrone:
    """``mock.create_autospec(olympe.Drone)`` with a real-Pdraw-spec ``streaming``: connects,
    answers every expectation with success and reports states keyed by the real argument names.
    ``sent`` keeps every expectation passed to ``drone(...)``; ``pcmd`` the PCMD objects built
    by Olympe for each ``piloting`` call."""

    def __init__(self) -> None:
        self.drone = mock.create_autospec(olympe.Drone, instance=True)
        self.pdraw = mock.create_autospec(Pdraw, instance=True)
        self.drone.streaming = self.pdraw
        self.drone.connect.return_value = True
        self.sent: list = []
        self.pcmd: list = []
        self.success = True
        self.states = {
            "ardrone3.PilotingState.SpeedChanged": {"speedX": 0.5, "speedY": -0.25, "speedZ": 0.0},
            "ardrone3.PilotingState.AttitudeChanged": {"roll": 0.01, "pitch": -0.02, "yaw": 1.0},
            "ardrone3.PilotingState.AltitudeChanged": {"altitude": 1.1},
            "common.CommonState.BatteryStateChanged": {"percent": 87},
            "ardrone3.PilotingState.FlyingStateChanged": {
                "state": _message("ardrone3.PilotingState.FlyingStateChanged").args_enum["state"][
                    "hovering"
                ]
            },
            "ardrone3.PilotingSettingsState.MaxTiltChanged": {
                "current": 20.0,
                "min": 1.0,
                "max": 40.0,
            },
            "ardrone3.SpeedSettingsState.MaxRotationSpeedChanged": {
                "current": 200.0,
                "min": 3.0,
                "max": 200.0,
            },
        }
        self.drone.side_effect = self._call
        self.drone.get_state.side_effect = self._get_state
        self.drone.piloting.side_effect = self._piloting

    def _call(self, expectation):
        self.sent.append(expectation)
        for kind, name, args in flatten(expectation):  # a settings command changes its state
            for cmd_mod, cmd, state_mod, state in LIMIT_MESSAGES.values():
                if kind == "command" and name == f"ardrone3.{cmd_mod}.{cmd}" and self.success:
                    self.states[f"ardrone3.{state_mod}.{state}"]["current"] = args["current"]
        ev = mock.MagicMock()
        ev.wait.return_value.success.return_value = self.success
        return ev

    def _get_state(self, message):
        name = message.fullName
        if name not in self.states:
            raise RuntimeError(f"{name} state not received")
        st = self.states[name]
        assert set(st) <= set(message.args_name), (name, st, message.args_name)
        return dict(st)

    def _piloting(self, roll, pitch, yaw, gaz, piloting_time):
        # what Olympe's piloting loop sends every 25 ms, built by Olympe itself
        self.pcmd.append(
            PCMD(flag=1, roll=roll, pitch=pitch, yaw=yaw, gaz=gaz, timestampAndSeqNum=0)
        )
        return True

    def names(self) -> list[str]:
        return [n for e in self.sent for _, n, _ in flatten(e)]

    def raw_cb(self):
        call = self.pdraw.play.call_args if MAJOR >= 8 else self.pdraw.set_callbacks.call_args
        return call.kwargs["raw_cb"]


def video_frame(rgb: np.ndarray):
    f = mock.create_autospec(olympe.VideoFrame, instance=True)
    f.format.return_value = olympe.VDEF_I420
    f.as_ndarray.return_value = cv2.cvtColor(rgb, cv2.COLOR_RGB2YUV_I420)
    return f


@pytest.fixture
def fake(monkeypatch) -> FakeDrone:
    fd = FakeDrone()
    monkeypatch.setattr(olympe, "Drone", lambda address, *a, **k: fd.drone)
    return fd


# ---- message names and arguments -------------------------------------------------------------


def test_telemetry_and_limit_keys_are_real_message_arguments():
    for path, fields in TELEMETRY_MESSAGES.items():
        assert set(fields) <= set(_message(path).args_name), path
    for cmd_mod, cmd, state_mod, state in LIMIT_MESSAGES.values():
        assert _message(f"ardrone3.{cmd_mod}.{cmd}").args_name == ["current"]
        assert _message(f"ardrone3.{state_mod}.{state}").args_name == ["current", "min", "max"]
    with pytest.raises(ValueError, match="no such"):  # Olympe really validates names
        _message("ardrone3.PilotingState.AltitudeChanged")(altitud=1.0)


def test_link_flight_through_real_olympe_messages(fake):
    link = OlympeLink("10.202.0.1", retries=2, connect_timeout_s=5, video_timeout_s=4)
    link.connect()
    kw = fake.drone.connect.call_args.kwargs
    assert kw["retry"] == 2 and kw["timeout"] == (45.0 if MAJOR >= 8 else 2.5)
    assert link.limits() == {
        "max_tilt_deg": {"current": 20.0, "min": 1.0, "max": 40.0},
        "max_rotation_speed_dps": {"current": 200.0, "min": 3.0, "max": 200.0},
    }
    got = []
    link.start_video(lambda yuv, fmt: got.append((yuv.shape, fmt)))
    if MAJOR >= 8:  # play(raw_cb=..., flush_raw_cb=...) registers the callbacks itself
        fake.pdraw.set_callbacks.assert_not_called()
        assert fake.pdraw.play.call_args.kwargs["timeout"] == 4
    else:
        assert fake.pdraw.play.call_args.kwargs == {"timeout": 4}
    fake.raw_cb()(video_frame(np.zeros((90, 160, 3), np.uint8)))
    assert got == [((135, 160), "I420")]

    assert link.takeoff(20.0)
    assert flatten(fake.sent[-1]) == [
        ("command", "ardrone3.Piloting.TakeOff", {}),
        ("event", "ardrone3.PilotingState.FlyingStateChanged", {"state": mock.ANY}),
    ]
    assert link.set_gimbal(45.0, 5.0)
    parts = flatten(fake.sent[-1])
    assert parts[0][:2] == ("command", "gimbal.set_target")
    assert parts[0][2]["pitch"] == -45.0
    assert parts[1] == ("event", "gimbal.attitude", {"gimbal_id": 0, "pitch_absolute": -45.0})
    assert fake.sent[-1].expectations[1]._float_tol == (1e-7, 1.0)

    assert link.set_limit("max_rotation_speed_dps", 60.0, 5.0)
    assert flatten(fake.sent[-1]) == [
        ("command", "ardrone3.SpeedSettings.MaxRotationSpeed", {"current": 60.0}),
        ("event", "ardrone3.SpeedSettingsState.MaxRotationSpeedChanged", {"current": 60.0}),
    ]
    assert link.piloting(30, -5, -40, 0, 0.15) is True
    assert link.hover() is True
    p = fake.pcmd[0]
    assert [p.command_args[k] for k in ("roll", "pitch", "yaw", "gaz")] == [30, -5, -40, 0]
    tel = link.telemetry()
    assert tel == {
        "speed_x": 0.5,
        "speed_y": -0.25,
        "speed_z": 0.0,
        "roll": 0.01,
        "pitch": -0.02,
        "yaw_ned": 1.0,
        "altitude": 1.1,
        "battery": 87.0,
        "flying_state": "hovering",
    }
    assert link.land(15.0)
    assert fake.names()[-2:] == [
        "ardrone3.Piloting.Landing",
        "ardrone3.PilotingState.FlyingStateChanged",
    ]
    link.close()
    fake.pdraw.stop.assert_called_once()
    fake.drone.stop_piloting.assert_called_once()
    fake.drone.disconnect.assert_called_once()


def test_refused_piloting_is_reported(fake):
    link = OlympeLink("10.202.0.1")
    fake.drone.piloting.side_effect = None
    fake.drone.piloting.return_value = False  # Olympe: piloting interface could not start
    assert link.piloting(1, 2, 3, 0, 0.15) is False and link.hover() is False


def test_play_timeout_and_a_missing_stream_are_clear_errors(fake):
    link = OlympeLink("10.202.0.1", video_timeout_s=3)
    fake.pdraw.play.side_effect = TimeoutError()
    with pytest.raises(NserError, match=r"did not open within 3 s \(backend.video_timeout_s\)"):
        link.start_video(lambda *a: None)
    fake.drone.streaming = None
    with pytest.raises(NserError, match="no video interface"):
        link.start_video(lambda *a: None)


def test_close_after_a_link_drop_still_stops_piloting_and_disconnects(fake, caplog):
    link = OlympeLink("10.202.0.1")
    link.connect()
    link.start_video(lambda *a: None)
    fake.drone.streaming = None  # what Olympe does when the link drops
    fake.drone.stop_piloting.side_effect = RuntimeError("no device")
    link.close()  # no exception
    fake.drone.stop_piloting.assert_called_once()
    fake.drone.disconnect.assert_called_once()
    fake.drone.destroy.assert_called_once()
    assert "Traceback" not in caplog.text


# ---- the backend over the link: dry run and full fake flight ---------------------------------


class Clock:
    def __init__(self, fake: FakeDrone, w: int = 160, h: int = 90) -> None:
        self.t, self.fake, self.next = 100.0, fake, 100.0
        img = np.full((h, w, 3), 90, np.uint8)
        cv2.rectangle(img, (50, 30), (80, 60), (200, 30, 30), -1)
        self.frame = video_frame(img)

    def now(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        end = self.t + max(0.0, dt)
        while self.t < end - 1e-12:
            self.t = min(end, self.t + 1 / 120)
            if self.fake.pdraw.play.called and self.t >= self.next:
                self.fake.raw_cb()(self.frame)
                self.next += 1 / 30


class Steady:
    termination = TEACHER_TERMINATION
    needs_rgb = True

    def reset(self) -> None:
        pass

    def __call__(self, obs):
        from nser.flight.types import Decision

        return Decision(np.array([60, -5, -70]), np.zeros(3), None, None, 200.0, 1.0, True)


FLIGHT = {
    "gimbal_deg": 45,
    "frame_period_s": 1 / 15,
    "command_duration_s": 0.15,
    "termination": {"timeout_s": 1.0, "lost_timeout_s": 10},
}
GOAL = np.array([[70.0, 40], [90, 40], [90, 60], [70, 60]])


def backend(fake: FakeDrone, **b) -> tuple[OlympeBackend, Clock]:
    clock = Clock(fake)
    cfg = OlympeConfig.from_cfg(
        {"address": "10.202.0.1", "confirm": False, "gimbal_settle_s": 0.1, **b}
    )
    sc = SafetyConfig(dry_run=cfg.dry_run, watchdog_s=20.0)  # wall clock: generous under load
    link = OlympeLink(cfg.address, cfg.connect_retries, cfg.connect_timeout_s)
    # the first frame arrives once play() has registered the callback
    fake.pdraw.play.side_effect = lambda *a, **k: True
    return OlympeBackend(
        link, Intrinsics.from_hfov(160, 90), cfg, sc, now=clock.now, sleep=clock.sleep
    ), clock


def test_dry_run_reaches_the_tracking_loop_and_sends_no_piloting_command(fake):
    b, _ = backend(fake, dry_run=True)
    res = fly(b, Steady(), GOAL, FLIGHT, "left", 0)
    b.close()
    assert res.status == "timeout" and len(res.rows) >= 14
    fake.drone.piloting.assert_not_called()
    names = fake.names()
    assert "ardrone3.Piloting.TakeOff" not in names and "ardrone3.Piloting.Landing" not in names
    assert "gimbal.set_target" in names


def test_full_fake_flight_sends_pcmd_objects_built_by_olympe(fake, tmp_path):
    b, _ = backend(
        fake,
        max_rotation_speed_dps=60,
        record={"enabled": True, "root": str(tmp_path), "name": "f"},
    )
    res = fly(b, Steady(), GOAL, FLIGHT, "left", 0)
    b.close()
    assert res.status == "timeout" and b.safety.state is State.LANDED
    names = fake.names()
    order = [
        names.index("ardrone3.SpeedSettings.MaxRotationSpeed"),
        names.index("ardrone3.Piloting.TakeOff"),
        names.index("gimbal.set_target"),
        names.index("ardrone3.Piloting.Landing"),
    ]
    assert order == sorted(order)
    assert len(fake.pcmd) == len(res.rows) + 1  # one per frame, then the hover before landing
    args = [[p.command_args[k] for k in ("roll", "pitch", "yaw", "gaz")] for p in fake.pcmd]
    assert args[0] == [30, -5, -40, 0] and args[-1] == [0, 0, 0, 0]  # clamped; hover
    from nser.data.runs import check_run

    meta = check_run(tmp_path / "runs" / "f")
    assert meta["olympe_version"] == olympe.__version__
    assert meta["drone_limits"]["max_tilt_deg"]["current"] == 20.0


# ---- a real connection attempt ----------------------------------------------------------------


def test_connecting_to_no_drone_fails_clearly_in_bounded_time():
    """A real olympe.Drone at 127.0.0.1 (nothing answers): the clear error after
    backend.connect_timeout_s, not after Olympe's own 45 s."""
    link = OlympeLink("127.0.0.1", retries=3, connect_timeout_s=2.0)
    t0 = time.monotonic()
    with pytest.raises(NserError) as e:
        link.connect()
    waited = time.monotonic() - t0
    link.close()
    assert waited < 6.0, waited
    msg = str(e.value)
    assert "127.0.0.1" in msg and "backend.connect_timeout_s=2" in msg and "3 tries" in msg
    assert "within 2." in msg and olympe.__version__ in msg


def test_stream_api_detection_matches_this_olympe():
    has_raw_cb = "raw_cb" in inspect.signature(Pdraw.play).parameters
    assert has_raw_cb == (MAJOR >= 8)
