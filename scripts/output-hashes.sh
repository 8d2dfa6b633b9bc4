#!/usr/bin/env bash
# Hashes of what a short fixed sequence writes: demo record, augment contact, trials open (n=2),
# augment vision (200 images). Used to check that a reshaping changes no output (issue 11):
#   scripts/output-hashes.sh OUT_DIR > a.txt     # on one commit, built
#   scripts/hash-check.sh REV                    # builds REV in a worktree and compares with HEAD
# Wall-time fields (keys naming wall time, rates and dates) are left out of the JSON hashes; MCAP
# files are hashed byte for byte.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
OUT="${1:?usage: scripts/output-hashes.sh OUT_DIR}"
EC="${EC_BIN:-$ROOT/target/release/ec}"
PY="${EC_PYTHON:-$ROOT/.venv/bin/python}"
mkdir -p "$OUT"
rm -rf "${OUT:?}"/*
run() { "$EC" "$@" --json > "$OUT/$(echo "$1-$2" | tr ' /' '__').summary.json"; }
run demo record --scene lock1 --seed 0 --out "$OUT/demo.mcap"
run augment contact --demo "$OUT/demo.mcap" --out "$OUT/aug.json" --record "$OUT/aug.mcap"
run trials open --policy "$OUT/aug.json" --scene lock1 --n 2 --seed 0 --workers 1 --out "$OUT/trials"
run augment vision --demo "$OUT/demo.mcap" --images 200 --seed 0 --out "$OUT/vision.mcap"
"$PY" - "$OUT" <<'PY'
import hashlib, json, pathlib, re, sys
out = pathlib.Path(sys.argv[1])
# Keys whose values depend on the machine's speed or the clock, not on the computation.
WALL = re.compile(r"wall|elapsed|per_s|_rate|rate_|date|created|duration_ms|seconds_taken|eta|throughput")
def strip(v):
    if isinstance(v, dict):
        return {k: strip(x) for k, x in v.items() if not WALL.search(k)}
    if isinstance(v, list):
        return [strip(x) for x in v]
    if isinstance(v, str) and str(out) in v:
        return v.replace(str(out), "OUT")
    return v
for path in sorted(p for p in out.rglob("*") if p.is_file()):
    rel = path.relative_to(out)
    if path.suffix == ".json":
        text = path.read_text()
        try:
            data = strip(json.loads(text))
            digest = hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()
        except json.JSONDecodeError:
            digest = hashlib.sha256(text.encode()).hexdigest()
    elif path.suffix in (".md", ".csv"):
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
    else:
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
    print(f"{digest[:16]}  {rel}")
PY
