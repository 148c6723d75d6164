#!/usr/bin/env bash
# Builds engrave and the GPU test binary here and copies them to .gpu/
# (git-ignored, stripped to fit the 64 MiB the device tool carries), for the
# device machine, which has CUDA but no Rust.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release
test_bin=$(cargo test --release --test gpu --no-run --message-format=json 2>/dev/null |
  python3 -c 'import json,sys; print([j["executable"] for j in map(json.loads, sys.stdin) if j.get("executable") and j["target"]["name"] == "gpu"][-1])')
mkdir -p .gpu
strip -o .gpu/engrave target/release/engrave
strip -o .gpu/gpu-tests "$test_bin"
echo "copied engrave and gpu-tests to .gpu/"
