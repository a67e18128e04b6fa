#!/bin/bash
# usage: docs/scripts/cross_scene/eval.sh YOLO_WEIGHTS SPLITTER_CKPT OUT_DIR NAME=SOURCE ...
# nser.perceval of one YOLO + splitter on each SOURCE (a run folder or a dataset root with runs/),
# two at a time; outputs under OUT_DIR/perceval_<NAME> (summary.json, worst_frames.png);
# PERCEVAL_ARGS="perception.conf=0.25" adds overrides
set -u
W=$1; S=$2; O=$3; shift 3
for pair in "$@"; do
  name=${pair%%=*}; src=${pair#*=}
  [ -d "$src" ] || { echo "skip $name: no $src"; continue; }
  ( python -m nser.perceval perceval.source="$src" perception.yolo_weights="$W" \
    perception.splitter_checkpoint="$S" perception.imgsz=640 perceval.progress=false ${PERCEVAL_ARGS:-} \
    hydra.run.dir="$O/perceval_$name" > "$O/perceval_$name.log" 2>&1
    echo "$name rc=$?"; grep "perception on" "$O/perceval_$name.log" ) &
  while [ "$(jobs -rp | wc -l)" -ge 2 ]; do sleep 1; done
done
wait
