#!/usr/bin/env bash
# The classic sweep on the rectified fast path (Middlebury Art, translation warps) beside the
# general projective path (a posed HoloLens frame, per-pixel perspective division), in one run,
# at the same image size, planes, sources and windows, so their ratio is meaningful on a
# machine whose absolute speed varies 3× between runs (issue 8, item 6).
#
#   scripts/bench_warp_paths.sh [REPEATS]      (needs ../shared/data; default 3 repeats)
set -euo pipefail
cd "$(dirname "$0")/.."
MPSIM=${MPSIM:-target/release/mpsim}
DATA=${DATA:-../shared/data}
REPEATS=${1:-3}
OUT=${OUT:-out/bench_warp_paths}
mkdir -p "$OUT"
# Art at 0.39 ≈ 542×433 and HoloLens at 1.0 = 540×360: nearly the same pixel count.
"$MPSIM" bench --suite classic --scene "$DATA/middlebury2005/Art" --ref 1 --scale 0.39 \
  --similarities sad,zncc --windows 7,32 --repeats "$REPEATS" --json "$OUT/rectified.json"
"$MPSIM" bench --suite classic --scene "$DATA/hololens/000" --ref 00120 --scale 1 \
  --similarities sad,zncc --windows 7,32 --repeats "$REPEATS" --json "$OUT/projective.json"
python3 - "$OUT/rectified.json" "$OUT/projective.json" <<'PY'
import json, sys
rows = {}
for path in sys.argv[1:]:
    data = json.load(open(path))
    for r in data["rows"] if isinstance(data, dict) else data:
        if r.get("suite") == "classic":
            rows.setdefault(r["model"], []).append((r["measurement"], r["throughput"]))
print("| similarity | rectified M/s | projective M/s | projective / rectified |")
print("|---|---|---|---|")
for model, rs in rows.items():
    if len(rs) == 2:
        (_, a), (_, b) = rs
        print(f"| {model} | {a:.1f} | {b:.1f} | {b / a:.2f} |")
PY
