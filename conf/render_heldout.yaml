# python -m nser.render_heldout: held-out frames of the twin's scene rendered by Blender Cycles
# (a second engine; training never sees them), written as one run folder with ground truth.
# Needs Blender's bpy in its own environment (it pins numpy < 2): see docs/second_renderer.md.
defaults:
  - sim: twin
  - camera: anafi
  - drone: anafi
  - _self_
  - preset: default        # after _self_: a preset overrides this file; the command line overrides both
  - override hydra/job_logging: nser

render_heldout:
  name: heldout_blender    # the run folder: <dir>/runs/<name>
  python: null             # interpreter with bpy, or a blender executable; null: $NSER_BLENDER_PYTHON,
                           #   this interpreter if it has bpy, or `blender` on the PATH
  frames: 60
  paths: 12                # approach paths from jittered start poses round the car to the goal
  seed: 7
  gimbal_deg: 45
  altitude: null           # m; null: drone.altitude (the flight altitude)
  altitude_std: 0.05       # m, per frame
  quality: high            # twin quality whose textures (resolution) are used
  carpet: procedural       # procedural (Blender texture nodes: a carpet training never saw) | twin (the twin's / the user's floor image)
  carpet_colors: [[0.42, 0.24, 0.18], [0.16, 0.19, 0.27], [0.62, 0.55, 0.42]]   # sRGB 0–1
  light_power_w: 150       # ceiling area light at the twin's light position (soft shadows)
  light_size_m: 0.5
  sky_strength: 0.35       # uniform fill light from the world
  sky_color: [0.8, 0.85, 1.0]
  samples: 8               # Cycles samples a pixel (adaptive)
  denoise: true            # OpenImageDenoise
  max_bounces: 4
  threads: 0               # CPU threads; 0: all cores
  view_transform: Standard # Standard | AgX | Filmic (Blender colour management)
  exposure: 0.0
  image_format: jpg
  jpeg_quality: 95
  compare_twin: true       # the twin renders the same poses: GT agreement (twin_agreement.json) and
  sheet_frames: 3          #   a picture of this many frames side by side (twin_vs_blender.png)

hydra:
  run:
    dir: data/heldout/${render_heldout.name}
  job:
    chdir: false
