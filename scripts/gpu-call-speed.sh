#!/usr/bin/env bash
# One device call for the speed issue (run there after scripts/gpu-build.sh
# here, carrying .gpu): the sample at 1152x912 on the card, most important
# first: protocol and converged steady times with and without the clamp's
# clearance terms, `run --device gpu` end to end, warm re-solves in repose,
# each kernel's time (ncu) in the first LM iterations, then the GPU tests and
# the 288x228 clamp against the CPU f64 path. ENGRAVE_B picks a second build
# to A/B (alternating) against ./.gpu/engrave. QUICK=1 (for a call with
# little device time left): the tests, one pass of the bench, `run`, repose.
set -uo pipefail
out=/tmp/gpu-out; mkdir -p "$out"; final=${OUT:-gpu-out}
export ENGRAVE_KERNEL_CACHE=/tmp/engrave-kernels
e=./.gpu/engrave
save() { tar czf "$final/all.tgz" -C "$out" . ; }
nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm --format=csv,noheader | tee "$out/card.txt"
timeout 200 ./.gpu/gpu-tests 2>&1 | tail -30 | tee "$out/tests.log"
save
builds=(a); [ -n "${ENGRAVE_B:-}" ] && builds=(a b)
passes="1 2"; [ -n "${QUICK:-}" ] && passes=1
for i in $passes; do
  for b in "${builds[@]}"; do
    bin=$e; [ $b = b ] && bin=$ENGRAVE_B
    for mode in on off; do
      for tol in 0 1e-4; do
        echo "== build $b run $i collision $mode tol $tol" | tee -a "$out/bench.log"
        timeout 60 $bin bench --device gpu --sizes 1152x912 --backends spike --tol $tol --set "collision.mode=\"$mode\"" \
          --json "$out/bench-$b-$mode-$tol-$i.json" 2>&1 | tail -4 | tee -a "$out/bench.log"
      done
    done
  done
done
save
for i in $passes; do
  ( time timeout 90 $e run --device gpu --out /tmp/run-gpu -q ) 2>&1 | tail -5 | tee -a "$out/run.log"
  python3 -c "import json; r=json.load(open('/tmp/run-gpu/report.json')); print(r['time_s'], r['iterations'], r.get('stop'), r['verdict']['tracking'] if 'verdict' in r else '')" 2>&1 | tee -a "$out/run.log"
done
printf 'move 5 0 0\nsolve\nmove 5 0 0\nsolve\nmove -10 0 0\nsolve cold\nquit\n' |
  timeout 90 $e repose --device gpu --out /tmp/repose 2>&1 | tail -30 | tee "$out/repose.log"
save
[ -n "${QUICK:-}" ] && exit 0
timeout 100 ncu --clock-control none --metrics gpu__time_duration.sum,launch__registers_per_thread \
  --csv -c 60 $e bench --device gpu --sizes 1152x912 --backends spike --iters 2 --repeats 1 --warmups 0 \
  --json /tmp/profile.json > "$out/profile.csv" 2>&1
timeout 100 ncu --clock-control none --metrics gpu__time_duration.sum,launch__registers_per_thread \
  --csv -c 60 $e bench --device gpu --sizes 1152x912 --backends spike --iters 2 --repeats 1 --warmups 0 \
  --set 'collision.mode="off"' --json /tmp/profile.json > "$out/profile-off.csv" 2>&1
save
for d in gpu cpu; do
  ( time timeout 100 $e solve --device $d --raster 288x228 --out /tmp/clr-$d ) 2>&1 | tail -6 | tee "$out/clearance-$d.log"
done
python3 - <<'PY' 2>&1 | tee "$out/compare.log"
import json
g = json.load(open('/tmp/clr-gpu/report.json')); c = json.load(open('/tmp/clr-cpu/report.json'))
print('final cost gpu', g['final_cost'], 'cpu', c['final_cost'], 'rel', abs(g['final_cost'] - c['final_cost']) / c['final_cost'])
print('clearance gpu', g.get('clearance'), '\ncpu', c.get('clearance'))
PY
save
