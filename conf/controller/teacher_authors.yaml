# The authors' command conversion, rule for rule (their TargetTrackerIBVS.calculate_movement):
# constant depth Z = 1 m; roll/pitch = ceil(±100·v/2); yaw = 100·ωz/60°/s, set to 0 when its
# unrounded value is below 8 %, then ceiled; roll/pitch forced to ±1 when 0.002 ≤ |v| ≤ 0.005
# m/s; no clamp in the conversion (the drone's ±100 % range is enforced where commands are sent).
# For comparison: in the clean twin the 8 % dead zone dead-locks the front poses.
defaults:
  - teacher
  - _self_
label: NSER-IBVS (authors' settings)
ibvs:
  depth_model: constant
commands:
  yaw_dead_zone: 8
  rounding: ceil
  dead_zone_test: unrounded    # rounded (ours) | unrounded (authors': tested before ceil)
  small_velocity: [0.002, 0.005]
  bounds: null
