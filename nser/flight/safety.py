"""Safety supervisor of a real flight: a small, pure state machine (no I/O, times passed in).

A real drone must land whatever goes wrong, so every way out of a flight goes through here::

    IDLE ─start→ TAKING_OFF ─airborne→ TRACKING ⇄ HOVER_LOST ─trigger→ LANDING ─landed→ LANDED
                                                                        └─ landing failed → ABORTED

Triggers (the first one wins and becomes the flight's status): ``error`` (any exception),
``interrupted`` (Ctrl-C / SIGTERM), ``timeout`` (tracking longer than ``max_flight_s``),
``lost`` (target not seen for ``lost_timeout_s``), ``stall`` (no new video frame for
``stall_timeout_s``), ``takeoff_timeout``, ``drone_landed`` (the drone landed by itself or its
pilot landed it), ``emergency``, ``piloting_failed`` (Olympe refused several piloting commands in
a row: the link is down), ``gimbal`` (the camera tilt was not confirmed), ``watchdog`` (a
perception or control call hung: :class:`Watchdog` lands from its own thread) and the loop's own
ending (``hard``, ``soft``, ``student``, …).

Commands pass :meth:`Safety.command`: clamped to ``bounds``, zero while the target is lost, and
nothing at all unless the drone is tracking and this is not a dry run (a dry run never pilots).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from nser.core.errors import ConfigError
from nser.ibvs.commands import PCMD_LIMIT


class State(str, Enum):
    IDLE = "idle"
    TAKING_OFF = "taking_off"
    TRACKING = "tracking"
    HOVER_LOST = "hover_lost"
    LANDING = "landing"
    LANDED = "landed"
    ABORTED = "aborted"


ACTIVE = (State.TAKING_OFF, State.TRACKING, State.HOVER_LOST)
PILOTING = (State.TRACKING, State.HOVER_LOST)
ENDED = (State.LANDING, State.LANDED, State.ABORTED)
# Anafi flying states (ardrone3 FlyingStateChanged) that mean the drone is in the air
AIRBORNE = ("takingoff", "hovering", "flying", "usertakeoff", "motor_ramping")
SAFETY_STATUSES = (
    "error",
    "interrupted",
    "timeout",
    "lost",
    "stall",
    "takeoff_timeout",
    "drone_landed",
    "emergency",
    "piloting_failed",
    "gimbal",
    "watchdog",
)


class SafetyStop(Exception):
    """Raised into the flight loop when the supervisor ended the flight; ``status`` says why."""

    def __init__(self, status: str, message: str = "") -> None:
        super().__init__(message or status)
        self.status = status


@dataclass(frozen=True)
class SafetyConfig:
    max_flight_s: float = 90.0  # tracking time ceiling (above the loop's own 75 s timeout)
    lost_timeout_s: float = 3.0
    stall_timeout_s: float = 1.0
    takeoff_timeout_s: float = 20.0
    bounds: tuple[int, int, int] = (30, 30, 40)  # |roll|, |pitch|, |yaw| % (paper Table 1, real)
    watchdog_s: float = 2.0  # land when the loop makes no progress this long (a hung call)
    watchdog_first_s: float = 30.0  # the same for the first processed frame (model warm-up)
    max_piloting_failures: int = 3  # land after this many refused piloting commands in a row
    dry_run: bool = False
    watch_target: bool = True  # False when a pilot flies by hand (record-only): no ``lost`` end

    def __post_init__(self) -> None:
        for key in (
            "max_flight_s",
            "lost_timeout_s",
            "stall_timeout_s",
            "takeoff_timeout_s",
            "watchdog_s",
            "watchdog_first_s",
        ):
            v = getattr(self, key)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ConfigError(f"backend.safety.{key}={v!r} must be a finite number > 0 (s).")
        b = tuple(self.bounds)
        if len(b) != 3 or not all(
            isinstance(x, int | np.integer) and not isinstance(x, bool) and 0 <= x <= PCMD_LIMIT
            for x in b
        ):
            raise ConfigError(
                f"backend.safety.bounds={list(self.bounds)!r} must be 3 integers (roll, pitch, yaw) in [0, {PCMD_LIMIT}] (%)."
            )
        object.__setattr__(self, "bounds", tuple(int(x) for x in b))
        n = self.max_piloting_failures
        if not (isinstance(n, int | np.integer) and not isinstance(n, bool) and n >= 1):
            raise ConfigError(
                f"backend.safety.max_piloting_failures={n!r} must be an integer >= 1."
            )

    @classmethod
    def from_cfg(
        cls, c: Mapping[str, Any], dry_run: bool = False, watch_target: bool = True
    ) -> SafetyConfig:
        """From ``backend.safety``; unknown keys are an error naming them."""
        known = {
            "max_flight_s",
            "lost_timeout_s",
            "stall_timeout_s",
            "takeoff_timeout_s",
            "bounds",
            "watchdog_s",
            "watchdog_first_s",
            "max_piloting_failures",
        }
        extra = sorted(set(c) - known)
        if extra:
            raise ConfigError(
                f"backend.safety has unknown keys {extra}; known keys: {sorted(known)}."
            )
        kw: dict[str, Any] = {k: c[k] for k in known if k in c}
        if "bounds" in kw:
            kw["bounds"] = tuple(kw["bounds"])
        return cls(**kw, dry_run=bool(dry_run), watch_target=bool(watch_target))


@dataclass
class Safety:
    """Feed it events with their (monotonic) times; it says what the drone may do."""

    cfg: SafetyConfig
    state: State = State.IDLE
    reason: str | None = None
    message: str = ""
    t_start: float | None = None
    t_track: float | None = None
    last_frame_t: float | None = None
    lost_since: float | None = None
    airborne_seen: bool = False
    took_off: bool = False
    log: list[tuple[float | None, str, str]] = field(default_factory=list)

    # ---- transitions ---------------------------------------------------------------------
    def _go(self, state: State, t: float | None, why: str) -> None:
        if state is not self.state:
            self.log.append((t, why, state.value))
            self.state = state

    def start(self, t: float) -> None:
        """Begin a flight: take-off next, or (dry run) straight to tracking on the ground."""
        if self.state is not State.IDLE:
            raise RuntimeError(f"safety: start() in state {self.state.value}")
        self.t_start = self.last_frame_t = t
        if self.cfg.dry_run:
            self.t_track = t
            self._go(State.TRACKING, t, "start (dry run: no take-off)")
        else:
            self.took_off = True
            self._go(State.TAKING_OFF, t, "start")

    def airborne(self, t: float) -> None:
        """Take-off done (hovering): tracking starts now."""
        if self.state is State.TAKING_OFF:
            self.t_track = t
            self.airborne_seen = True
            self._go(State.TRACKING, t, "airborne")

    def trigger(self, reason: str, t: float | None, message: str = "") -> None:
        """End the flight for ``reason`` (the first reason wins); land if anything is flying."""
        if self.state in ENDED:
            return
        self.reason, self.message = reason, message or reason
        if self.state is State.IDLE:
            self._go(State.ABORTED, t, reason)  # nothing took off: nothing to land
        else:
            self._go(State.LANDING, t, reason)

    def error(self, message: str, t: float | None = None) -> None:
        self.trigger("error", t, message)

    def interrupt(self, t: float | None = None) -> None:
        self.trigger("interrupted", t, "interrupted (Ctrl-C)")

    def finish(self, status: str, t: float | None = None) -> None:
        """The loop ended the flight itself (a goal condition, its timeout, …)."""
        self.trigger(status, t, f"flight ended: {status}")

    def landed(self, ok: bool, t: float | None = None) -> None:
        """The landing finished (``ok``) or could not be confirmed (ABORTED: check the drone)."""
        if self.state is State.LANDING:
            self._go(State.LANDED if ok else State.ABORTED, t, "landed" if ok else "land failed")

    # ---- observations --------------------------------------------------------------------
    def frame(self, t: float) -> None:
        """A new video frame arrived at ``t`` (the stream is alive)."""
        if self.last_frame_t is None or t > self.last_frame_t:
            self.last_frame_t = t

    def target(self, found: bool, t: float) -> None:
        """The controller's view of the target on a processed frame."""
        if self.state is State.TRACKING and not found:
            self.lost_since = t
            self._go(State.HOVER_LOST, t, "target lost")
        elif self.state is State.HOVER_LOST and found:
            self.lost_since = None
            self._go(State.TRACKING, t, "target found")
        self.tick(t)

    def flying_state(self, name: str | None, t: float) -> None:
        """The drone's own flying state (telemetry): it may land or fail by itself."""
        if not name:
            return
        if name in AIRBORNE:
            self.airborne_seen = True
        if self.state in ENDED:
            return
        if name in ("emergency", "emergency_landing"):
            self.trigger("emergency", t, f"the drone reports {name}")
        elif name in ("landing", "landed") and self.airborne_seen and self.state in PILOTING:
            self.trigger("drone_landed", t, f"the drone is {name} (by itself or its pilot)")

    def tick(self, t: float) -> None:
        """Check the clocks: stall, take-off timeout, tracking timeout, lost too long."""
        if self.state not in ACTIVE:
            return
        c = self.cfg
        if self.last_frame_t is not None and t - self.last_frame_t >= c.stall_timeout_s:
            self.trigger(
                "stall", t, f"no new video frame for {t - self.last_frame_t:.2f} s (stall)"
            )
        elif self.state is State.TAKING_OFF and t - self.t_start >= c.takeoff_timeout_s:
            self.trigger("takeoff_timeout", t, f"not airborne after {c.takeoff_timeout_s} s")
        elif self.t_track is not None and t - self.t_track >= c.max_flight_s:
            self.trigger("timeout", t, f"tracking for {c.max_flight_s} s (safety timeout)")
        elif (
            c.watch_target
            and self.state is State.HOVER_LOST
            and self.lost_since is not None
            and t - self.lost_since >= c.lost_timeout_s
        ):
            self.trigger("lost", t, f"target lost for {t - self.lost_since:.1f} s")

    # ---- what the drone may do -----------------------------------------------------------
    @property
    def active(self) -> bool:
        return self.state in ACTIVE

    @property
    def may_pilot(self) -> bool:
        return self.state in PILOTING and not self.cfg.dry_run

    @property
    def must_land(self) -> bool:
        """A landing command must be sent now (never in a dry run: nothing took off)."""
        return self.state is State.LANDING and self.took_off and not self.cfg.dry_run

    def command(self, pcmd: Any) -> np.ndarray | None:
        """The clamped (roll, pitch, yaw) to send, zeros while the target is lost, or None."""
        if not self.may_pilot:
            return None
        if self.state is State.HOVER_LOST:
            return np.zeros(3, dtype=np.int64)
        return clamp_pcmd(pcmd, self.cfg.bounds)

    def check(self) -> None:
        """Raise :class:`SafetyStop` when the flight was ended by a trigger."""
        if self.state in ENDED and self.reason is not None:
            raise SafetyStop(self.reason, self.message)

    def summary(self) -> dict[str, Any]:
        return {
            "state": self.state.value,
            "reason": self.reason,
            "message": self.message,
            "dry_run": self.cfg.dry_run,
            "transitions": [{"t": t, "event": e, "state": s} for t, e, s in self.log],
        }


