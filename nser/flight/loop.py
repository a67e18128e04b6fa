"""One loop for every backend and controller: take-off/hover, gimbal tilt, then per processed
frame perceive → command → send, until a termination rule fires; then land.

Rates (docs/design.md): the 30 fps stream is processed every other frame (``frame_period_s`` ≈ 1/15 s)
and each command lasts ``command_duration_s`` = 0.15 s (it expires into a hover if no new command
arrives). A lost target gives a zero command (hover) while the timers keep running. A ``monitor``
perception (the oracle in the twin) measures the image error of any controller for the metrics.

Latency (:mod:`nser.flight.latency`): the wall-clock time the controller takes for each frame is
logged (``ctrl_ms``); on a simulated-time backend ``flight.latency`` makes the frame's command act
``delay_ms`` later in simulated time (the measured time or a configured, per-run drawn delay).

Every way out lands: a termination rule, an exception (status ``error``), Ctrl-C/SIGTERM (status
``interrupted``, then re-raised) or the real backend's safety supervisor (:class:`SafetyStop`,
its status). On the wall clock, ``advance`` sleeps until the next processed frame is due.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from nser.core.errors import ConfigError
from nser.flight.latency import LatencyConfig
from nser.flight.safety import SafetyStop
from nser.flight.types import Controller, Decision
from nser.ibvs.termination import TerminationConfig
from nser.perception.base import Observation, Perception

if TYPE_CHECKING:
    from nser.flight.backends import Backend

log = logging.getLogger(__name__)

WALL_TIMEOUT_S = 900.0  # default wall-clock ceiling of one twin flight (flight.wall_timeout_s)


@dataclass
class FlightResult:
    status: str
    rows: list[dict[str, Any]] = field(default_factory=list)
    start: dict[str, float] = field(default_factory=dict)
    error: str | None = None
    # the run's drone response and command latency (drawn per run where randomised)
    dynamics: dict[str, Any] = field(default_factory=dict)


def _kp_cols(prefix: str, kp: np.ndarray | None) -> dict[str, float]:
    out = {}
    for i in range(4):
        for j, ax in enumerate("uv"):
            out[f"{prefix}{ax}{i}"] = float(kp[i, j]) if kp is not None else np.nan
    return out


@dataclass(frozen=True)
class FlightOptions:
    """What a flight records and how its commands are disturbed; the defaults fly a plain flight.

    ``monitor``: a perception (the twin's oracle) that measures the image error of any
    controller for the metrics, against ``monitor_goal`` (``None``: the controller's goal; the
    oracle's own goal features measure arrival whatever order the controller's perception gives
    the keypoints). ``video``: an MP4 path for the annotated flight.
    ``on_frame(obs, decision, row)`` is called for every processed frame (recording);
    ``record_rgb`` makes the backend render colour even if the controller does not need it; with
    ``record_every`` = k, ``on_frame`` sees every k-th frame only (from the first), and colour a
    controller does not need is rendered for those frames only (the twin's colour render is most
    of a data-collection flight's time; the flight itself is the same).
    ``disturbance`` (data collection in the twin, :mod:`nser.flight.disturbance`) maps the
    controller's command to the one sent; rows keep the controller's as ``cmd_*`` and add the
    sent one as ``sent_*``; termination judges the controller's own commands.
    """

    monitor: Perception | None = None
    monitor_goal: np.ndarray | None = None
    video: Path | None = None
    on_frame: Callable[[Observation, Decision, dict], None] | None = None
    record_rgb: bool = False
    disturbance: Callable[[np.ndarray], np.ndarray] | None = None
    record_every: int = 1

    def __post_init__(self) -> None:
        if not (isinstance(self.record_every, int) and self.record_every >= 1):
            raise ConfigError(f"record_every={self.record_every!r} must be an integer >= 1.")


def fly(
    backend: Backend,
    controller: Controller,
    goal: np.ndarray,
    flight: Mapping[str, Any],
    pose: str,
    seed: int,
    options: FlightOptions = FlightOptions(),
) -> FlightResult:
    """Fly one closed-loop flight from start pose ``pose``; returns per-frame rows and status.

    The controller's :class:`~nser.flight.types.TerminationRule` says when the flight ends;
    ``options`` what it records (:class:`FlightOptions`).
    Rows log the controller's wall-clock time (``ctrl_ms``) and the delay its command got in
    simulated time (``delay_ms``; NaN on a wall-clock backend, where the delay is real).
    """
    monitor, disturbance = options.monitor, options.disturbance
    # the monitor's error is against its own goal where one is given, the controller's otherwise
    use_own = monitor is not None and options.monitor_goal is not None
    reference = np.asarray(options.monitor_goal, float) if use_own else goal
    latency = LatencyConfig.from_config(flight.get("latency"))
    sim_clock = backend.clock == "sim"
    if not sim_clock and latency.mode == "fixed":
        raise ConfigError(
            "flight.latency.mode=fixed delays commands in the twin's simulated time; a real "
            "drone has its own latency: use flight.latency.mode=none or measured with this backend."
        )
    run_ms = latency.run_ms(seed)
    rule = controller.termination
    term = rule.start(TerminationConfig(**dict(flight["termination"])), backend.intr.width)
    backend.start(pose, seed, float(flight["gimbal_deg"]))
    controller.reset()
    if monitor is not None:
        monitor.reset()
    period, duration = float(flight["frame_period_s"]), float(flight["command_duration_s"])
    need_rgb = bool(controller.needs_rgb or options.video is not None)
    writer = None
    if options.video is not None:
        from nser.report.video import VideoWriter

        writer = VideoWriter(options.video, backend.intr, fps=1.0 / period)
    rows: list[dict[str, Any]] = []
    status, err = None, None
    # last resort against a flight that never ends (its values are checked at job start):
    # a twin flight stops after flight.wall_timeout_s of wall-clock time, as an error
    from time import monotonic

    wall_limit = float(flight.get("wall_timeout_s", WALL_TIMEOUT_S))
    wall_end = monotonic() + wall_limit if sim_clock else None
    s0 = backend.state()
    dynamics = {
        **backend.dynamics,
        "latency_mode": latency.mode,
        "latency_ms": run_ms,
    }
    try:
        while status is None:
            recorded = len(rows) % options.record_every == 0
            obs = backend.observe(rgb=need_rgb or (options.record_rgb and recorded))
            t0 = time.perf_counter()
            d = controller(obs)
            ctrl_s = time.perf_counter() - t0
            sent = d.pcmd if disturbance is None else disturbance(d.pcmd)
            delay = latency.delay_s(run_ms, ctrl_s) if sim_clock else np.nan
            if sim_clock and delay > 0:
                backend.send(sent, duration, delay=delay)
            else:
                backend.send(sent, duration)
            mon = monitor(obs) if monitor is not None else None
            kp_m = mon.keypoints if mon is not None else d.keypoints
            err_m = None if kp_m is None else float(np.linalg.norm((reference - kp_m).reshape(-1)))
            # the rule judges its own view of the error and the target, or the monitor's
            error_j, found = rule.judged(d, err_m, None if monitor is None else kp_m is not None)
            status = term.update(obs.t, error_j, d.pcmd, found=found)
            st = backend.state()
            row = {
                "t": obs.t,
                "x": st["x"],
                "y": st["y"],
                "z": st["z"],
                "yaw": st["yaw"],
                "distance": st.get("distance", np.nan),
                "cmd_roll": int(d.pcmd[0]),
                "cmd_pitch": int(d.pcmd[1]),
                "cmd_yaw": int(d.pcmd[2]),
                "v_x": float(d.v[0]),
                "v_y": float(d.v[1]),
                "w_z": float(d.v[2]),
                "valid": bool(d.valid),
                "reason": d.reason,
                "ctrl_error_px": np.nan if d.error_norm is None else float(d.error_norm),
                "cond": np.nan if d.cond is None else float(d.cond),
                "error_px": np.nan if err_m is None else err_m,
                "ctrl_ms": 1000.0 * ctrl_s,
                "delay_ms": 1000.0 * delay,
                "served": d.served or "",  # window / search_near / search (tracking window)
                **_kp_cols("kp_", kp_m),
                **_kp_cols("goal_", goal),
            }
            if disturbance is not None:
                row.update(
                    {
                        f"sent_{a}": int(v)
                        for a, v in zip(("roll", "pitch", "yaw"), sent, strict=True)
                    }
                )
            rows.append(row)
            if writer is not None:
                writer.write(obs.rgb, kp_m, goal, row)
            if options.on_frame is not None and recorded:
                options.on_frame(obs, d, row)
            backend.report(obs, d, row, bool(found))
            if status is None and wall_end is not None and monotonic() > wall_end:
                status = "error"
                err = f"the flight ran past its wall-clock ceiling flight.wall_timeout_s={wall_limit:g}"
                log.error("%s (pose %s, seed %s)", err, pose, seed)
            if status is None:
                backend.advance(period)
    except SafetyStop as exc:  # the backend's safety supervisor ended the flight
        log.warning("flight stopped by the safety supervisor: %s", exc)
        status, err = exc.status, str(exc)
    except (KeyboardInterrupt, SystemExit):  # land, then let the interruption go on
        status, err = "interrupted", "interrupted"
        raise
    except Exception as exc:  # land safely on any error, and report it
        log.exception("flight failed")
        status, err = "error", f"{type(exc).__name__}: {exc}"
    finally:
        backend.land(status)
        if writer is not None:
            writer.close()
    return FlightResult(status, rows, {"x": s0["x"], "y": s0["y"], "yaw": s0["yaw"]}, err, dynamics)
