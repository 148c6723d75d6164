#!/usr/bin/env bash
# A/B of two builds on the GPU machine, in one call: this build's GPU tests,
# the sample's steady time (spike, 1152x912, 32 LM iterations) of both builds
# alternating, the same 144x114 job with both builds on every backend
# (program, joints and picture compared byte for byte), and this build's main
# job end to end. Here: scripts/gpu-build.sh, then copy the other build's
# stripped binary to .gpu/engrave-parent; there: scripts/gpu-ab.sh.
set -uo pipefail
out=${OUT:-gpu-out}; mkdir -p "$out"
export ENGRAVE_KERNEL_CACHE=/tmp/engrave-kernels
nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm --format=csv,noheader | tee "$out/card.txt"
timeout 150 ./.gpu/gpu-tests 2>&1 | tee "$out/tests.log"
for i in 1 2; do
  for b in parent new; do
    bin=./.gpu/engrave; [ $b = parent ] && bin=./.gpu/engrave-parent
    echo "== $b $i" | tee -a "$out/ab.log"
    timeout 60 $bin bench --device gpu --sizes 1152x912 --backends spike --json "$out/bench-$b-$i.json" 2>&1 | tee -a "$out/ab.log"
  done
done
# The same job on the card with both builds: the same bytes (the kernels' arithmetic is unchanged).
for b in parent new; do
  bin=./.gpu/engrave; [ $b = parent ] && bin=./.gpu/engrave-parent
  for backend in spike direct pcg; do
    timeout 60 $bin run --device gpu --backend $backend --raster 144x114 --out /tmp/ab-$b-$backend -q 2>&1 | tail -2
  done
done
for backend in spike direct pcg; do
  for f in program.npy joints.npy excitation.png; do
    cmp -s /tmp/ab-parent-$backend/$f /tmp/ab-new-$backend/$f && echo "same $backend $f" || echo "DIFFERENT $backend $f"
  done
done 2>&1 | tee "$out/same-on-gpu.log"
( time timeout 90 ./.gpu/engrave run --device gpu --out /tmp/run-gpu -q ) 2>&1 | tee "$out/run.log"
python3 -c "import json; r=json.load(open('/tmp/run-gpu/report.json')); print({k: r['time_s'][k] for k in r['time_s']}, r['iterations'], r['metrics']['image']['pos_err_mm'])" 2>&1 | tee -a "$out/run.log"