def clamp_pcmd(pcmd: Any, bounds: tuple[int, int, int] = (100, 100, 100)) -> np.ndarray:
    """Integer (roll, pitch, yaw) within ±bounds; a non-finite or malformed command gives zeros."""
    x = np.asarray(pcmd, dtype=float).reshape(-1)
    if x.shape != (3,) or not np.all(np.isfinite(x)):
        return np.zeros(3, dtype=np.int64)
    b = np.asarray(bounds, dtype=float)
    return np.clip(np.rint(x), -b, b).astype(np.int64)


class Watchdog:
    """Calls ``on_fire(waited)`` from its own thread when :meth:`beat` was not called for
    ``bound_s`` (``first_s`` until the first :meth:`settle`): a hung perception or controller
    call blocks the loop's thread, so only another thread can still land the drone.

    Wall-clock time on purpose (``clock``): a hang is real time, whatever clock the flight uses.
    """

    def __init__(
        self,
        bound_s: float,
        first_s: float,
        on_fire: Callable[[float], None],
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.bound_s, self.first_s, self.on_fire, self.clock = bound_s, first_s, on_fire, clock
        self._last = clock()
        self._settled = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.fired: float | None = None

    def beat(self) -> None:
        self._last = self.clock()

    def settle(self) -> None:
        """The first frame went through: from now on the short bound applies."""
        self._settled = True
        self.beat()

    def start(self) -> None:
        self.beat()
        self._thread = threading.Thread(target=self._run, name="nser-watchdog", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        th = self._thread
        if th is not None and th is not threading.current_thread():
            th.join(timeout=1.0)

    def _run(self) -> None:
        period = max(0.005, min(self.bound_s, self.first_s) / 10)
        while not self._stop.wait(period):
            waited = self.clock() - self._last
            if waited >= (self.bound_s if self._settled else self.first_s):
                self.fired = waited
                try:
                    self.on_fire(waited)
                finally:
                    self._stop.set()
