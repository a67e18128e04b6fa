# Parrot Anafi stream as used by the authors: HFOV 69° → f = 465.6 px at 640×360 (DESIGN §3).
width: 640
height: 360
hfov_deg: 69.0
gimbal_deg: 45.0   # below the horizon; 30–90 allowed
near: 0.02
far: 30.0
