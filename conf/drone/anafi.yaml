# Kinematic Anafi model: 100 % PCMD ↔ max_speed / max_yaw_rate_deg (the authors' scale constants).
max_speed: 2.0
max_yaw_rate_deg: 60.0
tau_velocity: 0.3
tau_yaw: 0.15
dt: 0.016666666666666666
altitude: 1.1
wind_std: 0.0
wind_tau: 2.0
noise_std: 0.0
gain: 1.0          # roll/pitch PCMD → velocity response, times max_speed (the controllers keep their own scale)
yaw_gain: 1.0      # yaw PCMD → yaw-rate response, times max_yaw_rate_deg
# Per-run domain randomisation of the response (the twin draws each run's values from its seed):
# {key: [lo, hi]} for tau_velocity, tau_yaw, gain, yaw_gain, wind_std, wind_tau. flight=random sets some.
randomize: {}
