#!/usr/bin/env bash
# One device call for collision clearance (run there after scripts/gpu-build.sh
# here, carrying .gpu, with the parent build stripped into .gpu/engrave-parent):
# the GPU tests (the clearance and 6-joint tests among them), the sample at
# 288x228 with its clamp on the card against the CPU f64 path (final cost,
# minimum clearance), the UR5e job card against CPU, and the steady protocol
# time at 1152x912 with and without the collision terms, alternating with the
# parent build (which has none), in one warm machine.
set -uo pipefail
out=/tmp/gpu-out; mkdir -p "$out"; final=${OUT:-gpu-out}
export ENGRAVE_KERNEL_CACHE=/tmp/engrave-kernels
nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm --format=csv,noheader | tee "$out/card.txt"
timeout 240 ./.gpu/gpu-tests 2>&1 | tail -40 | tee "$out/tests.log"
for d in gpu cpu; do
  ( time timeout 150 ./.gpu/engrave solve --device $d --raster 288x228 --out /tmp/clr-$d ) 2>&1 | tail -8 | tee "$out/clearance-$d.log"
done
robot=(--robot parts/robots/ur5e.urdf --tip flange --tool-offset 0,0,0.05,0,0,0 --pose=0.6,0,0.1,0,0,1.5707963267948966 --raster 288x228 --acceleration-limits 8 --jerk-limits 2000)
for d in gpu cpu; do
  ( time timeout 120 ./.gpu/engrave solve --device $d "${robot[@]}" --out /tmp/ur-$d ) 2>&1 | tail -6 | tee "$out/ur5e-$d.log"
done
python3 - <<'PY' 2>&1 | tee "$out/compare.log"
import json
for name in ['clr', 'ur']:
    try:
        g = json.load(open(f'/tmp/{name}-gpu/report.json')); c = json.load(open(f'/tmp/{name}-cpu/report.json'))
    except Exception as e:
        print(name, 'missing', e); continue
    print(name, 'final cost gpu', g['final_cost'], 'cpu', c['final_cost'], 'rel', abs(g['final_cost'] - c['final_cost']) / c['final_cost'])
    if g.get('clearance') and c.get('clearance'):
        print(name, 'min clearance gpu', g['clearance']['min_m'], 'cpu', c['clearance']['min_m'], 'diff mm', 1e3 * abs(g['clearance']['min_m'] - c['clearance']['min_m']), g['clearance']['pair'], c['clearance']['pair'])
        print(name, 'deepest inside a margin gpu', g['clearance']['inside_m'], g['clearance']['inside_pair'], 'cpu', c['clearance']['inside_m'], c['clearance']['inside_pair'])
    print(name, 'tracking gpu', g['verdict']['tracking']['outside'], 'cpu', c['verdict']['tracking']['outside'], 'solve s', g['time_s']['solve'], c['time_s']['solve'])
PY
for i in 1 2; do
  for b in parent off on; do
    bin=./.gpu/engrave; set_=(--set 'collision.mode="on"')
    [ $b = parent ] && { bin=./.gpu/engrave-parent; set_=(); }
    [ $b = off ] && set_=(--set 'collision.mode="off"')
    echo "== $b $i" | tee -a "$out/ab.log"
    timeout 90 $bin bench --device gpu --sizes 1152x912 --backends spike "${set_[@]}" --json "$out/bench-$b-$i.json" 2>&1 | tail -3 | tee -a "$out/ab.log"
  done
done
tar czf "$final/all.tgz" -C "$out" .
