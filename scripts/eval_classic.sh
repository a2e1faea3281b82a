#!/usr/bin/env bash
# The classic-cost evaluation matrix of docs/results.md: SAD and ZNCC, mean and best-2 consensus,
# with and without a 5×5 box filter, on every shared scene with ground truth. Each run is
# `mpsim infer` + `mpsim eval --append`, so the CSV grows one row per depth map.
#
#   scripts/eval_classic.sh [OUT_DIR]         (default out/eval_classic; needs ../shared/data)
#
# Environment: MPSIM (binary, default target/release/mpsim), WINDOW (default 32, the paper's),
# DATA (default ../shared/data), QUICK=1 (half resolution only), PARTS (default
# "middlebury cones hololens": which scene groups to run; their CSVs are rewritten).
set -euo pipefail
cd "$(dirname "$0")/.."
MPSIM=${MPSIM:-target/release/mpsim}
DATA=${DATA:-../shared/data}
OUT=${1:-out/eval_classic}
WINDOW=${WINDOW:-32}
mkdir -p "$OUT"
# One CSV per scene (their units differ): $OUT/metrics-<scene folder>.csv.
csv_of() { echo "$OUT/metrics-$(basename "$1").csv"; }

run() { # scene_dir ref scale label-prefix
  local scene=$1 ref=$2 scale=$3 tag=$4
  for sim in sad zncc; do
    for cons in mean bestk:2; do
      for box in 0 5; do
        local name="${tag}-${sim}-${cons/:/}-box${box}"
        local dir="$OUT/$name"
        "$MPSIM" infer --scene "$scene" --ref "$ref" --similarity "$sim" --window "$WINDOW" \
          --consensus "$cons" --box-filter "$box" --scale "$scale" --out "$dir" >/dev/null
        "$MPSIM" eval --depth "$dir/depth.pfm" --scene "$scene" --ref "$ref" \
          --label "$name" --csv "$(csv_of "$scene")" --append >/dev/null
        echo "$name done" >&2
      done
    done
  done
}

PARTS=${PARTS:-middlebury cones hololens}
scales="1 0.5"
[ "${QUICK:-0}" = 1 ] && scales="0.5"
for part in $PARTS; do
  case $part in
    middlebury)
      rm -f "$OUT/metrics-Art.csv" "$OUT/metrics-Dolls.csv"
      for s in Art Dolls; do
        for ref in 1 5; do
          for scale in $scales; do
            run "$DATA/middlebury2005/$s" "$ref" "$scale" "$s-v$ref-x$scale"
          done
        done
      done ;;
    cones)
      rm -f "$OUT/metrics-cones.csv"
      run "$DATA/middlebury2003/cones" 2 1 "Cones-v2-x1" ;;
    hololens)
      rm -f "$OUT/metrics-000.csv"
      for f in 00110 00120 00130 00140 00150; do
        run "$DATA/hololens/000" "$f" 1 "HoloLens-$f"
      done ;;
    *) echo "unknown part '$part'" >&2; exit 2 ;;
  esac
done
echo "wrote $OUT/metrics-*.csv" >&2
