#!/bin/bash
# usage: outputs/cross_scene/eval.sh YOLO_WEIGHTS SPLITTER_CKPT TAG
# perceval of one YOLO + splitter on the in-domain val, the held-out scene (the val runs' specs;
# flight-envelope paths) and the Blender held-out frames, the four in parallel;
# outputs under outputs/cross_scene/perceval_TAG_<set>
set -u
W=$1; S=$2; T=$3
cd /work/main
for pair in indomain:outputs/cross_scene/indomain_val heldout_val:outputs/cross_scene/heldout_val \
            heldout_envelope:data/twin/heldout blender:outputs/second_renderer/heldout60/runs/heldout_blender; do
  name=${pair%%:*}; src=${pair#*:}
  [ -d "$src" ] || { echo "skip $name: no $src"; continue; }
  ( python -m nser.perceval perceval.source=$src perception.yolo_weights=$W \
    perception.splitter_checkpoint=$S perception.imgsz=640 perceval.progress=false \
    hydra.run.dir=outputs/cross_scene/perceval_${T}_$name > outputs/cross_scene/perceval_${T}_$name.log 2>&1
    echo "$name rc=$?"; grep "perception on" outputs/cross_scene/perceval_${T}_$name.log ) &
done
wait
