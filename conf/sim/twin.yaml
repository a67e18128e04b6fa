# The embedded pybullet digital twin of the paper's test room (docs/design.md).
name: twin
renderer: tiny          # tiny (TinyRenderer, default) | egl (needs Mesa EGL) | auto
quality: low            # low | high (the paper's two render configurations)
seed: 0                 # textures, distractors
part_labels: annotation # what the front/back map means: annotation (the paper's annotation rule, a
                        #   straight split across the mask's centroid square to the nose, as
                        #   nser.annotate labels real frames) | body (each pixel's surface point
                        #   against the plane across the car through its footprint centre;
                        #   docs/perception.md, "What front and back mean")
distractors: 0          # random primitive objects on the carpet (kept 0.9 m from the car)
camera_offset: [0.0, 0.0, 0.0]   # camera position in the drone body frame (m)
car:
  urdf: racecar/racecar.urdf     # from pybullet_data, or a path to your own URDF
  scale: 0.51                    # goal view about as wide as the authors' goal box (docs/design.md)
  yaw_deg: 0.0                   # the car's front points toward +x
target:                          # your own car from a mesh file instead of car.urdf (docs/user_scene.md)
  mesh: null                     # OBJ (+MTL, textures) | GLB/GLTF | STL | PLY; FBX: `assimp export car.fbx car.glb`
  length_m: null                 # the real car's length, front to back (m): the mesh is scaled to it
  front_axis: +x                 # the mesh axis toward the car's front: +x -x +y -y +z -z
  up_axis: +z                    # the mesh axis pointing up
  color: [0.75, 0.1, 0.1]        # RGB 0..1 for meshes without colours (STL, plain PLY)
  cache_dir: outputs/cache/meshes   # the mesh converted for pybullet (keyed by content + settings)
carpet:
  style: persian                 # shag | persian | stripes | checker
  seed: 0
floor:
  image: null                    # a photo of your carpet (or a list: one per twin, floor.pick / sim.seed) replaces carpet.style
  tile_m: null                   # metres (along x) one copy of the photo covers, tiled; null: one copy over room.carpet_size
  pick: null                     # index into a list of images; null: sim.seed
walls:
  image: null                    # an image (or a list) for the four walls
  tile_m: 2.0                    # metres one copy covers along the wall
  pick: null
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
# The start poses of docs/design.md (authors' Sphinx configs; +y is the car's left, yaw CCW from +x)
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
