"""How far a student's fast paths are from its fp32 torch commands, frame by frame.

    python docs/scripts/latency/student_agreement.py CKPT OUT.json 'IMAGES_GLOB' [MAX_FRAMES]

For each frame of IMAGES_GLOB (RGB frames as the flights record them, e.g. the teacher flights'
images/), the de-normalised command before rounding and the integer PCMD of: torch fp32 (the
reference), torch fp32 with Winograd convolutions, onnxruntime fp32, OpenVINO fp32 and bf16, and
torch bf16. Writes, per path, the largest and mean absolute difference to the reference (PCMD
percent) and the share of frames whose rounded PCMD equals the reference's on every axis.
"""

from __future__ import annotations

import glob
import json
import sys
from pathlib import Path

import cv2
import numpy as np


def main(ckpt: str, out: str, pattern: str, max_frames: int = 400) -> dict:
    from nser.deploy.onnx import OnnxStudent, export_student_onnx
    from nser.flight.student_controller import load_student

    files = sorted(glob.glob(pattern))
    if not files:
        raise SystemExit(f"no frames match {pattern}")
    files = files[:: max(1, len(files) // max_frames)][:max_frames]
    frames = [cv2.cvtColor(cv2.imread(f), cv2.COLOR_BGR2RGB) for f in files]

    def torch_path(precision: str, conv: str = "direct"):
        m = load_student(ckpt)
        m.set_inference_precision(precision, conv)
        return m

    onnx_path = export_student_onnx(load_student(ckpt), Path(out).with_suffix(".onnx"))
    paths = {
        "torch_fp32": torch_path("fp32"),
        "torch_fp32_winograd": torch_path("fp32", "winograd"),
        "onnxruntime_fp32": OnnxStudent(onnx_path, runtime="onnx", precision="fp32"),
        "openvino_fp32": OnnxStudent(onnx_path, runtime="openvino", precision="fp32"),
        "openvino_bf16": OnnxStudent(onnx_path, runtime="openvino", precision="bf16"),
        "torch_bf16": torch_path("bf16"),
    }
    raw = {
        k: np.array([p.predict_pcmd(f, rounded=False) for f in frames]) for k, p in paths.items()
    }
    pcmd = {k: np.array([p.predict_pcmd(f) for f in frames]) for k, p in paths.items()}
    ref_raw, ref_pcmd = raw["torch_fp32"], pcmd["torch_fp32"]
    doc = {
        "checkpoint": ckpt,
        "frames": len(frames),
        "source": pattern,
        "paths": {
            k: {
                "max_abs_diff_pcmd": float(np.abs(raw[k] - ref_raw).max()),
                "mean_abs_diff_pcmd": float(np.abs(raw[k] - ref_raw).mean()),
                "same_pcmd_rate": float(np.mean(np.all(pcmd[k] == ref_pcmd, axis=1))),
                "max_pcmd_step": int(np.abs(pcmd[k] - ref_pcmd).max()),
            }
            for k in paths
        },
    }
    Path(out).write_text(json.dumps(doc, indent=2))
    return doc


if __name__ == "__main__":
    args = sys.argv[1:]
    if len(args) not in (3, 4):
        raise SystemExit(__doc__)
    print(json.dumps(main(*args[:3], *(int(a) for a in args[3:])), indent=2))
