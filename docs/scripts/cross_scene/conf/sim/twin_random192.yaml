# sim=twin_random with the racecar and 192 procedural cars instead of 48 (docs/results.md):
# the cars from `python -m nser.sim.cars outputs/s30/cars192 --n 192` (the first 48 are those of
# data/training_cars); use with 'hydra.searchpath=[file://docs/scripts/cross_scene/conf]'.
name: twin_random192
renderer: tiny
quality: low
seed: 0
distractors: 0
camera_offset:
- 0.0
- 0.0
- 0.0
car:
  urdf: racecar/racecar.urdf
  scale: 0.51
  yaw_deg: 0.0
target:
  mesh:
  - urdf
  - mesh: outputs/s30/cars192/car_00.glb
    length_m: 0.2901
  - mesh: outputs/s30/cars192/car_01.glb
    length_m: 0.2636
  - mesh: outputs/s30/cars192/car_02.glb
    length_m: 0.3982
  - mesh: outputs/s30/cars192/car_03.glb
    length_m: 0.3502
  - mesh: outputs/s30/cars192/car_04.glb
    length_m: 0.4106
  - mesh: outputs/s30/cars192/car_05.glb
    length_m: 0.3723
  - mesh: outputs/s30/cars192/car_06.glb
    length_m: 0.3065
  - mesh: outputs/s30/cars192/car_07.glb
    length_m: 0.3824
  - mesh: outputs/s30/cars192/car_08.glb
    length_m: 0.2538
  - mesh: outputs/s30/cars192/car_09.glb
    length_m: 0.3966
  - mesh: outputs/s30/cars192/car_10.glb
    length_m: 0.3092
  - mesh: outputs/s30/cars192/car_11.glb
    length_m: 0.419
  - mesh: outputs/s30/cars192/car_12.glb
    length_m: 0.2824
  - mesh: outputs/s30/cars192/car_13.glb
    length_m: 0.3514
  - mesh: outputs/s30/cars192/car_14.glb
    length_m: 0.3208
  - mesh: outputs/s30/cars192/car_15.glb
    length_m: 0.2418
  - mesh: outputs/s30/cars192/car_16.glb
    length_m: 0.3172
  - mesh: outputs/s30/cars192/car_17.glb
    length_m: 0.3631
  - mesh: outputs/s30/cars192/car_18.glb
    length_m: 0.3604
  - mesh: outputs/s30/cars192/car_19.glb
    length_m: 0.3084
  - mesh: outputs/s30/cars192/car_20.glb
    length_m: 0.4131
  - mesh: outputs/s30/cars192/car_21.glb
    length_m: 0.3898
  - mesh: outputs/s30/cars192/car_22.glb
    length_m: 0.3108
  - mesh: outputs/s30/cars192/car_23.glb
    length_m: 0.3899
  - mesh: outputs/s30/cars192/car_24.glb
    length_m: 0.351
  - mesh: outputs/s30/cars192/car_25.glb
    length_m: 0.3922
  - mesh: outputs/s30/cars192/car_26.glb
    length_m: 0.3544
  - mesh: outputs/s30/cars192/car_27.glb
    length_m: 0.3429
  - mesh: outputs/s30/cars192/car_28.glb
    length_m: 0.3578
  - mesh: outputs/s30/cars192/car_29.glb
    length_m: 0.3219
  - mesh: outputs/s30/cars192/car_30.glb
    length_m: 0.3833
  - mesh: outputs/s30/cars192/car_31.glb
    length_m: 0.3015
  - mesh: outputs/s30/cars192/car_32.glb
    length_m: 0.4198
  - mesh: outputs/s30/cars192/car_33.glb
    length_m: 0.3369
  - mesh: outputs/s30/cars192/car_34.glb
    length_m: 0.3568
  - mesh: outputs/s30/cars192/car_35.glb
    length_m: 0.2881
  - mesh: outputs/s30/cars192/car_36.glb
    length_m: 0.2908
  - mesh: outputs/s30/cars192/car_37.glb
    length_m: 0.3576
  - mesh: outputs/s30/cars192/car_38.glb
    length_m: 0.2981
  - mesh: outputs/s30/cars192/car_39.glb
    length_m: 0.3459
  - mesh: outputs/s30/cars192/car_40.glb
    length_m: 0.3173
  - mesh: outputs/s30/cars192/car_41.glb
    length_m: 0.3446
  - mesh: outputs/s30/cars192/car_42.glb
    length_m: 0.312
  - mesh: outputs/s30/cars192/car_43.glb
    length_m: 0.2464
  - mesh: outputs/s30/cars192/car_44.glb
    length_m: 0.3136
  - mesh: outputs/s30/cars192/car_45.glb
    length_m: 0.3566
  - mesh: outputs/s30/cars192/car_46.glb
    length_m: 0.3459
  - mesh: outputs/s30/cars192/car_47.glb
    length_m: 0.2873
  - mesh: outputs/s30/cars192/car_48.glb
    length_m: 0.3511
  - mesh: outputs/s30/cars192/car_49.glb
    length_m: 0.371
  - mesh: outputs/s30/cars192/car_50.glb
    length_m: 0.2507
  - mesh: outputs/s30/cars192/car_51.glb
    length_m: 0.3116
  - mesh: outputs/s30/cars192/car_52.glb
    length_m: 0.3133
  - mesh: outputs/s30/cars192/car_53.glb
    length_m: 0.3254
  - mesh: outputs/s30/cars192/car_54.glb
    length_m: 0.2807
  - mesh: outputs/s30/cars192/car_55.glb
    length_m: 0.3575
  - mesh: outputs/s30/cars192/car_56.glb
    length_m: 0.3438
  - mesh: outputs/s30/cars192/car_57.glb
    length_m: 0.2436
  - mesh: outputs/s30/cars192/car_58.glb
    length_m: 0.3063
  - mesh: outputs/s30/cars192/car_59.glb
    length_m: 0.308
  - mesh: outputs/s30/cars192/car_60.glb
    length_m: 0.3888
  - mesh: outputs/s30/cars192/car_61.glb
    length_m: 0.3417
  - mesh: outputs/s30/cars192/car_62.glb
    length_m: 0.3856
  - mesh: outputs/s30/cars192/car_63.glb
    length_m: 0.3473
  - mesh: outputs/s30/cars192/car_64.glb
    length_m: 0.2661
  - mesh: outputs/s30/cars192/car_65.glb
    length_m: 0.3687
  - mesh: outputs/s30/cars192/car_66.glb
    length_m: 0.2967
  - mesh: outputs/s30/cars192/car_67.glb
    length_m: 0.3335
  - mesh: outputs/s30/cars192/car_68.glb
    length_m: 0.3019
  - mesh: outputs/s30/cars192/car_69.glb
    length_m: 0.3604
  - mesh: outputs/s30/cars192/car_70.glb
    length_m: 0.3218
  - mesh: outputs/s30/cars192/car_71.glb
    length_m: 0.3245
  - mesh: outputs/s30/cars192/car_72.glb
    length_m: 0.3061
  - mesh: outputs/s30/cars192/car_73.glb
    length_m: 0.3503
  - mesh: outputs/s30/cars192/car_74.glb
    length_m: 0.3572
  - mesh: outputs/s30/cars192/car_75.glb
    length_m: 0.3782
  - mesh: outputs/s30/cars192/car_76.glb
    length_m: 0.3715
  - mesh: outputs/s30/cars192/car_77.glb
    length_m: 0.2847
  - mesh: outputs/s30/cars192/car_78.glb
    length_m: 0.2917
  - mesh: outputs/s30/cars192/car_79.glb
    length_m: 0.3322
  - mesh: outputs/s30/cars192/car_80.glb
    length_m: 0.3336
  - mesh: outputs/s30/cars192/car_81.glb
    length_m: 0.329
  - mesh: outputs/s30/cars192/car_82.glb
    length_m: 0.3081
  - mesh: outputs/s30/cars192/car_83.glb
    length_m: 0.3887
  - mesh: outputs/s30/cars192/car_84.glb
    length_m: 0.3118
  - mesh: outputs/s30/cars192/car_85.glb
    length_m: 0.2912
  - mesh: outputs/s30/cars192/car_86.glb
    length_m: 0.3248
  - mesh: outputs/s30/cars192/car_87.glb
    length_m: 0.3779
  - mesh: outputs/s30/cars192/car_88.glb
    length_m: 0.4015
  - mesh: outputs/s30/cars192/car_89.glb
    length_m: 0.371
  - mesh: outputs/s30/cars192/car_90.glb
    length_m: 0.4008
  - mesh: outputs/s30/cars192/car_91.glb
    length_m: 0.3721
  - mesh: outputs/s30/cars192/car_92.glb
    length_m: 0.24
  - mesh: outputs/s30/cars192/car_93.glb
    length_m: 0.3725
  - mesh: outputs/s30/cars192/car_94.glb
    length_m: 0.3844
  - mesh: outputs/s30/cars192/car_95.glb
    length_m: 0.3923
  - mesh: outputs/s30/cars192/car_96.glb
    length_m: 0.3614
  - mesh: outputs/s30/cars192/car_97.glb
    length_m: 0.3515
  - mesh: outputs/s30/cars192/car_98.glb
    length_m: 0.3855
  - mesh: outputs/s30/cars192/car_99.glb
    length_m: 0.3097
  - mesh: outputs/s30/cars192/car_100.glb
    length_m: 0.3251
  - mesh: outputs/s30/cars192/car_101.glb
    length_m: 0.2893
  - mesh: outputs/s30/cars192/car_102.glb
    length_m: 0.4028
  - mesh: outputs/s30/cars192/car_103.glb
    length_m: 0.2859
  - mesh: outputs/s30/cars192/car_104.glb
    length_m: 0.3214
  - mesh: outputs/s30/cars192/car_105.glb
    length_m: 0.3124
  - mesh: outputs/s30/cars192/car_106.glb
    length_m: 0.2501
  - mesh: outputs/s30/cars192/car_107.glb
    length_m: 0.3023
  - mesh: outputs/s30/cars192/car_108.glb
    length_m: 0.3034
  - mesh: outputs/s30/cars192/car_109.glb
    length_m: 0.3446
  - mesh: outputs/s30/cars192/car_110.glb
    length_m: 0.3014
  - mesh: outputs/s30/cars192/car_111.glb
    length_m: 0.3018
  - mesh: outputs/s30/cars192/car_112.glb
    length_m: 0.3999
  - mesh: outputs/s30/cars192/car_113.glb
    length_m: 0.2639
  - mesh: outputs/s30/cars192/car_114.glb
    length_m: 0.3775
  - mesh: outputs/s30/cars192/car_115.glb
    length_m: 0.3453
  - mesh: outputs/s30/cars192/car_116.glb
    length_m: 0.3835
  - mesh: outputs/s30/cars192/car_117.glb
    length_m: 0.3326
  - mesh: outputs/s30/cars192/car_118.glb
    length_m: 0.3635
  - mesh: outputs/s30/cars192/car_119.glb
    length_m: 0.3585
  - mesh: outputs/s30/cars192/car_120.glb
    length_m: 0.2817
  - mesh: outputs/s30/cars192/car_121.glb
    length_m: 0.3807
  - mesh: outputs/s30/cars192/car_122.glb
    length_m: 0.295
  - mesh: outputs/s30/cars192/car_123.glb
    length_m: 0.3336
  - mesh: outputs/s30/cars192/car_124.glb
    length_m: 0.3077
  - mesh: outputs/s30/cars192/car_125.glb
    length_m: 0.3576
  - mesh: outputs/s30/cars192/car_126.glb
    length_m: 0.3499
  - mesh: outputs/s30/cars192/car_127.glb
    length_m: 0.3054
  - mesh: outputs/s30/cars192/car_128.glb
    length_m: 0.3919
  - mesh: outputs/s30/cars192/car_129.glb
    length_m: 0.35
  - mesh: outputs/s30/cars192/car_130.glb
    length_m: 0.4126
  - mesh: outputs/s30/cars192/car_131.glb
    length_m: 0.3132
  - mesh: outputs/s30/cars192/car_132.glb
    length_m: 0.3447
  - mesh: outputs/s30/cars192/car_133.glb
    length_m: 0.3587
  - mesh: outputs/s30/cars192/car_134.glb
    length_m: 0.3025
  - mesh: outputs/s30/cars192/car_135.glb
    length_m: 0.3547
  - mesh: outputs/s30/cars192/car_136.glb
    length_m: 0.3197
  - mesh: outputs/s30/cars192/car_137.glb
    length_m: 0.3735
  - mesh: outputs/s30/cars192/car_138.glb
    length_m: 0.3165
  - mesh: outputs/s30/cars192/car_139.glb
    length_m: 0.3721
  - mesh: outputs/s30/cars192/car_140.glb
    length_m: 0.3662
  - mesh: outputs/s30/cars192/car_141.glb
    length_m: 0.3111
  - mesh: outputs/s30/cars192/car_142.glb
    length_m: 0.3155
  - mesh: outputs/s30/cars192/car_143.glb
    length_m: 0.3901
  - mesh: outputs/s30/cars192/car_144.glb
    length_m: 0.3473
  - mesh: outputs/s30/cars192/car_145.glb
    length_m: 0.3721
  - mesh: outputs/s30/cars192/car_146.glb
    length_m: 0.313
  - mesh: outputs/s30/cars192/car_147.glb
    length_m: 0.3947
  - mesh: outputs/s30/cars192/car_148.glb
    length_m: 0.3006
  - mesh: outputs/s30/cars192/car_149.glb
    length_m: 0.367
  - mesh: outputs/s30/cars192/car_150.glb
    length_m: 0.349
  - mesh: outputs/s30/cars192/car_151.glb
    length_m: 0.4065
  - mesh: outputs/s30/cars192/car_152.glb
    length_m: 0.3615
  - mesh: outputs/s30/cars192/car_153.glb
    length_m: 0.3059
  - mesh: outputs/s30/cars192/car_154.glb
    length_m: 0.369
  - mesh: outputs/s30/cars192/car_155.glb
    length_m: 0.2845
  - mesh: outputs/s30/cars192/car_156.glb
    length_m: 0.3989
  - mesh: outputs/s30/cars192/car_157.glb
    length_m: 0.3064
  - mesh: outputs/s30/cars192/car_158.glb
    length_m: 0.3481
  - mesh: outputs/s30/cars192/car_159.glb
    length_m: 0.3186
  - mesh: outputs/s30/cars192/car_160.glb
    length_m: 0.3279
  - mesh: outputs/s30/cars192/car_161.glb
    length_m: 0.3341
  - mesh: outputs/s30/cars192/car_162.glb
    length_m: 0.3001
  - mesh: outputs/s30/cars192/car_163.glb
    length_m: 0.3361
  - mesh: outputs/s30/cars192/car_164.glb
    length_m: 0.3599
  - mesh: outputs/s30/cars192/car_165.glb
    length_m: 0.3491
  - mesh: outputs/s30/cars192/car_166.glb
    length_m: 0.3464
  - mesh: outputs/s30/cars192/car_167.glb
    length_m: 0.3562
  - mesh: outputs/s30/cars192/car_168.glb
    length_m: 0.3831
  - mesh: outputs/s30/cars192/car_169.glb
    length_m: 0.2888
  - mesh: outputs/s30/cars192/car_170.glb
    length_m: 0.346
  - mesh: outputs/s30/cars192/car_171.glb
    length_m: 0.2864
  - mesh: outputs/s30/cars192/car_172.glb
    length_m: 0.3684
  - mesh: outputs/s30/cars192/car_173.glb
    length_m: 0.3759
  - mesh: outputs/s30/cars192/car_174.glb
    length_m: 0.3204
  - mesh: outputs/s30/cars192/car_175.glb
    length_m: 0.3748
  - mesh: outputs/s30/cars192/car_176.glb
    length_m: 0.266
  - mesh: outputs/s30/cars192/car_177.glb
    length_m: 0.3768
  - mesh: outputs/s30/cars192/car_178.glb
    length_m: 0.3615
  - mesh: outputs/s30/cars192/car_179.glb
    length_m: 0.3246
  - mesh: outputs/s30/cars192/car_180.glb
    length_m: 0.3697
  - mesh: outputs/s30/cars192/car_181.glb
    length_m: 0.3455
  - mesh: outputs/s30/cars192/car_182.glb
    length_m: 0.3224
  - mesh: outputs/s30/cars192/car_183.glb
    length_m: 0.3067
  - mesh: outputs/s30/cars192/car_184.glb
    length_m: 0.3486
  - mesh: outputs/s30/cars192/car_185.glb
    length_m: 0.3451
  - mesh: outputs/s30/cars192/car_186.glb
    length_m: 0.4028
  - mesh: outputs/s30/cars192/car_187.glb
    length_m: 0.3215
  - mesh: outputs/s30/cars192/car_188.glb
    length_m: 0.3473
  - mesh: outputs/s30/cars192/car_189.glb
    length_m: 0.3092
  - mesh: outputs/s30/cars192/car_190.glb
    length_m: 0.3214
  - mesh: outputs/s30/cars192/car_191.glb
    length_m: 0.3296
  length_m: null
  front_axis: +x
  up_axis: +z
  color:
  - 0.75
  - 0.1
  - 0.1
  cache_dir: outputs/cache/meshes
