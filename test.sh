#!/usr/bin/env bash
# All tests. Sets up whatever is missing, then runs the Rust tests (unit + cross-process
# end-to-end) and the Python tests.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
./scripts/setup.sh
export PATH="$HOME/.cargo/bin:$PATH"
echo "== cargo test" >&2
cargo test --release --workspace
echo "== pytest" >&2
.venv/bin/python -m pytest tests -q
