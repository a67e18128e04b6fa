# @package _global_
# Dynamics randomisation of twin flights (docs/dynamics.md): each run draws its command latency
# and its drone's response lag, gain and wind gusts from its seed, within these ranges.
# With the visual randomisation: sim=twin_random flight=random.
defaults:
  - /flight/default@flight
  - _self_

flight:
  latency:
    mode: fixed
    ms_range: [0, 200]       # processing plus link delay of the command
drone:
  randomize:
    tau_velocity: [0.2, 0.45]   # s, velocity response lag (nominal 0.3)
    tau_yaw: [0.1, 0.25]        # s, yaw-rate response lag (nominal 0.15)
    gain: [0.8, 1.2]            # PCMD → velocity, times max_speed
    yaw_gain: [0.8, 1.2]        # PCMD → yaw rate, times max_yaw_rate_deg
    wind_std: [0.0, 0.05]       # m/s, gusts (Ornstein–Uhlenbeck; not rejected by the model: 0–0.15 failed 6/16)
    wind_tau: [1.0, 3.0]        # s, gust correlation time