carpet:
  style: persian
  seed: 0
floor:
  image: null
  tile_m: null
  pick: null
walls:
  image: null
  tile_m: 2.0
  pick: null
room:
  carpet_size:
  - 5.0
  - 4.0
  size:
  - 9.0
  - 8.0
  height: 3.0
qualities:
  low:
    supersample: 1
    texture_ppm: 100
    interpolation: nearest
    floor_shadow: 0.0
    lighting:
      shadow: 0
      ambient: 0.65
      diffuse: 0.35
      specular: 0.0
      direction:
      - 0.3
      - -0.4
      - 1.0
      position:
      - 0.3
      - -0.4
      - 2.8
  high:
    supersample: 2
    texture_ppm: 240
    interpolation: linear
    floor_shadow: 0.45
    lighting:
      shadow: 1
      ambient: 0.45
      diffuse: 0.65
      specular: 0.15
      direction:
      - 0.3
      - -0.4
      - 1.0
      position:
      - 0.3
      - -0.4
      - 2.8
poses:
  up_left:
    x: 1.0
    'y': 1.0
    yaw_deg: -135
  up_right:
    x: 1.0
    'y': -1.0
    yaw_deg: 135
  front_left:
    x: 1.5
    'y': 0.3
    yaw_deg: -166
  front_right:
    x: 1.5
    'y': -0.3
    yaw_deg: 166
  left:
    x: 0.0
    'y': 1.0
    yaw_deg: -90
  right:
    x: 0.0
    'y': -1.0
    yaw_deg: 90
  down_left:
    x: -1.0
    'y': 1.0
    yaw_deg: -45
  down_right:
    x: -1.0
    'y': -1.0
    yaw_deg: 45
goal:
  x: -1.12
  'y': 0.0
  yaw_deg: 0.0
jitter:
  pos_std: 0.05
  yaw_std_deg: 3.0
randomize:
  floor:
  - procedural
  - cars
  - images
  floor_images: []
  cars_tile_m:
  - 0.8
  - 2.0
  image_tile_m:
  - 1.0
  - 2.5
  light:
    azimuth_deg:
    - 0
    - 360
    elevation_deg:
    - 40
    - 90
    ambient:
    - 0.4
    - 0.75
    diffuse:
    - 0.2
    - 0.6
    tint:
    - - 0.85
      - 1.15
    - - 0.97
      - 1.03
    - - 0.8
      - 1.15
  distractors:
  - 0
  - 6
  distractor_cars:
  - 0
  - 4
  distractor_scale:
  - 0.6
  - 1.4
  target_hue_deg:
  - -25
  - 25
  target_brightness:
  - 0.75
  - 1.25
appearance:
  random:
    brightness: 0.2
    contrast: 0.2
    gamma:
    - 80
    - 125
    white_balance: 0.08
    noise_std:
    - 0
    - 8
    motion_blur:
      p: 0.3
      limit: 7
    jpeg_quality:
    - 45
    - 95
