#!/usr/bin/env bash
# Idempotent set-up of everything the project needs on a Debian machine (run as root for apt):
#   1. apt packages for offscreen rendering (EGL/Mesa, OSMesa), the plot font, Python's venv module
#   2. the venv at .venv with the pinned packages of requirements.txt
#   3. the release build of the Rust workspace (the `ec` binary)
#   4. the ec_runtime pyo3 module and the ec_perception package installed into the venv
#   5. with --with-ray only: Ray (requirements-ray.txt), for trials on a cluster
# Each step is skipped when its inputs have not changed since it last succeeded.
set -euo pipefail
WITH_RAY=0
for arg in "$@"; do
  case "$arg" in
    --with-ray) WITH_RAY=1 ;;
    *) printf '[setup] error: unknown option %s (known: --with-ray)\n' "$arg" >&2; exit 2 ;;
  esac
done
cd "$(dirname "${BASH_SOURCE[0]}")/.."
ROOT=$(pwd)
STAMPS="$ROOT/.setup-stamps"
mkdir -p "$STAMPS"
say() { printf '[setup] %s\n' "$*" >&2; }
fail() { printf '[setup] error: %s\n' "$*" >&2; exit 1; }
stamp_ok() { [ -f "$STAMPS/$1" ] && [ "$(cat "$STAMPS/$1")" = "$2" ]; }

# 1. System packages ------------------------------------------------------------------------------
APT_PACKAGES=(libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 libosmesa6 fonts-dejavu-core)
command -v python3 >/dev/null 2>&1 || APT_PACKAGES+=(python3)
python3 -c 'import ensurepip, venv' >/dev/null 2>&1 || APT_PACKAGES+=(python3-venv)
missing=()
for p in "${APT_PACKAGES[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    say "installing apt packages: ${missing[*]}"
    apt-get update -qq >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  else
    fail "missing packages ${missing[*]}: install them with apt-get (as root)"
  fi
fi

# Rust toolchain: rustup's, or Debian's when new enough.
if ! command -v cargo >/dev/null 2>&1 && [ -x "$HOME/.cargo/bin/cargo" ]; then export PATH="$HOME/.cargo/bin:$PATH"; fi
if ! command -v cargo >/dev/null 2>&1; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    say "installing Debian's cargo and rustc"
    apt-get update -qq >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends cargo rustc >/dev/null || true
  fi
fi
command -v cargo >/dev/null 2>&1 || fail "cargo not found: install Rust >= 1.85 (rustup, or Debian's cargo on trixie or newer)"
rust_minor=$(rustc --version | sed -E 's/^rustc 1\.([0-9]+).*/\1/')
[ "${rust_minor:-0}" -ge 85 ] || fail "Rust >= 1.85 needed, found $(rustc --version)"
# rustfmt and clippy for ./test.sh's checks.
if ! cargo fmt --version >/dev/null 2>&1 || ! cargo clippy --version >/dev/null 2>&1; then
  if command -v rustup >/dev/null 2>&1; then
    say "adding rustfmt and clippy (rustup)"
    rustup component add rustfmt clippy >/dev/null 2>&1 || true
  elif [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    say "installing Debian's rustfmt and rust-clippy"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends rustfmt rust-clippy >/dev/null || true
  fi
fi

# 2. Python venv ----------------------------------------------------------------------------------
if [ ! -x .venv/bin/python ]; then
  say "creating .venv"
  python3 -m venv .venv
fi
req_hash=$(sha256sum requirements.txt | cut -d' ' -f1)
if ! stamp_ok requirements "$req_hash"; then
  say "installing pinned Python packages (requirements.txt)"
  # Keep pip's wheel cache: a fresh clone's set-up then reuses downloaded wheels.
  .venv/bin/python -m pip install -q --upgrade pip >/dev/null
  .venv/bin/python -m pip install -q -r requirements.txt
  echo "$req_hash" > "$STAMPS/requirements"
fi
perception_hash=$(sha256sum py/perception/pyproject.toml | cut -d' ' -f1)-$ROOT
if ! stamp_ok perception "$perception_hash"; then
  say "installing py/perception (editable)"
  .venv/bin/python -m pip install -q --no-deps -e py/perception >/dev/null 2>&1 || .venv/bin/python -m pip install --no-deps -e py/perception
  echo "$perception_hash" > "$STAMPS/perception"
fi

# 3. Rust workspace (incremental) -----------------------------------------------------------------
say "building the workspace (release)"
cargo build --release --workspace --quiet

# 4. pyo3 module (rebuilt only when a Rust source, manifest or the lock file changed) ----------------
src_hash=$( (find crates -type f \( -name '*.rs' -o -name 'Cargo.toml' -o -name 'pyproject.toml' \) -print0 | sort -z | xargs -0 sha256sum; sha256sum Cargo.toml Cargo.lock) | sha256sum | cut -d' ' -f1)
if ! stamp_ok ec_runtime "$src_hash" || ! .venv/bin/python -c 'import ec_runtime' >/dev/null 2>&1; then
  say "building and installing the ec_runtime module"
  rm -f target/wheels/ec_runtime-*.whl
  (cd crates/ec-py && ../../.venv/bin/maturin build --release --quiet -o "$ROOT/target/wheels" >/dev/null 2>&1) \
    || (cd crates/ec-py && ../../.venv/bin/maturin build --release -o "$ROOT/target/wheels") \
    || fail "building the ec_runtime module failed (see above)"
  .venv/bin/python -m pip install -q --no-deps --force-reinstall target/wheels/ec_runtime-*.whl
  echo "$src_hash" > "$STAMPS/ec_runtime"
fi

# 5. Ray, optional ----------------------------------------------------------------------------------
if [ "$WITH_RAY" = 1 ]; then
  ray_hash=$(sha256sum requirements-ray.txt | cut -d' ' -f1)
  if ! stamp_ok ray "$ray_hash" || ! .venv/bin/python -c 'import ray' >/dev/null 2>&1; then
    say "installing Ray (requirements-ray.txt)"
    .venv/bin/python -m pip install -q -r requirements-ray.txt
    echo "$ray_hash" > "$STAMPS/ray"
  fi
fi
say "ready"
