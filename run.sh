#!/usr/bin/env bash
# The main job. Sets up whatever is missing, then runs `ec` with the given arguments; without
# arguments, the contact pipeline end to end into runs/<time>/: one scripted demonstration of
# lock 1, its contact augmentation (Algorithm 1) and the baseline policy, and the opening trials
# of both on locks 1-3 (10 per cell; `ec trials open --n 50` for the README's table).
# `./run.sh --setup-only [--with-ray]` only sets up (a Ray worker node needs no more).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
if [ "${1:-}" = "--setup-only" ]; then
  shift
  exec ./scripts/setup.sh "$@"
fi
./scripts/setup.sh
ec=./target/release/ec
if [ $# -gt 0 ]; then
  exec "$ec" "$@"
fi
out="runs/$(date +%Y%m%d-%H%M%S)"
mkdir -p "$out"
echo "== demonstration (lock1, scene seed 0) -> $out/lock1-demo.mcap" >&2
"$ec" demo record --scene lock1 --seed 0 --out "$out/lock1-demo.mcap"
echo "== contact augmentation -> $out/augmented.json, baseline -> $out/baseline.json" >&2
"$ec" augment contact --demo "$out/lock1-demo.mcap" --out "$out/augmented.json" --record "$out/augmentation.mcap"
"$ec" augment contact --demo "$out/lock1-demo.mcap" --method demonstration --out "$out/baseline.json"
echo "== opening trials (locks 1-3, 10 per cell, 2 workers) -> $out/trials" >&2
exec "$ec" trials open --policy "$out/augmented.json" --policy "$out/baseline.json" --scene lock1,lock2,lock3 --n 10 --seed 0 --workers 2 --out "$out/trials"
