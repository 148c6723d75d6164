#!/usr/bin/env bash
# On the GPU machine, from the repository root, after scripts/gpu-build.sh
# here: the GPU test set, then the benchmarks of issue 4. Logs go to $OUT
# (the device tool's result folder) or ./gpu-out.
#   scripts/gpu-check.sh [tests|bench|sweep|all]...
set -uo pipefail
out=${OUT:-gpu-out}
mkdir -p "$out"
export ENGRAVE_KERNEL_CACHE=${ENGRAVE_KERNEL_CACHE:-/tmp/engrave-kernels}
nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm --format=csv,noheader | tee -a "$out/card.txt"
status=0
for stage in "${@:-all}"; do
  case $stage in
    tests|all)
      ./.gpu/gpu-tests 2>&1 | tee "$out/tests.log" || status=1 ;;&
    bench|all)
      python3 scripts/card-ceilings.py 2>&1 | tee -a "$out/card.txt"
      # Cold compile, then the sample at 1152x912 on every backend (direct B = 1 runs 2 iterations: it is serial).
      rm -rf "$ENGRAVE_KERNEL_CACHE"
      ./.gpu/engrave bench --device gpu --sizes 1152x912 --backends spike,pcg,perframe --json "$out/bench.json" 2>&1 | tee "$out/bench.log" || status=1
      ./.gpu/engrave bench --device gpu --sizes 1152x912 --backends direct --iters 2 --repeats 1 --warmups 0 --json "$out/bench-direct.json" 2>&1 | tee -a "$out/bench.log" || status=1 ;;&
    sweep|all)
      # The reference paper's protocol for its sweeps: 16 LM iterations.
      ./.gpu/engrave bench --device gpu --iters 16 --sizes 1152x912 --horizons 120,960,7680,61440 --batches 4 --backends spike,pcg,direct --json "$out/sweep-horizon.json" 2>&1 | tee "$out/sweep.log" || status=1
      ./.gpu/engrave bench --device gpu --iters 16 --sizes 1152x912 --horizons 120,960 --batches 1,16,64,256 --backends spike,pcg,direct --json "$out/sweep-batch.json" 2>&1 | tee -a "$out/sweep.log" || status=1 ;;
    tests|bench) ;;
    *) echo "unknown stage $stage (tests, bench, sweep, all)"; exit 2 ;;
  esac
done
exit $status
