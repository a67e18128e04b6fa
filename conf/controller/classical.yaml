# Classical 6-DOF IBVS baseline: full interaction matrix, then the components the drone executes.
defaults:
  - teacher
  - _self_
ibvs:
  mode: classical
label: classical 6-DOF IBVS
