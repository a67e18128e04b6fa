# A held-out scene for cross-scene perception tests: nothing in it is seen by sim=twin_random
# training. Its files come from `python -m nser.sim.heldout` (data/heldout_scene/: a rounded green
# hatchback, not the racecar target nor the boxy toy-car distractor; a wooden plank floor, not a
# procedural carpet nor a cartoon-car rug; its dark mats are of a kind that twin_random's
# floor_mats lays, though not of its floors or colours). The light is just outside twin_random's ranges
# (ambient 0.4–0.75 → 0.36, diffuse 0.2–0.6 → 0.65, elevation 40–90° → 35°, tint R 0.85–1.15 →
# 1.18, G 0.97–1.03 → 0.94, B 0.8–1.15 → 0.76). Guide and figures: docs/results.md.
defaults:
  - twin
  - _self_
name: heldout
distractors: 3                     # primitive objects, as training has
target:
  mesh: data/heldout_scene/car.glb
  length_m: 0.30                   # goal view about the size of the paper's car (47×67 px)
  front_axis: +x
  up_axis: +z
floor:
  image: data/heldout_scene/floor.png
  tile_m: 1.6                      # a 1.6 m run of planks per copy
qualities:
  low:
    lighting: {shadow: 0, ambient: 0.36, diffuse: 0.65, specular: 0.0, direction: [-0.71, 0.41, 0.57], position: [-3.2, 1.9, 2.8], tint: [1.18, 0.94, 0.76]}
  high:
    lighting: {shadow: 1, ambient: 0.36, diffuse: 0.65, specular: 0.15, direction: [-0.71, 0.41, 0.57], position: [-3.2, 1.9, 2.8], tint: [1.18, 0.94, 0.76]}
appearance:
  noise_std: 4.0                   # a fixed, mild sensor noise (inside training's 0–8)
