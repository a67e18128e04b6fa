# Parrot Anafi stream as used by the authors: HFOV 69° → f = 465.6 px at 640×360 (docs/design.md).
width: 640
height: 360
hfov_deg: 69.0
gimbal_deg: 45.0   # below the horizon; 30–90 allowed
near: 0.02
far: 30.0
calibration: null     # a calibration file (OpenCV K + optional k1 k2 p1 p2 k3; text, YAML or JSON), scaled to width×height
calibration_size: null   # [W, H] the calibration was made at, where the file does not say
