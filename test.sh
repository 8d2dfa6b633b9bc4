#!/usr/bin/env bash
# All tests. Sets up whatever is missing, then checks formatting and lints (cargo fmt, clippy
# -D warnings, ruff), runs the Rust tests (unit + cross-process end-to-end) and the Python tests.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")"
# Ray too: a test runs trials through a local Ray head.
./scripts/setup.sh --with-ray
export PATH="$HOME/.cargo/bin:$PATH"
echo "== cargo fmt --check" >&2
cargo fmt --all --check
echo "== cargo clippy -D warnings" >&2
cargo clippy --release --workspace --all-targets --quiet -- -D warnings
echo "== ruff" >&2
.venv/bin/ruff check --quiet py tests scripts
echo "== cargo test" >&2
cargo test --release --workspace
echo "== pytest" >&2
.venv/bin/python -m pytest tests -q
