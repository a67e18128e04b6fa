"""How sure is YOLO of the car on the first frame of each flight of an evaluation?

A flight that never finds the car at its start hovers until the lost rule ends it, so the start
frame decides it. For each flight of ``EVAL_DIR`` (``python -m nser.evaluate``'s folder; its
resolved config gives the scene, camera and gimbal), the start frame is rendered again from the
flight's logged start pose, and YOLO (every instance above 0.05, at the flight's
``perception.imgsz``) is scored against the twin's true car mask: the car's confidence (the best
instance with mask IoU ≥ 0.3 with the car, 0 when none), the most confident instance's
confidence and its IoU with the car.

python docs/scripts/cross_scene/start_frames.py EVAL_DIR YOLO.pt OUT.json [POSE ...]
"""

import json
import sys
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from nser.core.io import atomic_write_text
from nser.perception.yolo import build_yolo, mask_iou
from nser.sim.twin import Twin

FLOOR = 0.05  # the lowest confidence kept
CAR_IOU = 0.3  # an instance this close to the car's mask is the car


def main() -> None:
    eval_dir, weights, out_path = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
    poses = set(sys.argv[4:])
    cfg = OmegaConf.to_container(OmegaConf.load(eval_dir / "resolved_config.yaml"), resolve=True)
    imgsz = int(cfg["perception"].get("imgsz") or 320)
    model = build_yolo(weights)
    rows = []
    with Twin(cfg["sim"], cfg["camera"]) as twin:
        twin.set_gimbal(float(cfg["flight"]["gimbal_deg"]))
        for f in sorted((eval_dir / "flights").glob("*.json")):
            flight = json.loads(f.read_text())
            if poses and flight["pose"] not in poses:
                continue
            s = flight["start"]
            frame = twin.render(s["x"], s["y"], float(cfg["drone"]["altitude"]), s["yaw"])
            car = frame.part > 0
            r = model.predict(
                frame.rgb[..., ::-1], imgsz=imgsz, conf=FLOOR, retina_masks=True, verbose=False
            )[0]
            confs = [] if r.boxes is None else r.boxes.conf.cpu().numpy().tolist()
            masks = [] if r.masks is None else [m.cpu().numpy() > 0.5 for m in r.masks.data]
            ious = [mask_iou(m, car) for m in masks]
            car_conf = max(
                (c for c, i in zip(confs, ious, strict=True) if i >= CAR_IOU), default=0.0
            )
            top = int(np.argmax(confs)) if confs else None
            rows.append(
                {
                    "flight": f.stem,
                    "status": flight.get("status"),
                    "success": flight.get("success"),
                    "car_pixels": int(car.sum()),
                    "car_confidence": float(car_conf),
                    "top_confidence": None if top is None else float(confs[top]),
                    "top_iou_with_car": None if top is None else float(ious[top]),
                }
            )
            print(json.dumps(rows[-1]), flush=True)
    atomic_write_text(
        out_path, json.dumps({"eval": str(eval_dir), "yolo": weights, "rows": rows}, indent=1)
    )


if __name__ == "__main__":
    main()
