#!/bin/bash
cd /work/main
while ! grep -q "done random" outputs/dynamics/smoke.log; do sleep 10; done
exec outputs/dynamics/run.sh 10 full
