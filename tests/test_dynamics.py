"""Twin dynamics: command latency in simulated time and per-run randomisation of the response."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from test_flight import _resolve, job_config

from nser.core.errors import ConfigError
from nser.flight.backends import TwinBackend
from nser.flight.latency import LatencyConfig, latency_summary, suite_latency
from nser.flight.loop import FlightOptions, fly
from nser.flight.session import build_session
from nser.sim.drone import RANDOMIZABLE, DroneParams, draw_dynamics, params_from_config

PERIOD = 1.0 / 15.0


@pytest.fixture()
def backend(twin, sim_cfg, camera_cfg, drone_cfg):
    """A twin drone that reaches a commanded velocity at once (no lag, no wind): the command
    acting at each instant can be read off the position."""
    b = TwinBackend(sim_cfg, camera_cfg, {**drone_cfg, "tau_velocity": 0.0}, twin=twin)
    b.start("goal", seed=0, gimbal_deg=45.0)
    return b


def _forward(b: TwinBackend, x0: float, y0: float, yaw: float) -> float:
    s = b.drone.s
    return (s.x - x0) * math.cos(yaw) + (s.y - y0) * math.sin(yaw)


def test_step_command_acts_exactly_after_the_delay_in_simulated_time(backend):
    s = backend.drone.s
    x0, y0, yaw = s.x, s.y, s.yaw
    speed = 0.5 * backend.params.max_speed  # pitch 50 %
    backend.send(np.array([0, 50, 0]), duration=10.0, delay=0.15)
    ts, fwd = [], []
    for _ in range(6):
        backend.advance(0.05)
        ts.append(s.t)
        fwd.append(_forward(backend, x0, y0, yaw))
    expected = [max(0.0, t - 0.15) * speed for t in ts]
    np.testing.assert_allclose(fwd, expected, atol=1e-9)
    assert (
        fwd[2] == pytest.approx(0.0, abs=1e-12) and fwd[3] > 0.02
    )  # still at 0.15 s, moving by 0.2 s


def test_previous_command_acts_while_the_next_is_pending(backend):
    s = backend.drone.s
    x0, y0, yaw = s.x, s.y, s.yaw
    v = backend.params.max_speed
    backend.send(np.array([0, 40, 0]), duration=0.15)  # acts now, for 0.15 s
    backend.advance(PERIOD)
    backend.send(np.array([0, -20, 0]), duration=0.15, delay=0.05)  # waits 50 ms
    backend.advance(PERIOD)
    # 0.4 v for PERIOD + 0.05 s, then -0.2 v for the remaining PERIOD - 0.05 s
    expected = 0.4 * v * (PERIOD + 0.05) - 0.2 * v * (PERIOD - 0.05)
    assert _forward(backend, x0, y0, yaw) == pytest.approx(expected, abs=1e-9)


def test_delays_longer_than_the_frame_period_queue_in_order(backend):
    """At 150 ms latency two commands are on their way at once; each acts 150 ms after it was
    sent, an expired command leaves the drone hovering, and no command overtakes an earlier one."""
    s = backend.drone.s
    x0, y0, yaw = s.x, s.y, s.yaw
    v = backend.params.max_speed

    def fwd() -> float:
        return _forward(backend, x0, y0, yaw)

    backend.send(np.array([0, 30, 0]), duration=0.05, delay=0.15)  # acts in [0.15, 0.20)
    backend.advance(0.1)
    assert fwd() == pytest.approx(0.0, abs=1e-12)
    backend.send(np.array([0, 60, 0]), duration=0.05, delay=0.15)  # acts in [0.25, 0.30)
    backend.advance(0.12)
    assert fwd() == pytest.approx(0.05 * 0.3 * v, abs=1e-9)
    backend.advance(0.38)
    assert fwd() == pytest.approx(0.05 * (0.3 + 0.6) * v, abs=1e-9)
    # sent later with a shorter delay: it waits for the one before it (the link keeps the order)
    f0 = fwd()
    backend.send(np.array([0, 50, 0]), duration=1.0, delay=0.2)
    backend.send(np.array([0, -50, 0]), duration=1.0, delay=0.0)
    backend.advance(0.25)
    assert fwd() - f0 == pytest.approx(-0.5 * v * 0.05, abs=1e-9)


def test_zero_delay_is_the_classic_twin(backend, twin, sim_cfg, camera_cfg, drone_cfg):
    other = TwinBackend(sim_cfg, camera_cfg, {**drone_cfg, "tau_velocity": 0.0}, twin=twin)
    other.start("goal", seed=0, gimbal_deg=45.0)
    for cmd in ([10, 40, -20], [0, 0, 0], [-30, 20, 50]):
        backend.send(np.array(cmd), 0.15, delay=0.0)
        other.send(np.array(cmd), 0.15)
        backend.advance(PERIOD)
        other.advance(PERIOD)
    assert backend.state() == other.state()


def test_dynamics_draws_are_seeded_and_within_range(drone_cfg):
    ranges = {
        "tau_velocity": [0.2, 0.45],
        "tau_yaw": [0.1, 0.25],
        "gain": [0.8, 1.2],
        "yaw_gain": [0.9, 1.1],
        "wind_std": [0.0, 0.15],
        "wind_tau": [1.0, 3.0],
    }
    assert set(ranges) == set(RANDOMIZABLE)  # every randomisable key is exercised
    params = params_from_config({**drone_cfg, "randomize": ranges})
    draws = [draw_dynamics(params, seed)[1] for seed in range(200)]
    for key, (lo, hi) in ranges.items():
        v = np.array([d[key] for d in draws])
        assert lo <= v.min() and v.max() <= hi and v.std() > 0.2 * (hi - lo) / math.sqrt(12)
    assert draw_dynamics(params, 7) == draw_dynamics(params, 7)
    assert draw_dynamics(params, 7)[1] != draw_dynamics(params, 8)[1]
    p7, rec = draw_dynamics(params, 7)
    assert p7.gain == rec["gain"] and rec["randomized"] == sorted(ranges)
    # the listing order of the config does not change a draw; no ranges: the nominal drone
    rev = params_from_config({**drone_cfg, "randomize": dict(reversed(ranges.items()))})
    assert draw_dynamics(rev, 7)[1] == rec
    nominal, rec0 = draw_dynamics(params_from_config(drone_cfg), 7)
    assert rec0["randomized"] == [] and nominal.tau_velocity == drone_cfg["tau_velocity"]


def test_gain_scales_the_response(drone_cfg):
    from nser.sim.drone import DroneState, KinematicDrone

    def forward(gain: float) -> float:
        p = DroneParams(**{**drone_cfg, "gain": gain, "tau_velocity": 0.0})
        d = KinematicDrone(p, DroneState(0.0, 0.0, 1.1, 0.0))
        return d.step(np.array([0, 50, 0]), 1.0).x

    assert forward(0.8) == pytest.approx(0.8 * forward(1.0))


def test_latency_draw_is_per_run_seeded_and_within_range():
    lat = LatencyConfig.from_config({"mode": "fixed", "ms_range": [0, 200]})
    ms = [lat.run_ms(seed) for seed in range(100)]
    assert all(0 <= m <= 200 for m in ms) and np.std(ms) > 30
    assert lat.run_ms(5) == lat.run_ms(5) != lat.run_ms(6)
    assert LatencyConfig.from_config({"mode": "fixed", "ms": 150}).run_ms(3) == 150
    assert LatencyConfig.from_config({"mode": "fixed", "ms": 150}).delay_s(150, 0.5) == 0.15
    measured = LatencyConfig.from_config({"mode": "measured"})
    assert measured.run_ms(3) is None and measured.delay_s(None, 0.042) == 0.042
    assert LatencyConfig.from_config(None).delay_s(None, 0.042) == 0.0


@pytest.mark.parametrize(
    ("cfg", "key"),
    [
        ({"mode": "fixed", "ms": -5}, "flight.latency.ms"),
        ({"mode": "fixed", "ms": float("nan")}, "flight.latency.ms"),
        ({"mode": "fixed", "ms": "fast"}, "flight.latency.ms"),
        ({"mode": "fixed", "ms_range": [200, 0]}, "flight.latency.ms_range"),
        ({"mode": "fixed", "ms_range": [0, float("inf")]}, "flight.latency.ms_range"),
        ({"mode": "fixed", "ms_range": [-10, 10]}, "flight.latency.ms_range"),
        ({"mode": "fixed", "ms_range": [10]}, "flight.latency.ms_range"),
        ({"mode": "fixed", "ms": 50, "ms_range": [0, 10]}, "flight.latency.ms"),
        ({"mode": "none", "ms": 150}, "flight.latency.ms=150"),
        ({"mode": "sometimes"}, "flight.latency.mode"),
    ],
)
def test_bad_latency_is_a_config_error_naming_the_key(cfg, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.").replace("[", r"\[")):
        LatencyConfig.from_config(cfg)


@pytest.mark.parametrize(
    ("randomize", "key"),
    [
        ({"gain": [1.2, 0.8]}, "drone.randomize.gain"),
        ({"gain": [0.0, 1.0]}, "drone.randomize.gain"),
        ({"tau_velocity": [-0.1, 0.3]}, "drone.randomize.tau_velocity"),
        ({"wind_std": [0.0, float("nan")]}, "drone.randomize.wind_std"),
        ({"wind_tau": 2.0}, "drone.randomize.wind_tau"),
        ({"altitude": [1.0, 1.2]}, "drone.randomize.altitude"),
    ],
)
def test_bad_dynamics_range_is_a_config_error_naming_the_key(drone_cfg, randomize, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        params_from_config({**drone_cfg, "randomize": randomize})


def test_bad_drone_value_is_a_config_error(drone_cfg):
    with pytest.raises(ConfigError, match="drone.gain"):
        params_from_config({**drone_cfg, "gain": float("inf")})
    with pytest.raises(ConfigError, match="drone.wind_tau"):
        params_from_config({**drone_cfg, "wind_tau": 0.0})
    with pytest.raises(ConfigError, match="lag_s"):
        params_from_config({**drone_cfg, "lag_s": 0.2})


def _flight(*overrides: str, seed: int = 1, pose: str = "left"):
    cfg = _resolve(job_config("fly", "camera.width=320", "camera.height=180", *overrides))
    s = build_session(cfg)
    try:
        opts = FlightOptions(monitor=s.monitor)
        return fly(s.backend, s.controller, s.goal, cfg["flight"], pose, seed, opts)
    finally:
        s.backend.close()


@pytest.mark.slow
def test_randomised_flight_is_reproducible_and_records_its_draws():
    """flight=random: latency drawn in 0–200 ms and a drawn drone, the same for the same seed
    (the log byte for byte, but the wall-clock ctrl_ms), recorded in the flight's dynamics."""
    short = ("flight=random", "flight.termination.timeout_s=4")
    a, b, c = _flight(*short), _flight(*short), _flight(*short, seed=2)
    da, db = pd.DataFrame(a.rows), pd.DataFrame(b.rows)
    assert "ctrl_ms" in da and (da["ctrl_ms"] > 0).all()
    drop = ["ctrl_ms"]
    assert da.drop(columns=drop).to_csv(index=False) == db.drop(columns=drop).to_csv(index=False)
    assert a.dynamics == b.dynamics != c.dynamics
    ms = a.dynamics["latency_ms"]
    assert a.dynamics["latency_mode"] == "fixed" and 0 <= ms <= 200
    np.testing.assert_allclose(da["delay_ms"], ms)
    assert 0.8 <= a.dynamics["gain"] <= 1.2 and "gain" in a.dynamics["randomized"]
    summary = latency_summary(da)
    assert summary["delay_ms_mean"] == pytest.approx(ms) and summary["ctrl_ms_p95"] > 0
    assert summary["frames"] == len(da)
    assert a.status != "error", a.error


