"""The real Parrot Anafi / Parrot Sphinx backend, through Olympe, on the wall clock.

Layers (only the first one imports Olympe, lazily, so nser and twin jobs never need it):

- :class:`~nser.flight.olympe_link.OlympeLink` (in :mod:`nser.flight.olympe_link`) — the thin
  adapter over ``olympe.Drone``: connect, video callbacks (YUV frames), PCMD scale settings,
  take-off, gimbal, piloting (PCMD), landing, telemetry. Any object with the same methods
  (:class:`DroneLink`) can stand in for it: the tests fly a scripted drone double.
- pure helpers — :func:`yuv_to_bgr` (I420/NV12 → BGR at the camera size) and
  :func:`pcmd_to_piloting` (PCMD percentages → ``drone.piloting`` arguments, clamped).
- :class:`OlympeBackend` — the :class:`nser.flight.backends.Backend` of the flight loop: it keeps
  the newest frame, paces the loop on the wall clock, runs every command and event through the
  safety supervisor (:mod:`nser.flight.safety`) and optionally records the flight as a run
  folder in the shared format (:mod:`nser.data.runs`), ready for ``python -m nser.label``.

Olympe pins protobuf 3.19.4 (onnx, tensorboard and wandb need newer), so it lives in its own
environment (:data:`DRONE_ENV_COMMAND`; docs/real_drone.md).
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from nser.core.errors import ConfigError, NserError
from nser.flight.olympe_link import (
    DRONE_ENV_COMMAND,
    DRONE_ENV_HINT,
    LIMIT_TOLERANCE,
    OLYMPE8_CONNECT_FLOOR_S,
    REAL_ADDRESS,
    SKYCTRL_ADDRESS,
    SPHINX_ADDRESS,
    DroneLink,
    OlympeLink,
    require_olympe,
)
from nser.flight.safety import ENDED, Safety, SafetyConfig, SafetyStop, Watchdog, clamp_pcmd
from nser.geometry.calibration import camera_intrinsics
from nser.geometry.camera import Intrinsics
from nser.perception.base import Observation

log = logging.getLogger(__name__)

__all__ = [  # the public module of the real-drone path (the link's names re-exported)
    "DRONE_ENV_COMMAND",
    "DRONE_ENV_HINT",
    "REAL_ADDRESS",
    "SKYCTRL_ADDRESS",
    "SPHINX_ADDRESS",
    "DroneLink",
    "FrameSlot",
    "Odometry",
    "OlympeBackend",
    "OlympeConfig",
    "OlympeLink",
    "RunRecorder",
    "pcmd_to_piloting",
    "require_olympe",
    "yuv_to_bgr",
]

YUV_TO_BGR = {"I420": cv2.COLOR_YUV2BGR_I420, "NV12": cv2.COLOR_YUV2BGR_NV12}

# ---- pure helpers ----------------------------------------------------------------------------


def yuv_to_bgr(yuv: np.ndarray, fmt: str, width: int = 640, height: int = 360) -> np.ndarray:
    """BGR (height, width, 3) of a packed YUV 4:2:0 frame ((3h/2, w) bytes, as Olympe gives it)."""
    code = YUV_TO_BGR.get(str(fmt).upper())
    if code is None:
        raise ValueError(
            f"YUV format {fmt!r} is not handled; the Olympe backend converts {sorted(YUV_TO_BGR)}."
        )
    a = np.ascontiguousarray(yuv, dtype=np.uint8)
    if a.ndim != 2 or a.shape[0] % 3 or (a.shape[0] * 2 // 3) % 2 or a.shape[1] % 2:
        raise ValueError(
            f"a {fmt} frame must be a 2-D array of shape (3*h/2, w) with even h and w, got {a.shape}."
        )
    bgr = cv2.cvtColor(a, code)
    if bgr.shape[:2] != (height, width):
        bgr = cv2.resize(bgr, (width, height), interpolation=cv2.INTER_AREA)
    return bgr


def pcmd_to_piloting(
    pcmd: Any, bounds: tuple[int, int, int] = (100, 100, 100)
) -> tuple[int, int, int, int]:
    """``drone.piloting(roll, pitch, yaw, gaz, ...)`` arguments of a PCMD [roll, pitch, yaw].

    Our PCMD already follows the ARSDK convention (roll + = right, pitch + = forward, yaw + =
    clockwise seen from above; :mod:`nser.ibvs.commands`), so the mapping is the
    identity, clamped to ``bounds``; gaz is always 0 (altitude held).
    """
    r, p, y = (int(v) for v in clamp_pcmd(pcmd, bounds))
    return r, p, y, 0


# ---- frames, odometry, recording -------------------------------------------------------------


class FrameSlot:
    """The newest video frame (written by the stream thread, read by the loop); older ones drop."""

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self.seq = 0
        self.frame: tuple[int, float, np.ndarray, str] | None = None
        self.last_t: float | None = None

    def put(self, yuv: np.ndarray, fmt: str, t: float) -> None:
        with self._cv:
            self.seq += 1
            self.frame = (self.seq, t, yuv, fmt)
            self.last_t = t
            self._cv.notify_all()

    def newer(self, seq: int) -> tuple[int, float, np.ndarray, str] | None:
        with self._cv:
            f = self.frame
            return f if f is not None and f[0] > seq else None

    def wait(self, seq: int, timeout: float) -> None:
        with self._cv:
            if self.frame is None or self.frame[0] <= seq:
                self._cv.wait(timeout)


class Odometry:
    """Dead-reckoned pose from the drone's NED speeds (x north, y west, z up; relative to start).

    A real drone has no pose relative to the car: this gives the loop's x, y, yaw and the flown
    distance (paper Table 3) from telemetry; z is the reported altitude.
    """

    def __init__(self) -> None:
        self.x = self.y = self.distance = 0.0
        self.z = self.yaw = math.nan
        self._t: float | None = None

    def update(self, tel: Mapping[str, Any], t: float) -> None:
        vx, vy = float(tel.get("speed_x", 0.0)), -float(tel.get("speed_y", 0.0))
        if self._t is not None and t > self._t:
            dt = t - self._t
            self.x += vx * dt
            self.y += vy * dt
            self.distance += math.hypot(vx, vy) * dt
        self._t = t
        self.z = float(tel.get("altitude", math.nan))
        self.yaw = -float(tel["yaw_ned"]) if "yaw_ned" in tel else math.nan  # CCW, z up

    def state(self) -> dict[str, float]:
        return {"x": self.x, "y": self.y, "z": self.z, "yaw": self.yaw, "distance": self.distance}


TELEMETRY_COLS = (
    "speed_x",
    "speed_y",
    "speed_z",
    "roll",
    "pitch",
    "yaw_ned",
    "altitude",
    "battery",
)


class RunRecorder:
    """One real flight as a run folder (frames, telemetry, commands) in the shared run format.

    Written under a temporary name in ``<root>/runs`` and renamed when the flight ends, whatever
    ended it (an interrupted flight's frames are still good data); an empty run leaves nothing.
    """

    def __init__(
        self, root: Path, name: str, image_format: str = "jpg", jpeg_quality: int = 95
    ) -> None:
        from nser.data.runs import RunWriter

        self.final = Path(root) / "runs" / name
        self.final.parent.mkdir(parents=True, exist_ok=True)
        if self.final.exists():
            raise ConfigError(
                f"backend.record: the run folder {self.final} already exists; choose another backend.record.name."
            )
        self.tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{name}-", dir=self.final.parent))
        self.writer = RunWriter(self.tmp, image_format, jpeg_quality, ground_truth=False)
        self.name = name
        self.done = False

    def add(self, rgb: np.ndarray, row: Mapping[str, Any]) -> None:
        self.writer.add(rgb, None, row)

    def finish(self, meta: Mapping[str, Any]) -> Path | None:
        if self.done:
            return self.final if self.final.exists() else None
        self.done = True
        if not self.writer.rows:
            shutil.rmtree(self.tmp, ignore_errors=True)
            log.warning("recording %s: no frame was recorded, nothing written", self.name)
            return None
        self.writer.finish({"name": self.name, **meta})
        os.replace(self.tmp, self.final)
        log.info("recorded %d frames → %s", len(self.writer.rows), self.final)
        return self.final


# ---- the backend -----------------------------------------------------------------------------


@dataclass(frozen=True)
class OlympeConfig:
    address: str = REAL_ADDRESS
    dry_run: bool = False
    record_only: bool = False
    confirm: bool = True
    connect_retries: int = 3
    connect_timeout_s: float = OLYMPE8_CONNECT_FLOOR_S
    video_timeout_s: float = 10.0
    max_tilt_deg: float | None = None  # None: keep the drone's setting (read and recorded)
    max_rotation_speed_dps: float | None = None
    settings_timeout_s: float = 5.0
    visibility_every_s: float = 0.25  # the lost-target watch of a controller without perception
    land_timeout_s: float = 15.0
    gimbal_timeout_s: float = 5.0
    gimbal_settle_s: float = 2.0
    first_frame_timeout_s: float = 10.0
    record: bool = False
    record_root: str = "data/real"
    record_name: str | None = None
    image_format: str = "jpg"
    jpeg_quality: int = 95

    @classmethod
    def from_cfg(cls, b: Mapping[str, Any]) -> OlympeConfig:
        """From ``backend`` (conf/backend/olympe.yaml); a bad value names its key."""
        rec = dict(b.get("record") or {})

        def num(key: str, value: Any, lo: float = 0.0) -> float:
            try:
                v = float(value)
            except (TypeError, ValueError):
                v = math.nan
            if not (math.isfinite(v) and v >= lo):
                raise ConfigError(f"backend.{key}={value!r} must be a finite number >= {lo}.")
            return v

        fmt = str(rec.get("image_format", "jpg"))
        if fmt not in ("jpg", "png"):
            raise ConfigError(f"backend.record.image_format={fmt!r} must be jpg or png.")
        address = b.get("address")
        if not address or not isinstance(address, str):
            raise ConfigError(
                f"backend.address={address!r} must be the drone's IP address ({REAL_ADDRESS} for a real Anafi, {SPHINX_ADDRESS} for Parrot Sphinx)."
            )
        record_only = bool(b.get("record_only", False))

        def opt(key: str) -> float | None:
            v = b.get(key)
            return None if v is None else num(key, v, 1e-9)

        return cls(
            address=address,
            dry_run=bool(b.get("dry_run", False)) or record_only,
            record_only=record_only,
            confirm=bool(b.get("confirm", True)),
            connect_retries=int(num("connect_retries", b.get("connect_retries", 3), 1)),
            connect_timeout_s=num(
                "connect_timeout_s", b.get("connect_timeout_s", OLYMPE8_CONNECT_FLOOR_S), 0.1
            ),
            video_timeout_s=num("video_timeout_s", b.get("video_timeout_s", 10.0), 0.1),
            max_tilt_deg=opt("max_tilt_deg"),
            max_rotation_speed_dps=opt("max_rotation_speed_dps"),
            settings_timeout_s=num("settings_timeout_s", b.get("settings_timeout_s", 5.0), 0.1),
            visibility_every_s=num("visibility_every_s", b.get("visibility_every_s", 0.25)),
            land_timeout_s=num("land_timeout_s", b.get("land_timeout_s", 15.0)),
            gimbal_timeout_s=num("gimbal_timeout_s", b.get("gimbal_timeout_s", 5.0)),
            gimbal_settle_s=num("gimbal_settle_s", b.get("gimbal_settle_s", 2.0)),
            first_frame_timeout_s=num(
                "first_frame_timeout_s", b.get("first_frame_timeout_s", 10.0)
            ),
            record=bool(rec.get("enabled", False)) or record_only,
            record_root=str(rec.get("root", "data/real")),
            record_name=rec.get("name") or None,
            image_format=fmt,
            jpeg_quality=int(num("record.jpeg_quality", rec.get("jpeg_quality", 95), 1)),
        )


class OlympeBackend:
    """A real Anafi (or a Sphinx drone) under the flight loop, on the wall clock.

    ``now`` and ``sleep`` default to the monotonic wall clock (tests pass a virtual clock);
    ``ask`` prompts the operator before take-off (``input`` on a terminal). The link's frame
    callback runs on Olympe's video thread: it only stores the newest frame.
    """

    clock = "wall"  # the Backend protocol's attribute: real flights run on the wall clock

    def __init__(
        self,
        link: DroneLink,
        intr: Intrinsics,
        cfg: OlympeConfig,
        safety: SafetyConfig,
        *,
        altitude: float = 1.1,
        now: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] | None = None,
        ask: Callable[[str], str] | None = None,
        info: Mapping[str, Any] | None = None,
        visibility: Callable[[Observation], Any] | None = None,
    ) -> None:
        self.link, self.intr, self.cfg, self.safety_cfg = link, intr, cfg, safety
        self.altitude = float(altitude)
        self.now = now
        self._sleep = sleep  # None: real time (waits wake up on a new frame)
        self.ask = ask
        self.info = dict(info or {})
        self.slot = FrameSlot()
        self.safety = Safety(safety)
        self.odo = Odometry()
        self.recorder: RunRecorder | None = None
        self.connected = False
        self.flight_open = False
        self.poll_s = 0.01
        self.t0 = 0.0
        self.pose = ""
        self.seed = 0
        self.gimbal_deg = 45.0
        self.tel: dict[str, Any] = {}
        self._seq = 0
        self._last_obs = None  # clock time of the last processed frame
        self._sent = np.zeros(3, dtype=np.int64)
        self.frames = 0
        self.overruns = 0
        self.sent_count = 0
        self.piloting_failures = 0  # piloting commands Olympe refused (drone.piloting → False)
        self._failed_in_a_row = 0
        self.limits: dict[str, dict[str, float]] = {}
        self.last_recording: Path | None = None
        self.dynamics: dict[str, Any] = {}  # the Backend protocol's: a real drone draws none
        # the lost-target watch of a controller without its own perception (the student): the
        # target's visibility is checked every ``visibility_every_s`` on the streamed frame
        self.visibility = visibility
        self._vis_t: float | None = None
        self._vis_found = True
        self.visibility_checks = 0
        # one landing at a time: the loop's thread and the watchdog's may both try
        self._lock = threading.RLock()
        self.watchdog: Watchdog | None = None

    # ---- construction from the job config ----------------------------------------------------
    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], link: DroneLink | None = None, **kw: Any):
        """``cfg`` is the whole job config (plain dict). Without ``link``, Olympe is required."""
        b = cfg["backend"]
        oc = OlympeConfig.from_cfg(b)
        sc = SafetyConfig.from_cfg(
            b.get("safety") or {}, dry_run=oc.dry_run, watch_target=not oc.record_only
        )
        if link is None:
            require_olympe()  # the install hint comes before any other complaint
        ctrl = str(cfg.get("controller", {}).get("name", "teacher"))
        perception = dict(cfg.get("perception") or {"name": "oracle"})
        if ctrl == "teacher" and str(perception.get("name")) == "oracle":
            raise ConfigError(
                "perception=oracle reads the twin's ground truth, which a real drone does not have; "
                "with backend=olympe use perception=learned (perception.yolo_weights=... "
                "perception.splitter_checkpoint=...) or controller=student ckpt=...."
            )
        workers = int(cfg.get("eval", {}).get("workers", 1) or 1)
        if workers > 1:
            raise ConfigError(
                f"eval.workers={workers}: backend=olympe flies one drone, so evaluate with eval.workers=1."
            )
        cam = cfg["camera"]
        intr = camera_intrinsics(cam)  # the HFOV pinhole, or camera.calibration with its lens
        if ctrl != "teacher" and not oc.record_only and oc.visibility_every_s > 0:
            if str(perception.get("name")) == "oracle":
                raise ConfigError(
                    f"controller={ctrl} has no perception of its own, so off the twin the "
                    "lost-target rule needs a target-visibility check on the live frames (YOLO): "
                    "pass perception=learned perception.yolo_weights=... "
                    f"(run every backend.visibility_every_s={oc.visibility_every_s:g} s), or set "
                    "backend.visibility_every_s=0 to fly without the lost-target rule."
                )
            if "visibility" not in kw:
                from nser.flight.student_controller import TargetVisibility

                kw["visibility"] = TargetVisibility.from_config(perception, intr)
        elif ctrl != "teacher" and not oc.record_only:
            log.warning(
                "backend.visibility_every_s=0: controller=%s flies without the lost-target rule",
                ctrl,
            )
        info = {
            "controller": ctrl,
            "perception": str(perception.get("name")),
            # what 100 % yaw means in the twin the controllers were built and trained in
            "twin_max_yaw_rate_deg": float(cfg.get("drone", {}).get("max_yaw_rate_deg", 60.0)),
        }
        altitude = float(cfg.get("drone", {}).get("altitude", 1.1))
        if link is None:  # Olympe is needed from here on (the install hint if it is missing)
            link = OlympeLink(
                oc.address, oc.connect_retries, oc.connect_timeout_s, oc.video_timeout_s
            )
        return cls(link, intr, oc, sc, altitude=altitude, info=info, **kw)

    # ---- timing ------------------------------------------------------------------------------
    def _wait(self, seconds: float) -> None:
        if self._sleep is not None:
            self._sleep(seconds)
        else:
            self.slot.wait(self._seq, seconds)

    def _pause(self, seconds: float) -> None:
        if seconds <= 0:
            return
        (self._sleep or time.sleep)(seconds)

    def _on_frame(self, yuv: np.ndarray, fmt: str) -> None:
        self.slot.put(yuv, fmt, self.now())

    def _poll(self) -> float:
        """Feed the supervisor the stream heartbeat and the clock; raise if it ended the flight."""
        t = self.now()
        if self.watchdog is not None:
            self.watchdog.beat()
        if self.slot.last_t is not None:
            self.safety.frame(self.slot.last_t)
        self.safety.tick(t)
        self.safety.check()
        return t

    # ---- Backend protocol --------------------------------------------------------------------
    def start(self, pose: str, seed: int, gimbal_deg: float) -> None:
        """Connect, stream, (confirm,) take off, tilt the gimbal; tracking starts on return."""
        if pose == "goal":
            raise ConfigError(
                "backend=olympe cannot fly to the goal pose to capture goal features; give "
                "goal.file=GOAL.json (or let the job capture them in the twin)."
            )
        self.pose, self.seed, self.gimbal_deg = str(pose), int(seed), float(gimbal_deg)
        self.safety = Safety(self.safety_cfg)
        self.odo = Odometry()
        self._sent[:] = 0
        self.frames = self.overruns = self.sent_count = 0
        self.piloting_failures = self._failed_in_a_row = self.visibility_checks = 0
        self._vis_t, self._vis_found = None, True
        if self.visibility is not None:
            self.visibility.reset()
        self.flight_open = True
        try:
            if not self.connected:
                self.connected = True  # from the first try on, close() must disconnect
                self.link.connect()
                self._apply_limits()
                self.link.start_video(self._on_frame)
            self._first_frame()
            if self.cfg.confirm and not self.cfg.dry_run:
                self._confirm()
            t = self.now()
            self.safety.start(t)
            if not self.cfg.dry_run:
                log.info("taking off")
                ok = self.link.takeoff(self.safety_cfg.takeoff_timeout_s)
                t = self._poll()
                if not ok:
                    self.safety.trigger("takeoff_timeout", t, "take-off not confirmed (hovering)")
                    self.safety.check()
                self.safety.airborne(t)
            if not self.link.set_gimbal(self.gimbal_deg, self.cfg.gimbal_timeout_s):
                # the goal features assume this tilt: servoing on another view flies wrong
                self.safety.trigger(
                    "gimbal",
                    self.now(),
                    f"the gimbal did not report −{self.gimbal_deg:g}° within "
                    f"backend.gimbal_timeout_s={self.cfg.gimbal_timeout_s:g} s",
                )
                self.safety.check()
            self._pause(self.cfg.gimbal_settle_s)
            self.t0 = self._poll()
            self.tel = self._telemetry(self.t0)
            if self.cfg.record:
                self.recorder = RunRecorder(
                    Path(self.cfg.record_root),
                    self._record_name(),
                    self.cfg.image_format,
                    self.cfg.jpeg_quality,
                )
            self._last_obs = None
            self.watchdog = Watchdog(
                self.safety_cfg.watchdog_s, self.safety_cfg.watchdog_first_s, self._watchdog_fired
            )
            self.watchdog.start()
            log.info(
                "tracking from %s (%s)",
                self.pose,
                "dry run: no piloting" if self.cfg.dry_run else "piloting",
            )
        except BaseException as exc:  # whatever failed after connecting: land, then re-raise
            if isinstance(exc, KeyboardInterrupt | SystemExit):
                self.safety.interrupt(self.now())
            elif isinstance(exc, SafetyStop):
                pass
            else:
                self.safety.error(f"{type(exc).__name__}: {exc}", self.now())
            self.land()
            raise

    def _apply_limits(self) -> None:
        """Read the PCMD scale (MaxTilt, MaxRotationSpeed), set the configured ones, record them.

        100 % roll/pitch is the drone's max tilt and 100 % yaw its max rotation speed, so a
        PCMD means what the twin assumes only with the same settings (docs/real_drone.md).
        """
        self.limits = {k: dict(v) for k, v in self.link.limits().items()}
        for key in ("max_tilt_deg", "max_rotation_speed_dps"):
            want = getattr(self.cfg, key)
            have = self.limits.get(key)
            if want is None:
                if have is None:
                    log.warning("the drone did not report its %s setting", key)
                continue
            if self.cfg.dry_run:  # and record-only: the drone is not ours to reconfigure
                log.warning("backend.%s=%g is not applied in a dry run or record-only", key, want)
                continue
            if have is not None and not have["min"] <= want <= have["max"]:
                raise ConfigError(
                    f"backend.{key}={want:g} is outside the range the drone accepts "
                    f"[{have['min']:g}, {have['max']:g}]; choose a value inside it (or null to keep "
                    f"the drone's {have['current']:g})."
                )
            if not self.link.set_limit(key, want, self.cfg.settings_timeout_s):
                raise NserError(
                    f"the drone did not confirm backend.{key}={want:g} within "
                    f"backend.settings_timeout_s={self.cfg.settings_timeout_s:g} s."
                )
            self.limits = {k: dict(v) for k, v in self.link.limits().items()}
            got = self.limits.get(key, {}).get("current", want)
            if abs(got - want) > LIMIT_TOLERANCE:
                raise NserError(
                    f"backend.{key}={want:g} was not applied: the drone reports {got:g}."
                )
        log.info("PCMD scale: %s", {k: v.get("current") for k, v in self.limits.items()})
        twin = self.info.get("twin_max_yaw_rate_deg")
        rot = self.limits.get("max_rotation_speed_dps", {}).get("current")
        if twin is not None and rot is not None and abs(rot - twin) > LIMIT_TOLERANCE:
            log.warning(
                "the drone's max rotation speed is %g °/s, but the twin's commands assume %g °/s "
                "at 100 %% yaw: yaw commands will turn %.2f× as fast as in the twin "
                "(backend.max_rotation_speed_dps=%g makes them match)",
                rot,
                twin,
                rot / twin,
                twin,
            )

    def _watchdog_fired(self, waited: float) -> None:
        """From the watchdog's thread: the loop is stuck in a call; land without it."""
        with self._lock:
            if not self.flight_open or self.safety.state in ENDED:
                return
            log.error(
                "watchdog: no progress for %.1f s (a perception or control call hung): landing",
                waited,
            )
            self.safety.trigger(
                "watchdog",
                self.now(),
                f"the flight loop made no progress for {waited:.1f} s (a perception or control "
                f"call took longer than backend.safety.watchdog_s={self.safety_cfg.watchdog_s:g} s)",
            )
            self._land_now()

    def _first_frame(self) -> None:
        t_end = self.now() + self.cfg.first_frame_timeout_s
        while self.slot.newer(0) is None:
            if self.now() >= t_end:
                raise NserError(
                    f"no video frame from the drone at {self.cfg.address} within "
                    f"backend.first_frame_timeout_s={self.cfg.first_frame_timeout_s} s."
                )
            self._wait(self.poll_s)

    def _confirm(self) -> None:
        ask = self.ask
        if ask is None:
            if not sys.stdin or not sys.stdin.isatty():
                raise ConfigError(
                    "backend.confirm=true asks for Enter before each take-off, but there is no "
                    "terminal; set backend.confirm=false to take off without asking."
                )
            ask = input
        ask(f"Place the drone at start pose '{self.pose}', facing the car; Enter to take off: ")

    def _record_name(self) -> str:
        if self.cfg.record_name:
            return str(self.cfg.record_name)
        return f"real_{datetime.now().strftime('%Y%m%d_%H%M%S')}_{self.pose}"

    def _telemetry(self, t: float) -> dict[str, Any]:
        try:
            tel = dict(self.link.telemetry())
        except Exception:  # noqa: BLE001 - telemetry is best effort, the video is what flies
            log.debug("telemetry failed", exc_info=True)
            tel = {}
        self.odo.update(tel, t)
        self.safety.flying_state(tel.get("flying_state"), t)
        return tel

    def observe(self, rgb: bool = True) -> Observation:
        """The newest frame not yet processed (waits for one; a stall ends the flight)."""
        while True:
            t = self._poll()
            f = self.slot.newer(self._seq)
            if f is not None:
                break
            self._wait(self.poll_s)
        seq, t_frame, yuv, fmt = f
        self._seq = seq
        bgr = yuv_to_bgr(yuv, fmt, self.intr.width, self.intr.height)
        self.tel = self._telemetry(t)
        self.safety.check()
        self._last_obs = t
        self.frames += 1
        return Observation(
            t=t_frame - self.t0,
            rgb=cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB),
            pose=self.state(),
            extra={"telemetry": dict(self.tel), "frame_seq": seq},
        )

    def send(self, pcmd: np.ndarray, duration: float) -> None:
        """Pilot with the clamped command (zeros while the target is lost; never in a dry run)."""
        if self.watchdog is not None:
            self.watchdog.beat()
        with self._lock:  # never a PCMD after (or during) a landing of the watchdog's
            cmd = self.safety.command(pcmd)
            if cmd is None:
                self._sent[:] = 0
                return
            roll, pitch, yaw, gaz = pcmd_to_piloting(cmd, self.safety_cfg.bounds)
            ok = self.link.piloting(roll, pitch, yaw, gaz, float(duration))
            if ok is False:  # Olympe could not (re)start its piloting interface: link down?
                self._sent[:] = 0
                self.piloting_failures += 1
                self._failed_in_a_row += 1
                n = self._failed_in_a_row
                log.warning("piloting command refused by Olympe (%d in a row)", n)
                if n >= self.safety_cfg.max_piloting_failures:
                    self.safety.trigger(
                        "piloting_failed",
                        self.now(),
                        f"{n} piloting commands in a row refused (drone.piloting returned False: "
                        "the link or the piloting interface is down)",
                    )
                    self.safety.check()
                return
            self._failed_in_a_row = 0
            self._sent[:] = (roll, pitch, yaw)
            self.sent_count += 1

    def report(self, obs: Observation, decision: Any, row: Mapping[str, Any], found: bool) -> None:
        """Called by the loop for every processed frame: target watch and recording."""
        t = self.now()
        found = bool(found) and self._visible(obs, t)
        if self.recorder is not None and obs.rgb is not None:
            self.recorder.add(obs.rgb, {**self._record_row(obs, row), "target_visible": found})
        if self.watchdog is not None:
            self.watchdog.settle()
        self.safety.target(found, t)
        self.safety.check()

    def _visible(self, obs: Observation, t: float) -> bool:
        """The visibility watch (controllers without perception): the perception's answer,
        refreshed every ``visibility_every_s`` (held between checks)."""
        if self.visibility is None or obs.rgb is None:
            return True
        if self._vis_t is None or t - self._vis_t >= self.cfg.visibility_every_s:
            seen = self.visibility(obs)  # a bool, or a PerceptionResult (any perception)
            self._vis_found = bool(seen if isinstance(seen, bool | np.bool_) else seen.found)
            self._vis_t = t
            self.visibility_checks += 1
        return self._vis_found

    def _record_row(self, obs: Observation, row: Mapping[str, Any]) -> dict[str, Any]:
        keep = ("t", "x", "y", "z", "yaw", "distance", "cmd_roll", "cmd_pitch", "cmd_yaw", "valid")
        r: dict[str, Any] = {k: row[k] for k in keep if k in row}
        r["error_px"] = row.get("ctrl_error_px", math.nan)
        r.update({k: v for k, v in row.items() if k.startswith(("kp_", "goal_"))})
        r.update(
            {f"sent_{a}": int(v) for a, v in zip(("roll", "pitch", "yaw"), self._sent, strict=True)}
        )
        r["safety_state"] = self.safety.state.value
        tel = obs.extra.get("telemetry", {})
        r.update({k: float(tel.get(k, math.nan)) for k in TELEMETRY_COLS})
        r["flying_state"] = str(tel.get("flying_state", ""))
        return r

    def advance(self, dt: float) -> None:
        """Sleep until the next processed frame is due (``dt`` after the last one was taken)."""
        if self._last_obs is None:
            return
        remaining = self._last_obs + float(dt) - self.now()
        if remaining > 0:
            self._pause(remaining)
        else:
            self.overruns += 1  # processing was slower than the frame period: no sleep
        self._poll()

    def land(self, status: str | None = None) -> None:
        """End the flight: hover, land (unless a dry run), finish the recording. Idempotent.

        The landing cannot be skipped: a failing hover does not stop the Landing command, and a
        second Ctrl-C or SIGTERM during the landing is held until the landing is done, then
        raised again.
        """
        if self.watchdog is not None:
            self.watchdog.stop()
        with self._lock:
            if not self.flight_open:
                return
            self.safety.finish(status or "aborted", self.now())
            pending = self._land_now()
            self.flight_open = False
            if self.recorder is not None:
                self.last_recording = self.recorder.finish(self._meta())
                self.recorder = None
        if pending is not None:
            raise pending

    def _land_now(self) -> BaseException | None:
        """Hover, then Landing (tried up to 3 times), if anything is flying; returns the
        interruption (Ctrl-C, SIGTERM's SystemExit) that arrived meanwhile, if any.

        Signals are held for the whole sequence (:func:`held_interrupts`): Python raises a
        signal's exception at whatever bytecode comes next, so a Ctrl-C caught only around the
        link calls could still escape between a confirmed Landing and ``safety.landed``, leaving
        the state and the recording unfinished.
        """
        with held_interrupts() as held:
            pending = self._land_sequence()
        return pending or held.exception()

    def _land_sequence(self) -> BaseException | None:
        if not self.safety.must_land:
            self.safety.landed(True, self.now())
            return None
        pending: BaseException | None = None
        try:
            if self.link.hover() is False:
                log.warning("hover command refused; landing anyway")
        except (KeyboardInterrupt, SystemExit) as exc:
            pending = exc
            log.warning("interrupted while hovering: landing anyway")
        except Exception:  # noqa: BLE001 - a failed hover must not skip the landing
            log.exception("hover command failed; landing anyway")
        log.warning("landing (%s)", self.safety.reason)
        ok = False
        for attempt in (1, 2, 3):
            try:
                ok = bool(self.link.land(self.cfg.land_timeout_s))
                if ok:
                    break
                log.error(
                    "landing not confirmed within %g s (try %d)", self.cfg.land_timeout_s, attempt
                )
            except (KeyboardInterrupt, SystemExit) as exc:
                pending = pending or exc
                log.warning("interrupted while landing: landing anyway (try %d)", attempt)
            except Exception:  # noqa: BLE001 - try again, then report ABORTED
                log.exception("landing command failed (try %d)", attempt)
        self.safety.landed(ok, self.now())
        if not ok:
            log.error("landing NOT confirmed: check the drone now (take over by hand)")
        return pending

    def _meta(self) -> dict[str, Any]:
        s = self.safety.summary()
        return {
            "split": "train",
            "kind": "real_record" if self.cfg.record_only else "real",
            "source": "sphinx" if self.cfg.address.startswith("10.202.") else "olympe",
            "address": self.cfg.address,
            "intrinsics": self.intr.to_dict(),
            "K": self.intr.K,
            "gimbal_deg": self.gimbal_deg,
            "altitude": self.altitude,
            "start_pose_name": self.pose,
            "seed": self.seed,
            "status": s["reason"],
            "safety": s,
            "dry_run": self.cfg.dry_run,
            "record_only": self.cfg.record_only,
            "commands_sent": self.sent_count,
            "piloting_failures": self.piloting_failures,
            "frame_overruns": self.overruns,
            # the PCMD scale: 100 % roll/pitch = max tilt, 100 % yaw = max rotation speed
            "drone_limits": self.limits,
            "max_tilt_deg": self.limits.get("max_tilt_deg", {}).get("current"),
            "max_rotation_speed_dps": self.limits.get("max_rotation_speed_dps", {}).get("current"),
            "olympe_version": getattr(self.link, "version", None),
            "visibility_checks": self.visibility_checks,
            "visibility_every_s": self.cfg.visibility_every_s if self.visibility else None,
            "watchdog_s": self.safety_cfg.watchdog_s,
            "recorded_at": datetime.now().isoformat(timespec="seconds"),
            **self.info,
        }

    def state(self) -> dict[str, float]:
        return self.odo.state()

    def close(self) -> None:
        """Land if a flight is still open (the job's last line of defence), then disconnect."""
        try:
            self.land("aborted")
        finally:
            if self.connected:
                self.connected = False
                try:
                    self.link.close()
                except Exception:  # noqa: BLE001 - already landed; a failed disconnect is no crash
                    log.exception("disconnecting from the drone failed")


