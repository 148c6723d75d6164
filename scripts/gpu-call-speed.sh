#!/usr/bin/env bash
# Device calls for the speed issue (run there after scripts/gpu-build.sh here,
# carrying .gpu): the sample at 1152x912 on the card, most important first.
#   [ENGRAVE_B=bin GPU_TESTS_B=bin] scripts/gpu-call-speed.sh [stage]...
# Stages (default: tests bench run ab profile bench2 clearance):
#   tests      the GPU tests of ./.gpu/gpu-tests
#   bench      protocol and converged steady times, clearance terms on and off
#              (ENGRAVE_B, a second build, alternates with ./.gpu/engrave;
#              LABEL_B names it)
#   run        `run --device gpu` end to end twice, warm re-solves in repose
#   ab         the 288x228 sample through both builds and the CPU (position
#              max, 8 LM iterations), then ENGRAVE_B's GPU tests (GPU_TESTS_B)
#   profile    each kernel's time (ncu) in the first two LM iterations
#   bench2     a second pass of `bench`
#   clearance  the 288x228 clamp on the GPU against the CPU f64 path
#   sass       the segment kernels' SASS from the kernel cache, with an opcode
#              histogram per kernel (KERNELS: a regex of kernel names)
#   detail     ncu's full set for the first launch of each KERNELS kernel
# Results go to $OUT/all.tgz, rewritten after every stage.
set -uo pipefail
out=/tmp/gpu-out; mkdir -p "$out"; final=${OUT:-gpu-out}; mkdir -p "$final"
export ENGRAVE_KERNEL_CACHE=/tmp/engrave-kernels
e=./.gpu/engrave
save() { tar czf "$final/all.tgz" -C "$out" . ; }
# LABEL_B names the second build in the logs and files (default b).
builds=(a); [ -n "${ENGRAVE_B:-}" ] && builds=(a "${LABEL_B:-b}")
binary() { [ "$1" = a ] && echo "$e" || echo "$ENGRAVE_B"; }
bench_pass() {
  for b in "${builds[@]}"; do
    for mode in on off; do
      for tol in 0 1e-4; do
        echo "== build $b pass $1 collision $mode tol $tol" | tee -a "$out/bench.log"
        timeout 60 "$(binary $b)" bench --device gpu --sizes 1152x912 --backends spike --tol $tol \
          --set "collision.mode=\"$mode\"" --json "$out/bench-$b-$mode-$tol-$1.json" 2>&1 | tail -4 | tee -a "$out/bench.log"
      done
    done
  done
}
profile() {
  timeout 100 ncu --clock-control none --metrics gpu__time_duration.sum,launch__registers_per_thread \
    --csv -c 60 $e bench --device gpu --sizes 1152x912 --backends spike --iters 2 --repeats 1 --warmups 0 \
    --set "collision.mode=\"$1\"" --json /tmp/profile.json > "$out/profile-$1.csv" 2>&1
}
nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm --format=csv,noheader | tee "$out/card.txt"
stages=("$@"); [ ${#stages[@]} -eq 0 ] && stages=(tests bench run ab profile bench2 clearance)
for stage in "${stages[@]}"; do
  case $stage in
    tests) timeout 200 ./.gpu/gpu-tests 2>&1 | tee "$out/tests.log" | tail -30 ;;
    bench) bench_pass 1 ;;
    bench2) bench_pass 2 ;;
    run)
      for b in "${builds[@]}"; do
        for i in 1 2; do
          echo "== build $b run $i" | tee -a "$out/run.log"
          ( time timeout 90 "$(binary $b)" run --device gpu --out /tmp/run-gpu -q ) 2>&1 | tail -5 | tee -a "$out/run.log"
          python3 -c "import json; r=json.load(open('/tmp/run-gpu/report.json')); print(r['time_s'], r['iterations'], r.get('stop'))" 2>&1 | tee -a "$out/run.log"
        done
      done
      for b in "${builds[@]}"; do
        echo "== build $b" | tee -a "$out/repose.log"
        printf 'move 5 0 0\nsolve\nmove 5 0 0\nsolve\nmove -10 0 0\nsolve cold\nquit\n' |
          timeout 90 "$(binary $b)" repose --device gpu --out /tmp/repose 2>&1 | tail -30 | tee -a "$out/repose.log"
      done ;;
    ab)
      for b in "${builds[@]}" cpu; do
        bin=$(binary $b); dev=gpu; [ $b = cpu ] && { bin=$e; dev=cpu; }
        for backend in spike direct; do
          echo "== build $b $backend" | tee -a "$out/ab.log"
          timeout 60 $bin bench --device $dev --sizes 288x228 --backends $backend --iters 8 --repeats 3 --warmups 1 \
            --json "$out/ab-$b-$backend.json" 2>&1 | tail -2 | tee -a "$out/ab.log"
          [ $b = cpu ] && break
        done
      done
      [ -n "${GPU_TESTS_B:-}" ] && timeout 200 "$GPU_TESTS_B" 2>&1 | tee "$out/tests-b.log" | tail -30 ;;
    profile) profile on; profile off ;;
    sass)
      for b in "${builds[@]}"; do
        cache=/tmp/kernels-$b
        ENGRAVE_KERNEL_CACHE=$cache timeout 60 "$(binary $b)" bench --device gpu --sizes 288x228 --backends spike \
          --iters 2 --repeats 1 --warmups 0 --json /tmp/s.json >/dev/null 2>&1
        for f in "$cache"/*.cubin; do
          for k in $(cuobjdump -symbols "$f" 2>/dev/null | grep -oE "${KERNELS:-factor_segments|solve_segments}" | sort -u); do
            cuobjdump -sass -fun "$k" "$f" > "$out/sass-$b-$k.txt" 2>&1
            grep -oE '^ +/\*[0-9a-f]+\*/ +[@!P0-9 ]*[A-Z][A-Z0-9_.]+' "$out/sass-$b-$k.txt" | awk '{print $NF}' |
              sort | uniq -c | sort -rn > "$out/sass-$b-$k-ops.txt"
            echo "== build $b $k ($(wc -l < "$out/sass-$b-$k.txt") lines)"; head -30 "$out/sass-$b-$k-ops.txt"
          done
        done
      done 2>&1 | tee "$out/sass.log" ;;
    detail)
      for b in "${builds[@]}"; do
        timeout 300 ncu --clock-control none --set full -k "regex:${KERNELS:-factor_segments}" -c 1 \
          "$(binary $b)" bench --device gpu --sizes 1152x912 --backends spike --iters 1 --repeats 1 --warmups 0 \
          --set 'collision.mode="off"' --json /tmp/detail.json > "$out/detail-$b.txt" 2>&1
        echo "== build $b"; grep -E "Duration|Registers|Achieved Occupancy|Issue Slots Busy|Executed Ipc A" "$out/detail-$b.txt"
      done 2>&1 | tee "$out/detail.log" ;;
  esac
  save
done
