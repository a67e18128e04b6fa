"""A picture sheet of the procedural training cars in the twin, seen from the goal pose and a side.

python docs/scripts/cross_scene/cars_sheet.py [CARS_YAML] [OUT.png]
(defaults: data/training_cars/cars.yaml, docs/img/training_cars.jpg); the last tile is the
held-out car (conf/sim/heldout.yaml), which training never sees."""

import math
import sys

import cv2
import numpy as np
import yaml
from omegaconf import OmegaConf

from nser.sim.twin import Twin

src = sys.argv[1] if len(sys.argv) > 1 else "data/training_cars/cars.yaml"
out = sys.argv[2] if len(sys.argv) > 2 else "docs/img/training_cars.jpg"
sim = OmegaConf.to_container(OmegaConf.load("conf/sim/twin.yaml"), resolve=True)
cam = OmegaConf.to_container(OmegaConf.load("conf/camera/anafi.yaml"), resolve=True)
held = OmegaConf.to_container(OmegaConf.load("conf/sim/heldout.yaml"), resolve=True)["target"]
n = int(sys.argv[3]) if len(sys.argv) > 3 else 17
entries = yaml.safe_load(open(src))[:n] + [{"mesh": held["mesh"], "length_m": held["length_m"]}]
tiles = []
for e in entries:
    s = dict(sim, target={**sim["target"], **e})
    with Twin(s, cam, quality="high") as t:
        views = []
        for x, y, yaw in ((-1.12, 0.0, 0.0), (-0.2, 0.9, -math.pi / 2)):
            f = t.render(x, y, 1.1, yaw)
            h, w = f.rgb.shape[:2]
            views.append(f.rgb[h // 4 : 3 * h // 4, w // 4 : 3 * w // 4])
    tile = np.concatenate(views, 1)
    cv2.putText(tile, e["mesh"].split("/")[-1], (6, 18), 0, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    tiles.append(tile)
cols = 3
while len(tiles) % cols:
    tiles.append(np.zeros_like(tiles[0]))
rows = [np.concatenate(tiles[i : i + cols], 1) for i in range(0, len(tiles), cols)]
sheet = np.concatenate(rows, 0)
sheet = cv2.resize(sheet, None, fx=0.6, fy=0.6, interpolation=cv2.INTER_AREA)
cv2.imwrite(out, cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 85])
print(out, sheet.shape)