class _Held:
    """The signals :func:`held_interrupts` caught, and the handlers they would have run."""

    def __init__(self) -> None:
        self.signals: list[int] = []
        self.handlers: dict[int, Any] = {}

    def exception(self) -> BaseException | None:
        """The exception the first held signal's own handler raises (Ctrl-C: KeyboardInterrupt;
        the job's SIGTERM handler: SystemExit), or None."""
        for signum in self.signals:
            handler = self.handlers.get(signum)
            if handler is signal.SIG_IGN:
                continue
            if not callable(handler):  # SIG_DFL: what the default action would end with
                return KeyboardInterrupt() if signum == signal.SIGINT else SystemExit(128 + signum)
            try:
                handler(signum, None)
            except BaseException as exc:  # noqa: BLE001 - handed back to be raised after landing
                return exc
        return None


@contextmanager
def held_interrupts() -> Iterator[_Held]:
    """Hold SIGINT and SIGTERM for a critical section (the landing): they are recorded, not
    acted on; ``.exception()`` of the yielded record gives what their handlers would raise.
    Only the main thread can set handlers: elsewhere (the watchdog thread) nothing is held."""
    held = _Held()
    if threading.current_thread() is not threading.main_thread():
        yield held
        return
    nums = (signal.SIGINT, signal.SIGTERM)
    for n in nums:
        held.handlers[n] = signal.signal(n, lambda signum, _frame: held.signals.append(signum))
    try:
        yield held
    finally:
        for n in nums:
            signal.signal(n, held.handlers[n])
