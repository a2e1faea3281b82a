#!/usr/bin/env bash
# The learned cascade's speed against quality, in one run: ZNCC 9×9, the learned sweep with
# `--prune 16`, `--prune 8` and `--prune 4` (ZNCC nominates each pixel's K best planes, the network scores only
# those ±1), and the exact learned sweep, all with the shipped model, one after the other, ROUNDS
# times; wall time of each `mpsim infer` (scene loading included) and bad-2 against the GT.
#
#   scripts/bench_cascade.sh [OUT_DIR]      (default out/bench_cascade)
#
# Environment: SCENE (default data/sample/Art-third), REF (1), ROUNDS (2), PRUNES (the K of the
# cascade rows, default "16 8 4"), BOX (5: the box filter
# of the learned rows), ARGS (more infer arguments of the learned rows, e.g. the README demo's
# "--learned-cost margin --blend-zncc 8 --blend-window 5 --consensus bestk:2"), MODEL (default:
# the shipped model), MPSIM. With a box filter the cascade spreads each pixel's nominations over
# the box (`Cascade::spread`), so the box mean at a nominated plane is the exact sweep's.
set -euo pipefail
cd "$(dirname "$0")/.."
MPSIM=${MPSIM:-target/release/mpsim}
OUT=${1:-${OUT:-out/bench_cascade}}
SCENE=${SCENE:-data/sample/Art-third}
REF=${REF:-1}
ROUNDS=${ROUNDS:-2}
BOX=${BOX:-5}
model=()
[ -n "${MODEL:-}" ] && model=(--model "$MODEL")
cascades=()
for k in ${PRUNES:-16 8 4}; do
  cascades+=("learned-prune$k|--similarity learned --prune $k --box-filter $BOX ${ARGS:-}")
done
mkdir -p "$OUT"
times="$OUT/times.tsv"
: >"$times"
rm -f "$OUT"/metrics-*.csv
for round in $(seq 1 "$ROUNDS"); do
  for cfg in "zncc-9x9|--similarity zncc --window 9" \
    "${cascades[@]}" \
    "learned-exact|--similarity learned --box-filter $BOX ${ARGS:-}"; do
    IFS='|' read -r name args <<<"$cfg"
    extra=()
    [ "$name" != zncc-9x9 ] && extra=("${model[@]}")
    t0=$(date +%s.%N)
    # shellcheck disable=SC2086
    "$MPSIM" infer --scene "$SCENE" --ref "$REF" $args "${extra[@]}" --out "$OUT/$name" >"$OUT/$name.log" 2>&1
    t1=$(date +%s.%N)
    "$MPSIM" eval --depth "$OUT/$name/depth.pfm" --scene "$SCENE" --ref "$REF" --label "$name" \
      --csv "$OUT/metrics-$round.csv" --append >/dev/null
    printf '%s\t%s\t%s\n' "$round" "$name" "$(python3 -c "print($t1 - $t0)")" >>"$times"
  done
done
python3 - "$OUT" <<'PY'
import csv, sys, os, collections
out = sys.argv[1]
secs = collections.defaultdict(list)
for line in open(os.path.join(out, "times.tsv")):
    r, name, s = line.split("\t")
    secs[name].append(float(s))
bad2 = {}
for row in csv.DictReader(open(os.path.join(out, "metrics-1.csv"))):
    bad2[row["label"]] = 100 - float(row["≤2 planes %"])
print("| run | wall s (per round) | × ZNCC 9×9 (per round) | bad-2 % | bad-2 − exact |")
print("|---|---|---|---|---|")
base = secs["zncc-9x9"]
for name, s in secs.items():
    ratio = " / ".join("%.1f" % (a / b) for a, b in zip(s, base))
    print("| %s | %s | %s | %.2f | %+.2f |" % (name, " / ".join("%.1f" % v for v in s), ratio,
          bad2[name], bad2[name] - bad2["learned-exact"]))
PY
