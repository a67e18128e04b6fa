"""The oracle teacher's keypoints under two label meanings of the same frames.

For two generated datasets of the same frames (e.g. ``sim.part_labels=body`` and the default
``annotation``), counts the frames where ``keypoints_from_parts`` gives the same four keypoints
from both part maps, and lists the others with their order rule and whether a frame edge cuts
the car.

python docs/scripts/cross_scene/label_keypoints.py RUNS_A RUNS_B      # two <dataset>/runs folders
"""

import sys
from pathlib import Path

import cv2
import numpy as np
from yolo_parts import cut_by_edge

from nser.geometry.obb import keypoints_from_parts


def main() -> None:
    a_root, b_root = map(Path, sys.argv[1:3])
    same, other = 0, []
    for pa_path in sorted(a_root.glob("*/parts/*.png")):
        pa = cv2.imread(str(pa_path), cv2.IMREAD_UNCHANGED)
        pb = cv2.imread(str(b_root / pa_path.relative_to(a_root)), cv2.IMREAD_UNCHANGED)
        if pb is None or not np.array_equal(pa > 0, pb > 0):
            raise SystemExit(f"{pa_path}: the other dataset has no such frame or another car mask")
        ka, kb = keypoints_from_parts(pa), keypoints_from_parts(pb)
        if ka is None or kb is None:
            continue
        if np.array_equal(np.asarray(ka.points), np.asarray(kb.points)):
            same += 1
        else:
            name = f"{pa_path.parent.parent.name}/{pa_path.stem}"
            other.append((name, ka.rule.value, kb.rule.value, cut_by_edge(pa > 0)))
    print(f"frames with keypoints: {same + len(other)}; the same keypoints: {same}")
    for name, ra, rb, cut in other:
        print(f"  {name}: order {ra} / {rb}, car cut by a frame edge: {cut}")


if __name__ == "__main__":
    main()
