"""The Olympe adapter: ``olympe.Drone`` behind the few methods the backend needs.

:class:`OlympeLink` is the only code in the project that imports Olympe (lazily, so ``nser`` and
the twin jobs never need it); :class:`DroneLink` is what any stand-in must offer (the tests fly
scripted drone doubles). The backend that flies over it is :mod:`nser.flight.olympe_backend`.
"""

from __future__ import annotations

import importlib
import inspect
import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import TimeoutError as FutureTimeoutError
from typing import Any, Protocol

import numpy as np

from nser.core.errors import ConfigError, NserError

log = logging.getLogger(__name__)

REAL_ADDRESS = "192.168.42.1"  # an Anafi's own Wi-Fi
SPHINX_ADDRESS = "10.202.0.1"  # the first Parrot Sphinx drone
SKYCTRL_ADDRESS = "192.168.53.1"  # a SkyController 3 on USB (the pilot flies, we record)

DRONE_ENV_COMMAND = (
    'python -m venv .venv-drone && .venv-drone/bin/pip install -e ".[drone]" '
    "&& .venv-drone/bin/pip install --force-reinstall --no-deps opencv-python-headless"
)
DRONE_ENV_HINT = (
    "backend=olympe needs Parrot Olympe (the `parrot-olympe` package), which is not installed in "
    "this environment. Olympe pins protobuf 3.19.4, which onnx, tensorboard and wandb cannot use, "
    f"so it goes into a separate environment: `{DRONE_ENV_COMMAND}`, then run "
    "`.venv-drone/bin/python -m nser.fly backend=olympe ...` (twin jobs, training, ONNX and "
    "wandb stay in the main environment; docs/real_drone.md)."
)


def require_olympe():
    """Import Olympe, or raise ConfigError saying how to install it (in its own environment)."""
    try:
        import olympe
    except ImportError as exc:
        raise ConfigError(DRONE_ENV_HINT) from exc
    return olympe


class DroneLink(Protocol):
    """What the backend needs from a drone (Olympe, or a scripted double in tests).

    ``piloting`` and ``hover`` return False when the command could not be sent (Olympe's
    ``drone.piloting`` does when its piloting interface is down); None counts as sent.
    """

    def connect(self) -> None: ...

    def start_video(self, on_frame: Callable[[np.ndarray, str], None]) -> None: ...

    def limits(self) -> dict[str, dict[str, float]]: ...

    def set_limit(self, key: str, value: float, timeout: float) -> bool: ...

    def takeoff(self, timeout: float) -> bool: ...

    def set_gimbal(self, pitch_deg: float, timeout: float) -> bool: ...

    def piloting(
        self, roll: int, pitch: int, yaw: int, gaz: int, duration: float
    ) -> bool | None: ...

    def hover(self) -> bool | None: ...

    def land(self, timeout: float) -> bool: ...

    def telemetry(self) -> dict[str, Any]: ...

    def close(self) -> None: ...


def _enum_name(v: Any) -> str:
    return str(getattr(v, "name", v))


# Olympe 8.x raises any shorter connection timeout to this (retries share it); 7.x waits 6 s a try
OLYMPE8_CONNECT_FLOOR_S = 45.0
GIMBAL_TOLERANCE_DEG = 1.0  # the gimbal counts as there within this of its target pitch
LIMIT_TOLERANCE = 0.05  # a MaxTilt / MaxRotationSpeed setting counts as applied within this
# the PCMD scale settings: our key → (command module, command, state module, state message)
LIMIT_MESSAGES = {
    "max_tilt_deg": ("PilotingSettings", "MaxTilt", "PilotingSettingsState", "MaxTiltChanged"),
    "max_rotation_speed_dps": (
        "SpeedSettings",
        "MaxRotationSpeed",
        "SpeedSettingsState",
        "MaxRotationSpeedChanged",
    ),
}
# telemetry: Olympe state message → {its argument: our column}
TELEMETRY_MESSAGES = {
    "ardrone3.PilotingState.SpeedChanged": {
        "speedX": "speed_x",
        "speedY": "speed_y",
        "speedZ": "speed_z",
    },
    "ardrone3.PilotingState.AttitudeChanged": {"roll": "roll", "pitch": "pitch", "yaw": "yaw_ned"},
    "ardrone3.PilotingState.AltitudeChanged": {"altitude": "altitude"},
    "common.CommonState.BatteryStateChanged": {"percent": "battery"},
}


def _message(path: str):
    """The Olympe message class at ``feature.Class.Message`` (``olympe.messages...``)."""
    mod, _, name = path.rpartition(".")
    return getattr(importlib.import_module(f"olympe.messages.{mod}"), name)


