#!/usr/bin/env bash
# Checks that two engrave builds give the same results: runs the main job at
# 96x76 and a two-candidate pose search at 48x36 on the CPU with each, then
# compares the programs, joints, targets, search table and pictures byte for
# byte and report.json key by key, leaving out timings and memory. On one
# thread: with more, rayon's parallel float sums (LM's predicted reduction)
# round differently from run to run, and so do the last digits of a result.
#   scripts/same-results.sh OLD_ENGRAVE NEW_ENGRAVE
set -euo pipefail
[ $# -eq 2 ] || { echo "usage: $0 OLD_ENGRAVE NEW_ENGRAVE" >&2; exit 2; }
old=$(realpath "$1"); new=$(realpath "$2")
work=$(mktemp -d); trap 'rm -rf "$work"' EXIT
for side in old new; do
  bin=${!side}
  mkdir -p "$work/$side"
  (cd "$work/$side" &&
    "$bin" run --raster 96x76 --device cpu --threads 1 --out A -q &&
    { "$bin" search-pose --raster 48x36 --dx=-5,5 --device cpu --threads 1 --out S -q >/dev/null 2>&1 || [ $? -eq 4 ]; })
done
status=0
for file in A/program.npy A/joints.npy A/targets.npy A/excitation.png A/acceleration.png A/toolpath.png S/search.csv; do
  if cmp -s "$work/old/$file" "$work/new/$file"; then echo "same      $file"; else echo "DIFFERENT $file"; status=1; fi
done
python3 - "$work/old/A/report.json" "$work/new/A/report.json" <<'PY' || status=1
import json, sys
# Timings, memory and the thread count vary from run to run; everything else must match.
VARYING = {"time_s", "peak_rss_bytes", "compile_s", "cold_s", "steady_s", "steady_samples_s", "compile_from_cache"}
def strip(value):
    if isinstance(value, dict):
        return {k: strip(v) for k, v in value.items() if k not in VARYING}
    if isinstance(value, list):
        return [strip(v) for v in value]
    return value
old, new = (strip(json.load(open(p))) for p in sys.argv[1:])
def diff(a, b, path):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                yield f"{path}{k}: only in {'new' if k not in a else 'old'}"
            else:
                yield from diff(a[k], b[k], f"{path}{k}.")
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            yield from diff(x, y, f"{path.rstrip('.')}[{i}].")
    elif isinstance(a, float) and isinstance(b, float) and a != b:
        # Kept for runs on more threads (see above): there the last digits may differ.
        inexact.append(abs(a - b) / max(abs(a), abs(b)))
        if inexact[-1] > 1e-12:
            yield f"{path.rstrip('.')}: {a!r} != {b!r}"
    elif a != b:
        yield f"{path.rstrip('.')}: {a!r} != {b!r}"
inexact = []
problems = list(diff(old, new, ""))
for p in problems:
    print("DIFFERENT report.json", p)
if not problems:
    note = f", {len(inexact)} numbers within {max(inexact):.1e} relative" if inexact else ""
    print(f"same      A/report.json (timings and memory left out{note})")
sys.exit(1 if problems else 0)
PY
exit $status
