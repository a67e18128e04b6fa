# NSER-IBVS teacher: ordered oriented-box keypoints → reduced IBVS law → PCMD (docs/design.md).
name: teacher
label: NSER-IBVS
keypoint_order: perception  # perception (the paper: each frame's front/back decision orders the box) |
                            #   heading (the front held at the heading on the ground the goal capture gave it,
                            #   from the drone's yaw: a parked car; docs/perception.md)
ibvs:
  mode: reduced              # reduced (the paper's 3-DOF law) | classical (6-DOF, executable part)
  depth_model: ground_plane  # ground_plane (true depth of ground points from altitude and gimbal) | constant (authors': Z = z0·sqrt(1 + x² + y²))
  z0: 1.0
  gains:
    far: [0.75, 0.75, 0.345]   # λ for (vx, vy, wz)
    near: [0.5, 0.5, 0.1]      # when ‖s* − s‖ < switch_px (at 640 px width)
    switch_px: 60
commands:
  max_speed: 2.0             # m/s at 100 % (authors' scale constant)
  max_yaw_rate_deg: 60.0     # deg/s at 100 %
  yaw_dead_zone: 4           # % (authors: 8; it dead-locks the front poses in a clean twin)
  rounding: symmetric        # symmetric | ceil (authors')
  bounds: [100, 100, 100]    # |roll|, |pitch|, |yaw| clamps (%)
  dead_zone_test: rounded    # the dead zone tests the rounded yaw | unrounded (authors')
  small_velocity: null       # [lo, hi] m/s: roll/pitch ±1 when lo ≤ |v| ≤ hi (authors': [0.002, 0.005])