class OlympeLink:
    """``olympe.Drone`` behind the :class:`DroneLink` methods (the only code that needs Olympe).

    Works on Olympe 7.7.x and 8.x (``pyproject.toml`` pins ``>=7.7,<9``): the video API differs
    (8.x ``streaming.play(raw_cb=..., flush_raw_cb=...)``; 7.x ``set_callbacks`` then ``play``),
    detected from ``play``'s signature rather than from a version string.
    """

    def __init__(
        self,
        address: str,
        retries: int = 3,
        connect_timeout_s: float = OLYMPE8_CONNECT_FLOOR_S,
        video_timeout_s: float = 10.0,
    ) -> None:
        olympe = require_olympe()
        self.olympe, self.address, self.retries = olympe, str(address), int(retries)
        self.connect_timeout_s, self.video_timeout_s = (
            float(connect_timeout_s),
            float(video_timeout_s),
        )
        self.version = str(getattr(olympe, "__version__", "unknown"))
        try:
            olympe.log.update_config({"loggers": {"olympe": {"level": "WARNING"}}})
        except Exception:  # noqa: BLE001 - logging config differs across Olympe versions
            pass
        device = olympe.SkyController if self.address == SKYCTRL_ADDRESS else olympe.Drone
        self.drone = device(self.address)
        self._formats = {olympe.VDEF_I420: "I420", olympe.VDEF_NV12: "NV12"}
        self._on_frame: Callable[[np.ndarray, str], None] | None = None
        self._streaming = False
        self._warned_format = False

    @property
    def olympe8(self) -> bool:
        return self.version.split(".")[0].isdigit() and int(self.version.split(".")[0]) >= 8

    def connect(self) -> None:
        """Connect within ``connect_timeout_s``, or raise saying so.

        Olympe's own wait runs in a thread: 8.x never waits less than 45 s (its retries share
        that budget), so a shorter ``backend.connect_timeout_s`` gives up on its own clock and
        cancels Olympe's attempt (a disconnect while connecting ends it).
        """
        want = self.connect_timeout_s
        olympe_timeout = max(want, OLYMPE8_CONNECT_FLOOR_S) if self.olympe8 else want / self.retries
        out: dict[str, Any] = {}

        def attempt() -> None:
            try:
                out["ok"] = bool(self.drone.connect(timeout=olympe_timeout, retry=self.retries))
            except Exception as exc:  # noqa: BLE001 - reported below
                out["exc"] = exc

        t0 = time.monotonic()
        th = threading.Thread(target=attempt, name="nser-olympe-connect", daemon=True)
        th.start()
        th.join(want)
        waited = time.monotonic() - t0
        if out.get("ok"):
            return
        if th.is_alive():
            try:
                self.drone.disconnect()
            except Exception:  # noqa: BLE001 - the error below is what matters
                log.debug("cancelling the connection attempt failed", exc_info=True)
        why = f" ({type(out['exc']).__name__}: {out['exc']})" if "exc" in out else ""
        raise NserError(
            f"no drone answered at backend.address={self.address} within {waited:.1f} s "
            f"(backend.connect_timeout_s={want:g}, {self.retries} tries sharing it; Olympe "
            f"{self.version}){why}: join the drone's Wi-Fi ({REAL_ADDRESS}) or start Parrot Sphinx "
            f"({SPHINX_ADDRESS}), then retry."
        )

    def _raw_cb(self, yuv_frame) -> None:
        fmt = self._formats.get(yuv_frame.format())
        if fmt is None:
            if not self._warned_format:
                log.warning("video frames in an unhandled format %s: skipped", yuv_frame.format())
                self._warned_format = True
            return
        arr = yuv_frame.as_ndarray()
        if arr is not None and self._on_frame is not None:
            self._on_frame(np.array(arr, copy=True), fmt)  # the buffer is Olympe's: copy it

    @staticmethod
    def _flush_cb(*_: Any) -> bool:
        return True  # nothing queued on our side: the frames are copied in the callback

    def start_video(self, on_frame: Callable[[np.ndarray, str], None]) -> None:
        self._on_frame = on_frame
        streaming = self.drone.streaming
        if streaming is None:  # Olympe drops its Pdraw when the link drops
            raise NserError(
                f"the drone at {self.address} has no video interface (the link dropped after "
                "connecting?); check the Wi-Fi and retry."
            )
        cbs = {"raw_cb": self._raw_cb, "flush_raw_cb": self._flush_cb}
        timeout = self.video_timeout_s
        try:
            if "raw_cb" in inspect.signature(streaming.play).parameters:  # Olympe 8.x
                ok = streaming.play(timeout=timeout, **cbs)
            else:  # Olympe 7.x: callbacks first (`start` is an alias of `play`)
                streaming.set_callbacks(**cbs)
                ok = streaming.play(timeout=timeout)
        except (TimeoutError, FutureTimeoutError):
            raise NserError(
                f"the video stream of the drone at {self.address} did not open within "
                f"{timeout:g} s (backend.video_timeout_s): is another program (FreeFlight, a "
                "second nser) streaming from it? Close it and retry."
            ) from None
        if ok is False:
            raise NserError(f"the drone at {self.address} refused to start its video stream.")
        self._streaming = True

    def limits(self) -> dict[str, dict[str, float]]:
        """The PCMD scale settings the drone reports: ``{key: {current, min, max}}``."""
        out: dict[str, dict[str, float]] = {}
        for key, (_, _, state_mod, state) in LIMIT_MESSAGES.items():
            try:
                st = self.drone.get_state(_message(f"ardrone3.{state_mod}.{state}"))
            except Exception:  # noqa: BLE001 - not received (yet)
                continue
            out[key] = {k: float(st[k]) for k in ("current", "min", "max")}
        return out

    def set_limit(self, key: str, value: float, timeout: float) -> bool:
        """Set MaxTilt / MaxRotationSpeed and wait until the drone reports the new value."""
        cmd_mod, cmd, state_mod, state = LIMIT_MESSAGES[key]
        v = float(value)
        ev = self.drone(
            _message(f"ardrone3.{cmd_mod}.{cmd}")(current=v, _no_expect=True)
            >> _message(f"ardrone3.{state_mod}.{state}")(
                current=v, _float_tol=(1e-7, LIMIT_TOLERANCE), _timeout=timeout
            )
        ).wait()
        return bool(ev.success())

    def takeoff(self, timeout: float) -> bool:
        from olympe.messages.ardrone3.Piloting import TakeOff
        from olympe.messages.ardrone3.PilotingState import FlyingStateChanged

        ev = self.drone(
            TakeOff(_no_expect=True)
            & FlyingStateChanged(state="hovering", _timeout=timeout, _policy="check_wait")
        ).wait()
        return bool(ev.success())

    def set_gimbal(self, pitch_deg: float, timeout: float) -> bool:
        """Tilt the camera and wait for the gimbal's reported attitude to reach the target.

        ``set_target(...).success()`` alone only means "sent": the angle is confirmed by the
        gimbal attitude (absolute pitch within ``GIMBAL_TOLERANCE_DEG``).
        """
        from olympe.messages import gimbal

        target = -abs(float(pitch_deg))  # Olympe: negative pitch looks down
        ev = self.drone(
            gimbal.set_target(
                gimbal_id=0,
                control_mode="position",
                yaw_frame_of_reference="none",
                yaw=0.0,
                pitch_frame_of_reference="absolute",
                pitch=target,
                roll_frame_of_reference="none",
                roll=0.0,
                _timeout=timeout,
            )
            >> gimbal.attitude(
                gimbal_id=0,
                pitch_absolute=target,
                _policy="wait",
                _float_tol=(1e-7, GIMBAL_TOLERANCE_DEG),
                _timeout=timeout,
            )
        ).wait()
        return bool(ev.success())

    def piloting(self, roll: int, pitch: int, yaw: int, gaz: int, duration: float) -> bool:
        # non-blocking: Olympe re-sends the PCMD every 25 ms and hovers once `duration` is over;
        # False when its piloting interface could not be started (link down)
        ok = self.drone.piloting(int(roll), int(pitch), int(yaw), int(gaz), float(duration))
        return ok is not False

    def hover(self) -> bool:
        return self.drone.piloting(0, 0, 0, 0, 0.0) is not False

    def land(self, timeout: float) -> bool:
        from olympe.messages.ardrone3.Piloting import Landing
        from olympe.messages.ardrone3.PilotingState import FlyingStateChanged

        ev = self.drone(Landing() >> FlyingStateChanged(state="landed", _timeout=timeout)).wait()
        return bool(ev.success())

    def telemetry(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for path, fields in TELEMETRY_MESSAGES.items():
            try:
                st = self.drone.get_state(_message(path))
            except Exception:  # noqa: BLE001 - not received yet
                continue
            out.update({ours: float(st[theirs]) for theirs, ours in fields.items()})
        try:
            fs = _message("ardrone3.PilotingState.FlyingStateChanged")
            out["flying_state"] = _enum_name(self.drone.get_state(fs)["state"])
        except Exception:  # noqa: BLE001 - not received yet
            pass
        return out

    def _stop_video(self) -> None:
        streaming = self.drone.streaming
        if streaming is None:  # the link dropped: Olympe already let go of its Pdraw
            log.info("video stream already gone (the link dropped)")
            return
        streaming.stop()

    def close(self) -> None:
        """Stop the video, the piloting interface and the connection; each step is tried even
        when an earlier one fails (after a link drop, ``drone.streaming`` is None)."""
        steps: list[tuple[str, Callable[[], Any]]] = []
        if self._streaming:
            steps.append(("stop the video stream", self._stop_video))
        steps += [
            ("stop the piloting interface", self.drone.stop_piloting),
            ("disconnect", self.drone.disconnect),
            ("release Olympe's threads", self.drone.destroy),  # else they outlive the job
        ]
        for what, step in steps:
            try:
                step()
            except Exception as exc:  # noqa: BLE001 - the next step must still run
                log.warning("could not %s (%s: %s); going on", what, type(exc).__name__, exc)
        self._streaming = False
