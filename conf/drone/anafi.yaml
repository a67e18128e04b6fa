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
