# The authors' exact settings (constant depth Z = 1 m, yaw dead zone 8 %, ceil rounding), for
# comparison: in the clean twin the dead zone dead-locks the front poses (DESIGN §5).
defaults:
  - teacher
  - _self_
label: NSER-IBVS (authors' settings)
ibvs:
  depth_model: constant
commands:
  yaw_dead_zone: 8
  rounding: ceil
