#!/usr/bin/env bash
# One device call (run there after scripts/gpu-build.sh here, carrying .gpu,
# with the parent build stripped into .gpu/engrave-parent): GPU tests of this build (a 6-joint arm with a tool and a mount
# included), the sample's steady time A/B against the parent build
# (alternating), the UR5e job on the card against the CPU f64 path, and this
# build's main job end to end on the card.
set -uo pipefail
out=/tmp/gpu-out; mkdir -p "$out"; final=${OUT:-gpu-out}
export ENGRAVE_KERNEL_CACHE=/tmp/engrave-kernels
nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm --format=csv,noheader | tee "$out/card.txt"
timeout 200 ./.gpu/gpu-tests 2>&1 | tee "$out/tests.log"
robot=(--robot parts/robots/ur5e.urdf --tip flange --tool-offset 0,0,0.05,0,0,0 --pose=0.6,0,0.1,0,0,1.5707963267948966 --raster 288x228 --acceleration-limits 8 --jerk-limits 2000)
for d in gpu cpu; do
  ( time timeout 120 ./.gpu/engrave run --device $d "${robot[@]}" --out /tmp/ur-$d ) 2>&1 | tail -12 | tee "$out/ur5e-$d.log"
done
python3 - <<'PY' 2>&1 | tee "$out/ur5e-compare.log"
import json
g = json.load(open('/tmp/ur-gpu/report.json')); c = json.load(open('/tmp/ur-cpu/report.json'))
print('final cost gpu', g['final_cost'], 'cpu', c['final_cost'], 'rel', abs(g['final_cost'] - c['final_cost']) / c['final_cost'])
print('tracking gpu', json.dumps(g['verdict']['tracking']), '\ntracking cpu', json.dumps(c['verdict']['tracking']))
print('backends', g['backend'], c['backend'], 'solve s', g['time_s']['solve'], c['time_s']['solve'])
PY
for i in 1 2; do
  for b in parent new; do
    bin=./.gpu/engrave; [ $b = parent ] && bin=./.gpu/engrave-parent
    echo "== $b $i" | tee -a "$out/ab.log"
    timeout 60 $bin bench --device gpu --sizes 1152x912 --backends spike --json "$out/bench-$b-$i.json" 2>&1 | tail -3 | tee -a "$out/ab.log"
  done
done
( time timeout 120 ./.gpu/engrave run --device gpu --out /tmp/run-gpu ) 2>&1 | tail -12 | tee "$out/run.log"
tar czf "$final/all.tgz" -C "$out" .
