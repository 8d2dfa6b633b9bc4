#!/usr/bin/env bash
# The main job. Sets up whatever is missing, then runs `ec` with the given arguments; without
# arguments, a closed-loop reach in the empty scene recorded to runs/<time>/reach.mcap.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
./scripts/setup.sh
if [ $# -eq 0 ]; then
  out="runs/$(date +%Y%m%d-%H%M%S)"
  set -- run --scene empty --target 0.45,0.1,0.35,0.3 --duration 2.5 --record "$out/reach.mcap"
fi
exec ./target/release/ec "$@"
