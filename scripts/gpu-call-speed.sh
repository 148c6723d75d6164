#!/usr/bin/env bash
# Device calls for the speed issue (run there after scripts/gpu-build.sh here,
# carrying .gpu): the sample at 1152x912 on the card, most important first.
#   [ENGRAVE_B=bin GPU_TESTS_B=bin] scripts/gpu-call-speed.sh [stage]...
# Stages (default: tests bench run ab profile bench2 clearance):
#   tests      the GPU tests of ./.gpu/gpu-tests
#   bench      protocol and converged steady times, clearance terms on and off
#              (ENGRAVE_B, a second build, alternates with ./.gpu/engrave)
#   run        `run --device gpu` end to end twice, warm re-solves in repose
#   ab         the 288x228 sample through both builds and the CPU (position
#              max, 8 LM iterations), then ENGRAVE_B's GPU tests (GPU_TESTS_B)
#   profile    each kernel's time (ncu) in the first two LM iterations
#   bench2     a second pass of `bench`
#   clearance  the 288x228 clamp on the GPU against the CPU f64 path
# Results go to $OUT/all.tgz, rewritten after every stage.
set -uo pipefail
out=/tmp/gpu-out; mkdir -p "$out"; final=${OUT:-gpu-out}; mkdir -p "$final"
export ENGRAVE_KERNEL_CACHE=/tmp/engrave-kernels
e=./.gpu/engrave
save() { tar czf "$final/all.tgz" -C "$out" . ; }
builds=(a); [ -n "${ENGRAVE_B:-}" ] && builds=(a b)
binary() { [ "$1" = b ] && echo "$ENGRAVE_B" || echo "$e"; }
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
      for i in 1 2; do
        ( time timeout 90 $e run --device gpu --out /tmp/run-gpu -q ) 2>&1 | tail -5 | tee -a "$out/run.log"
        python3 -c "import json; r=json.load(open('/tmp/run-gpu/report.json')); print(r['time_s'], r['iterations'], r.get('stop'))" 2>&1 | tee -a "$out/run.log"
      done
      printf 'move 5 0 0\nsolve\nmove 5 0 0\nsolve\nmove -10 0 0\nsolve cold\nquit\n' |
        timeout 90 $e repose --device gpu --out /tmp/repose 2>&1 | tail -30 | tee "$out/repose.log" ;;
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
    clearance)
      for d in gpu cpu; do
        ( time timeout 100 $e solve --device $d --raster 288x228 --out /tmp/clr-$d ) 2>&1 | tail -6 | tee "$out/clearance-$d.log"
      done
      python3 - <<'PY' 2>&1 | tee "$out/compare.log"
import json
g = json.load(open('/tmp/clr-gpu/report.json')); c = json.load(open('/tmp/clr-cpu/report.json'))
print('final cost gpu', g['final_cost'], 'cpu', c['final_cost'], 'rel', abs(g['final_cost'] - c['final_cost']) / c['final_cost'])
print('clearance gpu', g.get('clearance'), '\ncpu', c.get('clearance'))
PY
      ;;
  esac
  save
done
