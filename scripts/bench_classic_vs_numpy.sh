#!/usr/bin/env bash
# The classic sweep (mpsim bench --suite classic) beside an independent numpy implementation of
# the same job (scripts/zncc_numpy_peer.py), in one run on the same scene, scale, planes,
# sources, windows and thread count, so the ratio means something on a machine whose absolute
# speed varies 3× between runs. Each configuration runs mpsim, then the peer, right after each
# other; both keep the fastest of REPEATS runs and count W·H·planes·sources per second.
#
#   scripts/bench_classic_vs_numpy.sh [REPEATS]    (default 3; needs ../shared/data, python3 + numpy)
#
# Environment: MPSIM (default target/release/mpsim), DATA (../shared/data), PYTHON (python3),
# THREADS (default: all cores, both sides), PLANES (256), SCALE (0.5), SOURCES (0,2,3,4),
# SIMS ("sad zncc"), WINDOWS ("7 32"), OUT (out/bench_classic_vs_numpy), CHECK (1: also run
# `mpsim infer --no-subpixel` per configuration and print how the peer's winning planes agree).
set -euo pipefail
cd "$(dirname "$0")/.."
MPSIM=${MPSIM:-target/release/mpsim}
DATA=${DATA:-../shared/data}
PYTHON=${PYTHON:-python3}
REPEATS=${1:-3}
THREADS=${THREADS:-$(nproc)}
PLANES=${PLANES:-256}
SCALE=${SCALE:-0.5}
SOURCES=${SOURCES:-0,2,3,4}
SIMS=${SIMS:-sad zncc}
WINDOWS=${WINDOWS:-7 32}
OUT=${OUT:-out/bench_classic_vs_numpy}
CHECK=${CHECK:-1}
SCENE="$DATA/middlebury2005/Art"
PEER=scripts/zncc_numpy_peer.py
"$PYTHON" -c 'import numpy' 2>/dev/null || { echo "the numpy peer needs numpy: pip install numpy" >&2; exit 1; }
mkdir -p "$OUT"
common=(--scene "$SCENE" --ref 1 --sources "$SOURCES" --scale "$SCALE" --planes "$PLANES")
for sim in $SIMS; do
  for win in $WINDOWS; do
    tag="$sim-$win"
    compare=()
    if [ "$CHECK" = 1 ]; then
      "$MPSIM" infer "${common[@]}" --similarity "$sim" --window "$win" --no-subpixel \
        --threads "$THREADS" --out "$OUT/infer-$tag" >"$OUT/infer-$tag.log" 2>&1
      compare=(--compare-depth "$OUT/infer-$tag/depth.pfm")
    fi
    echo "mpsim bench $tag" >&2
    "$MPSIM" bench --suite classic "${common[@]}" --similarities "$sim" --windows "$win" \
      --threads "$THREADS" --repeats "$REPEATS" --json "$OUT/mpsim-$tag.json" >/dev/null
    echo "numpy peer $tag" >&2
    "$PYTHON" "$PEER" "${common[@]}" --similarity "$sim" --window "$win" --threads "$THREADS" \
      --repeats "$REPEATS" "${compare[@]}" | grep '^{' | tail -n 1 >"$OUT/numpy-$tag.json"
  done
done
"$PYTHON" - "$OUT" "$THREADS" $SIMS -- $WINDOWS <<'PY'
import json, os, sys
out, threads, rest = sys.argv[1], sys.argv[2], sys.argv[3:]
sims, wins = rest[: rest.index("--")], rest[rest.index("--") + 1:]
rows, checks = [], []
for sim in sims:
    for win in wins:
        m = json.load(open(os.path.join(out, f"mpsim-{sim}-{win}.json")))
        (m,) = [r for r in m["rows"] if r["suite"] == "classic"]
        n = json.loads(open(os.path.join(out, f"numpy-{sim}-{win}.json")).read())
        rows.append(f"| {sim.upper()} | {win}×{win} | {m['throughput']:.1f} | {n['throughput']:.1f} | {m['throughput'] / n['throughput']:.2f} |")
        if "same_plane" in n:
            checks.append(f"| {sim.upper()} | {win}×{win} | {100 * n['same_plane']:.2f} | {100 * n['within_1_plane']:.2f} "
                          f"| {100 * n['mpsim_bad2']:.2f} | {100 * n['bad2_winner']:.2f} |")
print(f"{n['width']}×{n['height']}, {n['planes']} planes, {n['sources']} sources, {threads} threads each "
      f"(M pixel·plane·view/s, fastest of the repeats)\n")
print("| similarity | window | mpsim M/s | numpy M/s | mpsim/numpy |")
print("|---|---|---|---|---|")
print("\n".join(rows))
if checks:
    print("\nAgreement of the integer winners (mpsim infer --no-subpixel, same settings):\n")
    print("| similarity | window | same plane % | within 1 plane % | bad-2 mpsim % | bad-2 numpy % |")
    print("|---|---|---|---|---|---|")
    print("\n".join(checks))
PY
