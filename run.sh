#!/usr/bin/env bash
# The main job. Sets up whatever is missing, then runs `ec` with the given arguments; without
# arguments, Table I from nothing at a small size (demonstrations, both augmentations, the four
# detector trainings, the Grasp, Open and Full-task rows on locks 1-3 and drawers 1-2 for both
# methods, the Open row over demonstrators, the report) into runs/reproduce-quick/.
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
# The default job: Table I at a small size (`ec reproduce --quick`: 2 trials per cell, short
# trainings); rerunning resumes in the same folder. `./run.sh reproduce --n 50 --out DIR` gives
# the README's table.
out="runs/reproduce-quick"
echo "== ec reproduce --quick -> $out (report: $out/report.md, $out/report.html)" >&2
exec "$ec" reproduce --quick --seed 0 --out "$out"
