#!/usr/bin/env bash
# One device call for the main job's speed (run there after scripts/gpu-build.sh
# here, carrying .gpu): the GPU tests, then `run --device gpu` on the sample
# ROUNDS (default 3) times alternating with a second build (ENGRAVE_B, default
# .gpu/base/engrave), each run's report.json time_s and clearance printed and
# kept, the kernels' steady times (scripts/gpu-call-speed.sh bench) and the
# repose sequence. Results to $OUT (run.log, tests.log, repose.log, report-*.json).
set -uo pipefail
[ "$PWD" = /work/main ] || { mkdir -p /work; ln -sfn "$PWD" /work/main; }
export ENGRAVE_KERNEL_CACHE=/tmp/kc
O=${OUT:-gpu-out}; mkdir -p "$O"
a=./.gpu/engrave; b=${ENGRAVE_B:-.gpu/base/engrave}
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader | tee "$O/card.txt"
for e in $a $b; do timeout 60 $e run --device gpu --raster 96x76 --out /tmp/warm -q; done
timeout 240 ./.gpu/gpu-tests 2>&1 | tee "$O/tests.log" | tail -22
for i in $(seq 1 "${ROUNDS:-3}"); do
  for e in $a $b; do
    rm -rf /tmp/rg; echo "== $e $i"
    ( time timeout 60 $e run --device gpu --out /tmp/rg -q ) 2>&1 | grep real
    python3 -c "
import json; r=json.load(open('/tmp/rg/report.json')); t=r['time_s']
print({k: (round(v, 3) if isinstance(v, float) else v) for k, v in t.items() if k != 'per_file'})
print(r['clearance']); print('iterations', r['iterations'], r['stop'], r['final_cost']); g=r['gpu']; print('approaches_s', g.get('approaches_s'), 'cold_s', g.get('cold_s'))"
    cp /tmp/rg/report.json "$O/report-$(echo $e | tr / _)-$i.json"
  done
done 2>&1 | tee "$O/run.log"
# The first run of a part: no cached distance field.
rm -rf /tmp/rg; echo "== $a, empty field cache" | tee -a "$O/run.log"
( time ENGRAVE_FIELD_CACHE=/tmp/fields-empty timeout 60 $a run --device gpu --out /tmp/rg -q ) 2>&1 | grep real | tee -a "$O/run.log"
python3 -c "import json; print(json.load(open('/tmp/rg/report.json'))['time_s'])" | tee -a "$O/run.log"
ENGRAVE_B=$b LABEL_B=b timeout 200 bash scripts/gpu-call-speed.sh bench > "$O/bench-stage.log" 2>&1
grep -E "==|steady|iterations|ms" /tmp/gpu-out/bench.log | head -60 | tee "$O/bench.log"
for e in $a $b; do
  echo "== $e" | tee -a "$O/repose.log"
  printf 'move 5 0 0\nsolve\nmove 5 0 0\nsolve\nmove -10 0 0\nsolve cold\nquit\n' |
    timeout 90 $e repose --device gpu --out /tmp/repose 2>&1 | tail -14 | tee -a "$O/repose.log"
done
