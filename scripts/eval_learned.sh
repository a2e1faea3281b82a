#!/usr/bin/env bash
# The learned similarity beside ZNCC (same sweep, same planes, same scale) on scenes the model
# never trained on: Middlebury Art view 1 (3 and 5 views; the set has 7) and five HoloLens
# frames (3, 5 and 9 views), plus the 2-view "stereo" mode with mean consensus (Table 1).
#
#   scripts/eval_learned.sh [OUT_DIR]     (default out/eval_learned; needs ../shared/data)
#
# Environment: MPSIM, MODEL (default runs/cpu_mix/model.bpk), DATA, SCALE (default 0.5),
# PLANES (default 256), FRAMES (default "00110 00120 00130 00140 00150"), PARTS (default
# "art hololens"; their CSVs are rewritten).
set -euo pipefail
cd "$(dirname "$0")/.."
MPSIM=${MPSIM:-target/release/mpsim}
MODEL=${MODEL:-runs/cpu_mix/model.bpk}
DATA=${DATA:-../shared/data}
OUT=${1:-out/eval_learned}
SCALE=${SCALE:-0.5}
PLANES=${PLANES:-256}
FRAMES=${FRAMES:-00110 00120 00130 00140 00150}
mkdir -p "$OUT"
# One CSV per scene (their units differ): $OUT/metrics-<scene folder>.csv.
csv_of() { echo "$OUT/metrics-$(basename "$1").csv"; }

one() { # scene ref views similarity tag [extra args...]
  local scene=$1 ref=$2 views=$3 sim=$4 tag=$5
  shift 5
  local dir="$OUT/$tag"
  local t0=$SECONDS
  "$MPSIM" infer --scene "$scene" --ref "$ref" --views "$views" --similarity "$sim" --scale "$SCALE" \
    --planes "$PLANES" --out "$dir" "$@" >/dev/null
  "$MPSIM" eval --depth "$dir/depth.pfm" --scene "$scene" --ref "$ref" --label "$tag" --csv "$(csv_of "$scene")" --append >/dev/null
  echo "$tag: $((SECONDS - t0)) s" >&2
}

for part in ${PARTS:-art hololens}; do
  case $part in
    art)
      rm -f "$OUT/metrics-Art.csv"
      for views in 3 5; do
        one "$DATA/middlebury2005/Art" 1 "$views" zncc "Art-v1-n$views-zncc"
        one "$DATA/middlebury2005/Art" 1 "$views" learned "Art-v1-n$views-learned" --model "$MODEL"
      done
      one "$DATA/middlebury2005/Art" 1 5 learned-stereo "Art-v1-n5-learned-stereo" --model "$MODEL" ;;
    hololens)
      rm -f "$OUT/metrics-000.csv"
      for f in $FRAMES; do
        for views in 3 5 9; do
          one "$DATA/hololens/000" "$f" "$views" zncc "HoloLens-$f-n$views-zncc"
          one "$DATA/hololens/000" "$f" "$views" learned "HoloLens-$f-n$views-learned" --model "$MODEL"
        done
      done ;;
    *) echo "unknown part '$part'" >&2; exit 2 ;;
  esac
done
echo "wrote $OUT/metrics-*.csv" >&2
