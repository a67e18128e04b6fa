"""CPU time (process_time) per twin frame for the user-scene features, 640x360 (loaded machine)."""

import json
import math
import time

import numpy as np
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from nser.sim.twin import Twin

F = "outputs/user_scene/files"
M = [f"sim.target.mesh={F}/toy_car.glb", "sim.target.length_m=0.45", "sim.target.front_axis=-y"]
L = [f"sim.floor.image={F}/floor.png", "sim.floor.tile_m=1.0"]
C = [f"camera.calibration={F}/cam.yaml"]
cases = {
    "default": [],
    "mesh": M,
    "floor_photo": L,
    "calibration": C,
    "mesh+floor+calib": M + L + C,
    "twin_random": ["sim=twin_random"],
}
out = {}
for name, ov in cases.items():
    with initialize_config_dir(config_dir="/work/main/conf", version_base="1.3"):
        c = compose(config_name="generate", overrides=ov)
    sim, cam = (
        OmegaConf.to_container(c.sim, resolve=True),
        OmegaConf.to_container(c.camera, resolve=True),
    )
    for q in ("low", "high"):
        t0 = time.process_time()
        tw = Twin(sim, cam, quality=q)
        build = time.process_time() - t0
        g = (-1.12, 0.0, 1.1, 0.0)
        tw.render(*g)
        t0 = time.process_time()
        n = 15
        for i in range(n):
            tw.render(g[0], g[1], g[2], 0.01 * math.sin(i))
        per = (time.process_time() - t0) / n
        fr = tw.render(*g)
        v, u = np.nonzero(fr.mask)
        out[f"{name}/{q}"] = {
            "build_cpu_s": round(build, 2),
            "frame_cpu_ms": round(per * 1000, 1),
            "goal_box_px": [int(u.max() - u.min() + 1), int(v.max() - v.min() + 1)],
        }
        print(name, q, out[f"{name}/{q}"], flush=True)
        tw.close()
json.dump(out, open("outputs/user_scene/measure_cpu.json", "w"), indent=1)