def test_suite_latency_pools_the_frames_of_all_flights():
    a = pd.DataFrame({"ctrl_ms": [1.0, 2.0, 3.0], "delay_ms": [0.0, 0.0, 0.0]})
    b = pd.DataFrame({"ctrl_ms": [10.0, 20.0], "delay_ms": [150.0, 150.0]})
    doc = suite_latency({"left": [a, b], "right": [b]})
    assert doc["all"]["frames"] == 7 and doc["all"]["ctrl_ms_median"] == 10.0
    assert doc["poses"]["left"]["ctrl_ms_median"] == 3.0
    assert doc["poses"]["right"]["delay_ms_mean"] == 150.0
    old = latency_summary(pd.DataFrame({"t": [0.0]}))  # a log from before latency was logged
    assert old["frames"] == 0 and math.isnan(old["ctrl_ms_median"])


@pytest.mark.slow
def test_latency_changes_the_flight_and_none_logs_zero_delay():
    base = pd.DataFrame(_flight("flight.termination.timeout_s=3").rows)
    late = pd.DataFrame(
        _flight(
            "flight.termination.timeout_s=3",
            "flight.latency.mode=fixed",
            "flight.latency.ms=150",
        ).rows
    )
    assert (base["delay_ms"] == 0).all() and np.allclose(late["delay_ms"], 150.0)
    # the same first command, acting 150 ms later: the drone has moved less by the next frame
    assert base.loc[0, "cmd_pitch"] == late.loc[0, "cmd_pitch"]
    assert not np.allclose(base[["x", "y"]].to_numpy()[:5], late[["x", "y"]].to_numpy()[:5])


