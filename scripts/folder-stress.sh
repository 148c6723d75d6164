#!/usr/bin/env bash
# The output folder's acceptance, with a built engrave: 20 pairs of
# simultaneous runs into one folder (afterwards the folder holds exactly one
# job, which `engrave run D/job.toml` makes again byte for byte, and every
# loser exited 5), then SIGINT and SIGKILL at 20 points each
# spread over a 288x228 run (afterwards the folder holds the previous or the
# new complete job, never a mix; no staging files after the next run).
#   scripts/folder-stress.sh [ENGRAVE]
set -uo pipefail
e=$(realpath "${1:-target/release/engrave}")
work=$(mktemp -d); trap 'rm -rf "$work"' EXIT
cd "$work"
fail=0
# One job: the manifest's files all present, and plan.json, job.toml and report.json of one raster.
check() {
  python3 - "$1" <<'PY' || fail=1
import json, os, sys
d = sys.argv[1]
m = json.load(open(os.path.join(d, "engrave.json")))
missing = [f for f in m["files"] if not os.path.isfile(os.path.join(d, f))]
plan = json.load(open(os.path.join(d, "plan.json")))["raster"]
raster = f'{plan["width"]}x{plan["height"]}'
job = open(os.path.join(d, "job.toml")).read()
report = json.load(open(os.path.join(d, "report.json")))["raster"]
ok = not missing and f'raster = "{raster}"' in job and (report["width"], report["height"]) == (plan["width"], plan["height"])
print(("one job" if ok else "MIX"), raster, "missing" if missing else "")
sys.exit(0 if ok else 1)
PY
}
# One thread: a re-run then gives the same bytes (rayon's parallel sums round differently on more).
run() { "$e" run --raster "$1" --overscan 4 --device cpu --threads 1 -q --out D; }
losers=0
for pair in $(seq 20); do
  run 48x36 & a=$!; run 64x48 & b=$!
  wait $a; ca=$?; wait $b; cb=$?
  for c in $ca $cb; do [ "$c" = 5 ] && losers=$((losers + 1)); [ "$c" = 0 ] || [ "$c" = 5 ] || { echo "pair $pair: exit $c"; fail=1; }; done
  printf 'pair %2d: exits %s %s, ' "$pair" "$ca" "$cb"; check D
  # The job the folder says it holds makes the same program again.
  cp D/program.npy before.npy
  "$e" run D/job.toml -q && cmp -s before.npy D/program.npy || { echo "pair $pair: re-running D/job.toml gives another program"; fail=1; }
done
echo "losers that exited 5: $losers of 20 pairs"
run 48x36 >/dev/null
start=$(date +%s.%N); run 288x228; full=$(echo "$(date +%s.%N) - $start" | bc); echo "a 288x228 run takes $full s"
for signal in INT KILL; do
  for k in $(seq 20); do
    run 48x36 >/dev/null
    "$e" run --raster 288x228 --overscan 4 --device cpu -q --out D & pid=$!
    sleep "$(echo "$full * $k / 21" | bc -l)"
    kill -"$signal" $pid 2>/dev/null; wait $pid; code=$?
    printf '%s at %2d/21: exit %s, ' "$signal" "$k" "$code"; check D
  done
done
run 48x36 >/dev/null
if ls -a D | grep -q 'engrave-staging\|\.partial'; then echo "staging files left"; fail=1; else echo "no staging files after the next run"; fi
exit $fail
