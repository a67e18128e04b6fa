# Domain randomisation of scenes and sensor (nser/sim/randomize.py, nser/sim/appearance.py).
# One scene draw per twin from sim.seed and carpet.seed; python -m nser.generate gives every run
# its own carpet seed here (as with generate.randomize_carpet=true), so its own scene.
# Per frame: the sensor effects under appearance.random (seeded by the view).
defaults:
  - twin
  - _self_
name: twin_random
target:
  # one target per twin (drawn): the racecar and the 48 procedural training cars of
  # `python -m nser.sim.cars` (data/training_cars/cars.yaml); the others become distractors
  mesh:
    - urdf
    - {mesh: data/training_cars/car_00.glb, length_m: 0.2901}  # sedan, exposed
    - {mesh: data/training_cars/car_01.glb, length_m: 0.2636}  # hatchback
    - {mesh: data/training_cars/car_02.glb, length_m: 0.3982}  # estate, exposed
    - {mesh: data/training_cars/car_03.glb, length_m: 0.3502}  # suv
    - {mesh: data/training_cars/car_04.glb, length_m: 0.4106}  # pickup, exposed
    - {mesh: data/training_cars/car_05.glb, length_m: 0.3723}  # sports, exposed
    - {mesh: data/training_cars/car_06.glb, length_m: 0.3065}  # van, exposed
    - {mesh: data/training_cars/car_07.glb, length_m: 0.3824}  # sedan
    - {mesh: data/training_cars/car_08.glb, length_m: 0.2538}  # hatchback, exposed
    - {mesh: data/training_cars/car_09.glb, length_m: 0.3966}  # estate
    - {mesh: data/training_cars/car_10.glb, length_m: 0.3092}  # suv
    - {mesh: data/training_cars/car_11.glb, length_m: 0.419}  # pickup, exposed
    - {mesh: data/training_cars/car_12.glb, length_m: 0.2824}  # sports
    - {mesh: data/training_cars/car_13.glb, length_m: 0.3514}  # van, exposed
    - {mesh: data/training_cars/car_14.glb, length_m: 0.3208}  # sedan, exposed
    - {mesh: data/training_cars/car_15.glb, length_m: 0.2418}  # hatchback
    - {mesh: data/training_cars/car_16.glb, length_m: 0.3172}  # estate
    - {mesh: data/training_cars/car_17.glb, length_m: 0.3631}  # suv, exposed
    - {mesh: data/training_cars/car_18.glb, length_m: 0.3604}  # pickup, exposed
    - {mesh: data/training_cars/car_19.glb, length_m: 0.3084}  # sports, exposed
    - {mesh: data/training_cars/car_20.glb, length_m: 0.4131}  # van, exposed
    - {mesh: data/training_cars/car_21.glb, length_m: 0.3898}  # sedan, exposed
    - {mesh: data/training_cars/car_22.glb, length_m: 0.3108}  # hatchback, exposed
    - {mesh: data/training_cars/car_23.glb, length_m: 0.3899}  # estate
    - {mesh: data/training_cars/car_24.glb, length_m: 0.351}  # suv, exposed
    - {mesh: data/training_cars/car_25.glb, length_m: 0.3922}  # pickup, exposed
    - {mesh: data/training_cars/car_26.glb, length_m: 0.3544}  # sports
    - {mesh: data/training_cars/car_27.glb, length_m: 0.3429}  # van, exposed
    - {mesh: data/training_cars/car_28.glb, length_m: 0.3578}  # sedan, exposed
    - {mesh: data/training_cars/car_29.glb, length_m: 0.3219}  # hatchback, exposed
    - {mesh: data/training_cars/car_30.glb, length_m: 0.3833}  # estate, exposed
    - {mesh: data/training_cars/car_31.glb, length_m: 0.3015}  # suv
    - {mesh: data/training_cars/car_32.glb, length_m: 0.4198}  # pickup
    - {mesh: data/training_cars/car_33.glb, length_m: 0.3369}  # sports, exposed
    - {mesh: data/training_cars/car_34.glb, length_m: 0.3568}  # van, exposed
    - {mesh: data/training_cars/car_35.glb, length_m: 0.2881}  # sedan
    - {mesh: data/training_cars/car_36.glb, length_m: 0.2908}  # hatchback, exposed
    - {mesh: data/training_cars/car_37.glb, length_m: 0.3576}  # estate
    - {mesh: data/training_cars/car_38.glb, length_m: 0.2981}  # suv, exposed
    - {mesh: data/training_cars/car_39.glb, length_m: 0.3459}  # pickup, exposed
    - {mesh: data/training_cars/car_40.glb, length_m: 0.3173}  # sports, exposed
    - {mesh: data/training_cars/car_41.glb, length_m: 0.3446}  # van
    - {mesh: data/training_cars/car_42.glb, length_m: 0.312}  # sedan, exposed
    - {mesh: data/training_cars/car_43.glb, length_m: 0.2464}  # hatchback
    - {mesh: data/training_cars/car_44.glb, length_m: 0.3136}  # estate, exposed
    - {mesh: data/training_cars/car_45.glb, length_m: 0.3566}  # suv
    - {mesh: data/training_cars/car_46.glb, length_m: 0.3459}  # pickup, exposed
    - {mesh: data/training_cars/car_47.glb, length_m: 0.2873}  # sports
randomize:
  floor: [procedural, cars, images]   # floor sources: the carpet styles, a busy rug of cartoon cars, floor_images
  floor_images: []                    # photos to draw from (images is skipped while empty)
  cars_tile_m: [0.8, 2.0]             # metres one copy of the cartoon-car rug covers
  image_tile_m: [1.0, 2.5]
  light:
    azimuth_deg: [0, 360]             # direction toward the light
    elevation_deg: [40, 90]
    ambient: [0.4, 0.75]
    diffuse: [0.2, 0.6]
    tint: [[0.85, 1.15], [0.97, 1.03], [0.8, 1.15]]   # light colour per channel (warm to cool)
  distractors: [0, 6]                 # primitive objects (boxes, cylinders, spheres)
  distractor_cars: [0, 4]             # car-like meshes that are not the target (other target meshes, the toy car)
  distractor_scale: [0.6, 1.4]        # their size relative to their mesh
  floor_mats: [0, 12]                 # flat mats and rugs on the floor, mostly dark (not the target)
  mat_side_m: [0.15, 0.7]             # their sides, metres
  target_hue_deg: [-25, 25]           # the target's colour within bounds
  target_brightness: [0.75, 1.25]
appearance:
  random:                             # per frame (albumentations)
    brightness: 0.2                   # ± fraction (exposure)
    contrast: 0.2
    gamma: [80, 125]                  # percent
    white_balance: 0.08               # ± per-channel gain
    noise_std: [0, 8]                 # grey levels
    motion_blur: {p: 0.3, limit: 7}   # probability, kernel up to 7 px
    jpeg_quality: [45, 95]
