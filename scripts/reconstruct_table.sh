#!/usr/bin/env bash
# Whole-scene reconstruction on synthetic DTU-layout scans (exact GT clouds from `mpsim synth`,
# scans never used for training: numbers 101+, their own seed), scored by the DTU protocol:
# accuracy and completeness (mean and median, mm, 20 mm cut-off), for each similarity, the
# fused cloud (`mpsim reconstruct`) beside one view's own cloud (`mpsim infer`'s points.ply).
# Prints one Markdown table (also $OUT/table.md).
#
#   scripts/reconstruct_table.sh [OUT_DIR]       (default out/reconstruct_table)
#
# Environment: SCANS (default 5), SIMS (default "sad zncc learned-stereo learned"), REFS (views that get a
#   depth map, default "all"), PLANES (default 192), WINDOW (classic window, default 9),
#   LEARNED_ARGS (default "--prune 16 --box-filter 5"; for learned and learned-stereo), SINGLE_VIEW (default 25), MPSIM,
#   REUSE=1 (keep a scan × similarity whose two scores and time exist: resume an interrupted table, or
#   add similarities to one).
set -euo pipefail
cd "$(dirname "$0")/.."
MPSIM=${MPSIM:-target/release/mpsim}
OUT=${1:-${OUT:-out/reconstruct_table}}
SCANS=${SCANS:-5}
SIMS=${SIMS:-sad zncc learned-stereo learned}
REFS=${REFS:-all}
PLANES=${PLANES:-192}
WINDOW=${WINDOW:-9}
LEARNED_ARGS=${LEARNED_ARGS:---prune 16 --box-filter 5}
SINGLE_VIEW=${SINGLE_VIEW:-25}
mkdir -p "$OUT"
"$MPSIM" synth --config configs/synth_train.toml --first-scan 101 --scenes "$SCANS" --seed 8101 --out "$OUT/scans" >&2
rows="$OUT/rows.tsv"
: >"$rows"
for s in $(seq 101 $((100 + SCANS))); do
  dir="$OUT/scan$s"
  mkdir -p "$dir"
  sdir="$OUT/scans/Rectified/scan$s" # a DTU scan folder: the reader finds its root
  for sim in $SIMS; do
    args=(--similarity "$sim" --planes "$PLANES")
    if [ "$sim" = learned ] || [ "$sim" = learned-stereo ]; then
      # shellcheck disable=SC2206
      args+=($LEARNED_ARGS)
    else
      args+=(--window "$WINDOW")
    fi
    if [ "${REUSE:-0}" = 1 ] && [ -f "$dir/$sim-fused.json" ] && [ -f "$dir/$sim-single.json" ] && [ -f "$dir/$sim.secs" ]; then
      secs=$(cat "$dir/$sim.secs")
    else
      t0=$SECONDS
      "$MPSIM" reconstruct --scene "$sdir" --refs "$REFS" --out "$dir/$sim" "${args[@]}" >"$dir/$sim.log" 2>&1
      secs=$((SECONDS - t0))
      "$MPSIM" infer --scene "$sdir" --ref "$SINGLE_VIEW" --out "$dir/$sim-single" "${args[@]}" >>"$dir/$sim.log" 2>&1
      for kind in fused single; do
        cloud="$dir/$sim/fused.ply"
        [ "$kind" = single ] && cloud="$dir/$sim-single/points.ply"
        "$MPSIM" eval --cloud "$cloud" --scene "$sdir" --json "$dir/$sim-$kind.json" >/dev/null 2>>"$dir/$sim.log"
      done
      echo "$secs" >"$dir/$sim.secs"
    fi
    for kind in fused single; do
      printf '%s\t%s\t%s\t%s\t%s\n' "$s" "$sim" "$kind" "$dir/$sim-$kind.json" "$secs" >>"$rows"
    done
    echo "scan$s $sim: $secs s" >&2
  done
done
python3 - "$rows" <<'PY' | tee "$OUT/table.md"
import json, sys, collections
acc = collections.defaultdict(list)
for line in open(sys.argv[1]):
    scan, sim, kind, path, secs = line.rstrip("\n").split("\t")
    r = json.load(open(path))[0]
    acc[(sim, kind)].append((float(r["accuracy mean [mm]"]), float(r["accuracy median [mm]"]),
                             float(r["completeness mean [mm]"]), float(r["completeness median [mm]"]),
                             float(r["acc <20 %"]), float(r["comp <20 %"]), int(secs)))
print("| similarity | cloud | scans | acc. mean | acc. median | comp. mean | comp. median | points < 20 mm % | GT < 20 mm % | s / scan |")
print("|---|---|---|---|---|---|---|---|---|---|")
for (sim, kind), rs in sorted(acc.items()):
    m = [sum(c) / len(rs) for c in zip(*rs)]
    print(f"| {sim} | {kind} | {len(rs)} | {m[0]:.2f} | {m[1]:.2f} | {m[2]:.2f} | {m[3]:.2f} | {m[4]:.1f} | {m[5]:.1f} | {m[6]:.0f} |")
print("\nThe paper's Table 1 (DTU, 20 objects, real scans: different data; printed for the ordering only):\n")
print("| similarity | #views | acc. mean | acc. median | comp. mean | comp. median |")
print("|---|---|---|---|---|---|")
for row in [("SAD", "4×2", 1.868, 0.617, 2.534, 1.148), ("ZNCC", "4×2", 1.237, 0.577, 2.260, 1.025),
            ("OUR stereo", "4×2", 1.339, 0.453, 2.964, 1.391), ("OUR 5-view", "5", 1.356, 0.472, 2.126, 0.868)]:
    print("| %s | %s | %.3f | %.3f | %.3f | %.3f |" % row)
print("\nmm; means over the scans; DTU protocol with a 20 mm cut-off (no ObsMask, no ground plane: synthetic scans).")
print("'single' = one view's own cloud (view %s); 'fused' = mpsim reconstruct's fused.ply. s / scan: the reconstruction's time." % "25")
PY
