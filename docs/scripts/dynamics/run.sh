#!/bin/bash
# usage: run.sh RUNS_PER_POSE TAG
cd /work/main
R=$1; TAG=$2
declare -A OV
OV[none]=""
OV[fixed150]="flight.latency.mode=fixed flight.latency.ms=150"
OV[lat0_200]="flight.latency.mode=fixed flight.latency.ms_range=[0,200]"
OV[random]="flight=random"
for name in none fixed150 lat0_200 random; do
  d=outputs/dynamics/${TAG}_${name}
  echo "$(date -u +%T) start $name" >> outputs/dynamics/${TAG}.log
  /usr/bin/time -f "%e s wall" nice -n 10 python -m nser.evaluate preset=quick eval.runs_per_pose=$R eval.progress=false ${OV[$name]} hydra.run.dir=$d >> outputs/dynamics/${TAG}.log 2>&1
  echo "$(date -u +%T) done $name rc=$?" >> outputs/dynamics/${TAG}.log
done