def test_job_validation_names_bad_latency_and_ranges_before_any_work():
    from nser.app.schema import validate_config

    cfg = _resolve(job_config("evaluate", "flight=random"))
    validate_config(cfg)  # the shipped ranges are valid
    bad = _resolve(
        job_config(
            "evaluate",
            "flight=random",
            "flight.latency.ms_range=[200,0]",
            "drone.randomize.gain=[0,1]",
            "drone.yaw_gain=-1",
        )
    )
    with pytest.raises(ConfigError) as err:
        validate_config(bad)
    for key in ("flight.latency.ms_range", "drone.randomize.gain", "drone.yaw_gain"):
        assert key in str(err.value)


def test_gym_env_draws_its_drone_per_episode(sim_cfg, camera_cfg, drone_cfg):
    from nser.sim.env import TwinEnv

    drone = {**drone_cfg, "randomize": {"gain": [0.8, 1.2], "tau_velocity": [0.2, 0.45]}}
    env = TwinEnv(sim_cfg, dict(camera_cfg, width=64, height=36), drone, render_rgb=False)
    try:
        env.reset(seed=3)
        a = dict(env.dynamics)
        env.reset(seed=3)
        assert env.dynamics == a and 0.8 <= a["gain"] <= 1.2
        assert env.drone.p.gain == a["gain"]
        env.reset(seed=4)
        assert env.dynamics["gain"] != a["gain"]
    finally:
        env.close()


@pytest.mark.slow
def test_measured_latency_delays_each_command_by_the_controllers_own_time():
    res = _flight("flight.termination.timeout_s=2", "flight.latency.mode=measured")
    df = pd.DataFrame(res.rows)
    assert len(df) > 20 and (df["ctrl_ms"] > 0).all()
    np.testing.assert_array_equal(df["delay_ms"], df["ctrl_ms"])
    assert res.dynamics["latency_mode"] == "measured" and res.dynamics["latency_ms"] is None
