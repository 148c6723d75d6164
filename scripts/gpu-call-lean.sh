#!/usr/bin/env bash
# A short device call (run there after scripts/gpu-build.sh here, carrying
# .gpu): the GPU tests, the sample's protocol and converged steady times with
# the clearance terms on and off for ./.gpu/engrave and .gpu/base/engrave,
# then `run --device gpu` and the repose sequence with the first. Logs to $OUT.
set -uo pipefail
export ENGRAVE_KERNEL_CACHE=/tmp/kc
O=${OUT:-gpu-out}; mkdir -p "$O"
a=./.gpu/engrave; b=.gpu/base/engrave
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader | tee "$O/card.txt"
timeout 150 ./.gpu/gpu-tests 2>&1 | tee "$O/tests.log" | tail -18
for e in $a $b; do for m in on off; do for tol in 1e-4 0; do
  echo "== $e collision $m tol $tol"
  timeout 40 $e bench --device gpu --sizes 1152x912 --backends spike --tol $tol --set "collision.mode=\"$m\"" 2>&1 | tail -1
done; done; done 2>&1 | tee "$O/bench.log"
rm -rf /tmp/rg; ( time timeout 60 $a run --device gpu --out /tmp/rg -q ) 2>&1 | grep real | tee "$O/run.log"
python3 -c "
import json; r=json.load(open('/tmp/rg/report.json')); t=r['time_s']
print({k: (round(v, 3) if isinstance(v, float) else v) for k, v in t.items() if k != 'per_file'})
print(r['iterations'], r['stop'], r['final_cost']); print(r['clearance'])" 2>&1 | tee -a "$O/run.log"
printf 'move 5 0 0\nsolve\nmove 5 0 0\nsolve\nmove -10 0 0\nsolve cold\nquit\n' |
  timeout 60 $a repose --device gpu --out /tmp/repose 2>&1 | tail -14 | tee "$O/repose.log"
