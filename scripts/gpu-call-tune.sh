#!/usr/bin/env bash
# Register caps of the heaviest kernels, one variant per run: the protocol's
# steady time and each kernel's time, registers and occupancy (ncu).
#   scripts/gpu-call-tune.sh NAME=VAR=VALUE[,VAR=VALUE]... [tests]
set -uo pipefail
ln -sfn "$PWD" /tmp/wt
out=/tmp/gpu-out; mkdir -p "$out"; final=${OUT:-gpu-out}; mkdir -p "$final"
export ENGRAVE_KERNEL_CACHE=/tmp/engrave-kernels
e=./.gpu/engrave
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader | tee "$out/card.txt"
for spec in "$@"; do
  if [ "$spec" = tests ]; then timeout 200 ./.gpu/gpu-tests 2>&1 | tee "$out/tests.log" | tail -25; continue; fi
  name=${spec%%=*}; vars=(); [ "$spec" != "$name" ] && IFS=, read -ra vars <<< "${spec#*=}"
  echo "== $name ${vars[*]}" | tee -a "$out/tune.log"
  env "${vars[@]}" timeout 90 $e bench --device gpu --sizes 1152x912 --backends spike --tol 0 \
    --set 'collision.mode="off"' --json "$out/tune-$name.json" 2>&1 | tail -1 | tee -a "$out/tune.log"
  env "${vars[@]}" timeout 120 ncu --clock-control none --csv -c 40 -k 'regex:factor_segments|solve_segments|frame_systems' \
    --metrics gpu__time_duration.sum,launch__registers_per_thread,sm__warps_active.avg.per_cycle_active \
    $e bench --device gpu --sizes 1152x912 --backends spike --iters 2 --repeats 1 --warmups 0 \
    --set 'collision.mode="off"' --json /tmp/p.json > "$out/tune-$name.csv" 2>&1
  python3 - "$out/tune-$name.csv" <<'PY' 2>&1 | tee -a "$out/tune.log"
import csv, collections, sys
rows = list(csv.reader(open(sys.argv[1])))
i = [k for k, r in enumerate(rows) if r and r[0] == 'ID'][0]
h = rows[i]; ki, mi, vi, ii = h.index('Kernel Name'), h.index('Metric Name'), h.index('Metric Value'), h.index('ID')
t = collections.defaultdict(list); other = collections.defaultdict(dict)
for r in rows[i + 1:]:
    if len(r) <= vi: continue
    v = float(r[vi].replace(',', ''))
    if r[mi] == 'gpu__time_duration.sum': t[r[ki]].append(v / 1e6)
    else: other[r[ki]][r[mi]] = v
for k, v in t.items():
    o = other[k]
    print(f"  {k:16s} {sum(v):7.3f} ms in {len(v)} launches (max {max(v):.3f}), regs {o.get('launch__registers_per_thread')}, warps/SM {o.get('sm__warps_active.avg.per_cycle_active', 0):.1f}")
PY
  tar czf "$final/all.tgz" -C "$out" .
done
tar czf "$final/all.tgz" -C "$out" .
