# The embedded pybullet digital twin of the paper's test room (DESIGN §1, §3, §5).
name: twin
renderer: tiny          # tiny (TinyRenderer, default) | egl (needs Mesa EGL) | auto
quality: low            # low | high (the paper's two render configurations)
seed: 0                 # textures, distractors
distractors: 0          # random primitive objects on the carpet (kept 0.9 m from the car)
camera_offset: [0.0, 0.0, 0.0]   # camera position in the drone body frame (m)
car:
  urdf: racecar/racecar.urdf     # from pybullet_data, or a path to your own URDF
  scale: 0.51                    # goal view ≈ 47 px wide like the authors' goal box (DESIGN §5)
  yaw_deg: 0.0                   # the car's front points toward +x
carpet:
  style: persian                 # shag | persian | stripes | checker
  seed: 0
room:
  carpet_size: [5.0, 4.0]        # m (x, y), centred on the car
  size: [9.0, 8.0]               # m, walls
  height: 3.0
qualities:
  low:
    supersample: 1
    texture_ppm: 100             # texture pixels per metre of carpet
    interpolation: nearest
    floor_shadow: 0.0
    lighting: {shadow: 0, ambient: 0.65, diffuse: 0.35, specular: 0.0, direction: [0.3, -0.4, 1.0], position: [0.3, -0.4, 2.8]}
  high:
    supersample: 2               # anti-aliasing by supersampling
    texture_ppm: 240
    interpolation: linear
    floor_shadow: 0.45           # soft contact shadow of the car on the floor
    lighting: {shadow: 1, ambient: 0.45, diffuse: 0.65, specular: 0.15, direction: [0.3, -0.4, 1.0], position: [0.3, -0.4, 2.8]}
# The start poses of DESIGN §3 (authors' Sphinx configs; +y is the car's left, yaw CCW from +x)
poses:
  up_left: {x: 1.0, y: 1.0, yaw_deg: -135}
  up_right: {x: 1.0, y: -1.0, yaw_deg: 135}
  front_left: {x: 1.5, y: 0.3, yaw_deg: -166}
  front_right: {x: 1.5, y: -0.3, yaw_deg: 166}
  left: {x: 0.0, y: 1.0, yaw_deg: -90}
  right: {x: 0.0, y: -1.0, yaw_deg: 90}
  down_left: {x: -1.0, y: 1.0, yaw_deg: -45}
  down_right: {x: -1.0, y: -1.0, yaw_deg: 45}
goal: {x: -1.12, y: 0.0, yaw_deg: 0.0}
jitter:
  pos_std: 0.05     # m
  yaw_std_deg: 3.0
