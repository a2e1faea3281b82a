#!/usr/bin/env bash
# Chooses the learned sweep's settings on VALIDATION data only (never on the evaluation scenes
# of scripts/eval_learned.sh): Middlebury 2006 Lampshade2, HoloLens frames 00180–00199 and SUN3D
# frames 000957/000961 (no training reference among them), 5 views, 256 planes. Each learned
# setting is printed beside the best ZNCC configuration on the same frames; the classic grid
# runs once and is reused.
#
#   scripts/tune_learned.sh [OUT_DIR]     (default out/tune_learned; MODEL=… picks the model)
#
# Settings tried (name: infer arguments): see SETTINGS below; add your own as "name|args".
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-${OUT:-out/tune_learned}}
export PARTS=${PARTS:-mb2006 hololens sun3d}
export MB2006_SCENES=${MB2006_SCENES:-Lampshade2}
export HOLOLENS_FRAMES=${HOLOLENS_FRAMES:-00180 00185 00190 00195 00199}
export SUN3D_FRAMES=${SUN3D_FRAMES:-000957 000961}
export VIEWS=${VIEWS:-5} SIMS=${SIMS:-zncc} WINDOWS=${WINDOWS:-5 9 15} REUSE=1
SETTINGS=${SETTINGS:-"p16-box5|learned|--prune 16 --box-filter 5
p16-box0|learned|--prune 16 --box-filter 0
p16-box9|learned|--prune 16 --box-filter 9
p32-box5|learned|--prune 32 --box-filter 5
exact-box5|learned|--box-filter 5
pairs-bestk2-box5|learned-stereo|--consensus bestk:2 --box-filter 5"}
while IFS='|' read -r name sim args; do
  [ -z "$name" ] && continue
  echo "== $name: --similarity $sim $args"
  LEARNED_TAG=$name LEARNED_SIMILARITY=$sim LEARNED_ARGS=$args scripts/eval_learned.sh "$OUT" | sed -n '1,/^$/p'
done <<<"$SETTINGS"
