#!/usr/bin/env bash
# On the GPU machine, from the repository root, after scripts/gpu-build.sh
# here: the GPU test set and the benchmarks of issues 4 and 6. Logs go to
# $OUT (the device tool's result folder) or ./gpu-out. Each command is
# time-boxed and `all` runs the stages most important first, so a short
# device lease still returns the main numbers.
#   [ENGRAVE=bin GPU_TESTS=bin] scripts/gpu-check.sh [quick|tests|spike|repose|horizons|pcgcap|backends|profile120|batches|ceilings|resources|profile|stalls|nvrtc|sanitize|all]...
set -uo pipefail
out=${OUT:-gpu-out}
mkdir -p "$out"
export ENGRAVE_KERNEL_CACHE=${ENGRAVE_KERNEL_CACHE:-/tmp/engrave-kernels}
nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm --format=csv,noheader | tee -a "$out/card.txt"
e=${ENGRAVE:-./.gpu/engrave}
status=0
run() { local limit=$1 log=$2; shift 2; timeout "$limit" "$@" 2>&1 | tee -a "$out/$log" || status=1; }
sweep() { run "$@" --device gpu --iters 16 --repeats 5 --warmups 1 --sizes 1152x912; }
stages=("$@")
[ ${#stages[@]} -eq 0 ] || [ "${stages[0]}" = all ] &&
  stages=(tests spike repose horizons backends batches ceilings profile)
for stage in "${stages[@]}"; do
  case $stage in
    quick)
      # The headline figures in about two minutes, for short leases: the sweep at
      # T = 120, 960, 7680 (B = 4) for every backend, pcg capped at 20 steps, the sample.
      sweep 40 sweep.log $e bench --horizons 120,960,7680 --batches 4 --backends spike,pcg,direct \
        --json "$out/sweep-quick.json"
      sweep 15 sweep.log $e bench --horizons 120,960 --batches 4 --backends pcg --cg-steps 20 \
        --json "$out/sweep-quick-pcg20.json"
      run 20 bench.log $e bench --device gpu --sizes 1152x912 --backends spike --json "$out/bench-spike.json" ;;
    tests)
      # 120 s: direct at 288x228 walks 36 k blocks in sequence per LM iteration.
      run 120 tests.log ${GPU_TESTS:-./.gpu/gpu-tests} ;;
    spike)
      # First-ever compile (empty cache), then the sample at 1152x912, 32 LM iterations, B = 1.
      rm -rf "$ENGRAVE_KERNEL_CACHE"
      run 50 bench.log $e bench --device gpu --sizes 1152x912 --backends spike --json "$out/bench-spike.json" ;;
    repose)
      # Warm re-solves after a 5 mm move and a 2 degree turn of the sample, each with a cold solve of the
      # same pose; then search-pose, 16 candidates at 288x228, against the best one alone.
      printf 'move 5 0 0\nsolve cold\nmove -5 0 0\nrotate z 2\nsolve cold\nquit\n' |
        run 60 repose.log $e repose --device gpu -q --out /tmp/repose
      run 45 repose.log $e search-pose --device gpu --raster 288x228 --dx=-5,5 --dy=-5,5 --dz=-5,5 --dyaw=-2,2 \
        --compare-single --out /tmp/search -q ;;
    horizons)
      # The reference paper's protocol for its sweeps: 16 LM iterations, steady state.
      sweep 45 sweep.log $e bench --horizons 120,960,7680,61440 --batches 4 --backends spike,pcg,direct \
        --json "$out/sweep-horizon.json" ;;
    pcgcap)
      # pcg capped at 20 CG steps per LM iteration (the sweeps' other figures: --cg-steps 100).
      sweep 45 sweep.log $e bench --horizons 120,960,7680,61440 --batches 4 --backends pcg --cg-steps 20 \
        --json "$out/sweep-horizon-pcg20.json"
      run 45 bench.log $e bench --device gpu --sizes 1152x912 --backends pcg --cg-steps 20 --repeats 3 --warmups 1 \
        --json "$out/bench-pcg20.json" ;;
    backends)
      # pcg (fewer replays: it is slower) and direct on one trajectory (serial: 2 iterations, per-iteration
      # figure); the per-frame baseline, linear in T, on a 61440-frame window (x 17.6 for the program);
      # spike with the band in f32 (what f64 buys).
      run 45 bench.log $e bench --device gpu --sizes 1152x912 --backends pcg --repeats 3 --warmups 1 --json "$out/bench-pcg.json"
      run 30 bench.log $e bench --device gpu --sizes 1152x912 --backends direct --iters 2 --repeats 1 --warmups 0 --json "$out/bench-direct.json"
      run 40 bench.log $e bench --device gpu --iters 16 --repeats 1 --warmups 0 --sizes 1152x912 --horizons 61440 --batches 1 --backends perframe --json "$out/bench-perframe.json"
      run 30 bench.log $e bench --device gpu --sizes 1152x912 --backends spike --gpu-precision f32 --json "$out/bench-spike-f32.json" ;;
    batches)
      sweep 60 sweep.log $e bench --horizons 120,960 --batches 1,16,64,256 --backends spike,pcg,direct \
        --json "$out/sweep-batch.json" ;;
    ceilings)
      run 25 card.txt python3 scripts/card-ceilings.py ;;
    resources)
      # Registers, spills and shared memory of every kernel of the sample's specialization (7 joints,
      # 2 frames per block, 2 stencils).
      for module in lm segments pcg; do
        PYTHONPATH=scripts python3 -c 'import sys, kernel_source; sys.stdout.write(kernel_source.module_source(sys.argv[1]))' \
          "$module" > "/tmp/$module.cu"
        run 60 resources.log nvcc --cubin -arch=sm_90 -Xptxas -v -o /dev/null "/tmp/$module.cu"
      done ;;
    profile)
      # Each kernel's time in the first LM iteration of the sample (ncu).
      run 120 profile.log ncu --clock-control none --metrics gpu__time_duration.sum,launch__registers_per_thread \
        --csv -c 40 $e bench --device gpu --sizes 1152x912 --backends spike --iters 2 --repeats 1 --warmups 0 \
        --json /tmp/profile.json ;;
    profile120)
      # Each kernel's time in the first LM iterations at T = 120, B = 4, per backend (ncu).
      for backend in spike direct pcg; do
        run 90 profile120.log ncu --clock-control none --metrics gpu__time_duration.sum --csv -c 60 \
          $e bench --device gpu --sizes 1152x912 --horizons 120 --batches 4 --backends $backend --iters 2 \
          --repeats 1 --warmups 0 --json /tmp/profile.json
      done ;;
    stalls)
      # Where kernels stall (ncu sections + per-SASS-line samples, packed in stalls.tgz): the sample's
      # first-level segment kernels, a deep level's factor (level 4) and the per-frame systems
      # (throughput), and direct at T = 120, B = 4 (one team per trajectory: latency).
      sample="--sizes 1152x912 --backends spike"
      short="--sizes 1152x912 --horizons 120 --batches 4 --backends direct"
      # STALLS="kernel skip sample|short;..." picks other launches.
      IFS=';' read -ra picks <<< "${STALLS:-factor_segments 0 sample;factor_segments 4 sample;solve_segments 8 sample;frame_systems 0 sample;factor_segments 0 short;solve_segments 0 short}"
      for k in "${picks[@]}"; do
        set -- $k
        name="stalls-$1-$2-$3"
        run 150 "$name.log" ncu --clock-control none -k "regex:^$1\$" --launch-skip "$2" -c 1 \
          --section SpeedOfLight --section Occupancy --section LaunchStats --section WarpStateStats \
          --section SchedulerStats --section InstructionStats --section MemoryWorkloadAnalysis \
          --section ComputeWorkloadAnalysis --section SourceCounters --import-source yes -f -o "/tmp/$name" \
          $e bench --device gpu ${!3} --iters 1 --repeats 1 --warmups 0 --json /tmp/p.json
        ncu -i "/tmp/$name.ncu-rep" --page details > "/tmp/$name-details.txt" 2>&1
        ncu -i "/tmp/$name.ncu-rep" --page source --csv --print-source sass > "/tmp/$name-sass.csv" 2>&1
      done
      tar czf "$out/stalls.tgz" -C /tmp $(cd /tmp && ls stalls-*-details.txt stalls-*-sass.csv) \
        -C "$out" $(cd "$out" && ls stalls-*.log) && rm -f "$out"/stalls-*.log ;;
    nvrtc)
      # NVRTC per module on this machine's cores, with and without --split-compile=0.
      run 90 nvrtc.log python3 scripts/nvrtc-time.py ;;
    sanitize)
      # compute-sanitizer's memcheck, initcheck (device reads of memory never written) and racecheck
      # (shared memory) on a small sample, every backend, two LM iterations.
      sanitizer=$(command -v compute-sanitizer || ls /usr/local/cuda*/bin/compute-sanitizer 2>/dev/null | head -1)
      for tool in memcheck initcheck racecheck; do
        for backend in spike direct pcg; do
          run 60 sanitize.log "$sanitizer" --tool $tool --error-exitcode 9 --print-limit 20 \
            $e bench --device gpu --sizes 48x36 --backends $backend --iters 2 --repeats 1 --warmups 0 --json /tmp/s.json
        done
      done ;;
    *) echo "unknown stage $stage (quick, tests, spike, repose, horizons, pcgcap, backends, profile120, batches, ceilings, resources, profile, stalls, nvrtc, sanitize, all)"; exit 2 ;;
  esac
done
exit $status
