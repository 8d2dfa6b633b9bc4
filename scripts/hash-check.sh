#!/usr/bin/env bash
# Same outputs before and after a reshaping: builds REV (the `ec` binary and its ec_runtime Python
# module) in a git worktree, runs scripts/output-hashes.sh there and here into the same folder,
# and compares the hashes (demo record, augment contact, trials open n=2, augment vision with 200
# images; wall-time fields left out).
#   scripts/hash-check.sh 386ce19        # exit 0: identical; 1: a diff is printed
# Needs ./scripts/setup.sh to have run here (the venv is shared; REV's own module is put first on
# its sidecar's path). The first run builds REV from scratch (~10 min on 2 cores).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
REV="${1:?usage: scripts/hash-check.sh REV}"
WORK="${EC_HASH_CHECK_DIR:-${TMPDIR:-/tmp}/ec-hash-check}"
OLD="$WORK/tree-$(git -C "$ROOT" rev-parse --short "$REV")"
OUT="$WORK/out"
mkdir -p "$WORK"

if [ ! -d "$OLD" ]; then
  git -C "$ROOT" worktree add --detach "$OLD" "$REV" >/dev/null
fi
ln -sfn "$ROOT/.venv" "$OLD/.venv"
echo "[hash-check] building $REV in $OLD"
(cd "$OLD" && CARGO_TARGET_DIR="$OLD/target" cargo build --release --quiet --bin ec)
rm -rf "$OLD/target/wheels" "$OLD/pymodule"
(cd "$OLD/crates/ec-py" && CARGO_TARGET_DIR="$OLD/target" "$ROOT/.venv/bin/maturin" build --release --quiet -o "$OLD/target/wheels" >/dev/null)
mkdir -p "$OLD/pymodule"
"$ROOT/.venv/bin/python" -m zipfile -e "$OLD"/target/wheels/ec_runtime-*.whl "$OLD/pymodule"
# REV's sidecar imports REV's ec_runtime module, ahead of the venv's.
cat > "$OLD/python" <<EOF
#!/bin/sh
PYTHONPATH="$OLD/pymodule\${PYTHONPATH:+:\$PYTHONPATH}" exec "$ROOT/.venv/bin/python" "\$@"
EOF
chmod +x "$OLD/python"

echo "[hash-check] running $REV"
EC_ROOT="$OLD" EC_BIN="$OLD/target/release/ec" EC_PYTHON="$OLD/python" "$ROOT/scripts/output-hashes.sh" "$OUT" > "$WORK/old.txt"
echo "[hash-check] running the working tree"
EC_ROOT="$ROOT" "$ROOT/scripts/output-hashes.sh" "$OUT" > "$WORK/new.txt"
if diff "$WORK/old.txt" "$WORK/new.txt"; then
  echo "[hash-check] identical: $(wc -l < "$WORK/new.txt") files, $REV vs the working tree"
else
  echo "[hash-check] outputs differ ($REV < > working tree)"
  exit 1
fi
