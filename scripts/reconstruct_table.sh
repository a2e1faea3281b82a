#!/usr/bin/env bash
# Whole-scene reconstruction on synthetic DTU-layout scans (exact GT clouds from `mpsim synth`,
# scans never used for training: numbers 101+, their own seed), scored by the DTU protocol:
# accuracy and completeness (mean and median, mm, 20 mm cut-off), for each similarity, the
# fused cloud (`mpsim reconstruct`) beside one view's own cloud (`mpsim infer`'s points.ply).
# Prints one Markdown table (also $OUT/table.md).
#
#   scripts/reconstruct_table.sh [OUT_DIR]       (default out/reconstruct_table)
#
# Environment: SCANS (default 5), SIMS (default "sad zncc learned-stereo learned"; also "sift",
#   "descriptor" and "learned-concat", the paper's Table 2 rows), REFS (views that get a
#   depth map, default "all"), PLANES (default 192), WINDOW (classic window, default 9),
#   SIFT_WINDOW (default 64, the paper's), DESCRIPTOR_MODEL (default runs/descriptor),
#   CONCAT_MODEL (default runs/dense_concat: the concatenation-fusion network),
#   LEARNED_ARGS (default "--prune 16 --box-filter 5"; for the learned rows), SINGLE_VIEW (default 25), MPSIM,
#   PER_SCAN=1 (also print one table per scan, as the paper's Table 2 does per object),
#   PAPER_TABLE (1: print the paper's Table 1 beside ours, the default; 2: its Table 2),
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
SIFT_WINDOW=${SIFT_WINDOW:-64}
DESCRIPTOR_MODEL=${DESCRIPTOR_MODEL:-runs/descriptor}
CONCAT_MODEL=${CONCAT_MODEL:-runs/dense_concat}
mkdir -p "$OUT"
"$MPSIM" synth --config configs/synth_train.toml --first-scan 101 --scenes "$SCANS" --seed 8101 --out "$OUT/scans" >&2
rows="$OUT/rows.tsv"
: >"$rows"
for s in $(seq 101 $((100 + SCANS))); do
  dir="$OUT/scan$s"
  mkdir -p "$dir"
  sdir="$OUT/scans/Rectified/scan$s" # a DTU scan folder: the reader finds its root
  for sim in $SIMS; do
    # shellcheck disable=SC2206
    case $sim in
      learned | learned-stereo) args=(--similarity "$sim" $LEARNED_ARGS) ;;
      learned-concat) args=(--similarity learned --model "$CONCAT_MODEL" $LEARNED_ARGS) ;;
      sift) args=(--similarity sift --window "$SIFT_WINDOW") ;;
      descriptor) args=(--similarity descriptor --model "$DESCRIPTOR_MODEL") ;;
      sad | zncc) args=(--similarity "$sim" --window "$WINDOW") ;;
      *) echo "unknown similarity '$sim' in SIMS" >&2; exit 2 ;;
    esac
    args+=(--planes "$PLANES")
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
python3 - "$rows" "${PER_SCAN:-0}" "${PAPER_TABLE:-1}" "$SINGLE_VIEW" <<'PY' | tee "$OUT/table.md"
import json, sys, collections
acc = collections.defaultdict(list)
per_scan = collections.defaultdict(list)
for line in open(sys.argv[1]):
    scan, sim, kind, path, secs = line.rstrip("\n").split("\t")
    r = json.load(open(path))[0]
    m = (float(r["accuracy mean [mm]"]), float(r["accuracy median [mm]"]),
         float(r["completeness mean [mm]"]), float(r["completeness median [mm]"]),
         float(r["acc <20 %"]), float(r["comp <20 %"]), int(secs))
    acc[(sim, kind)].append(m)
    if kind == "fused":
        per_scan[scan].append((sim, m))
if sys.argv[2] == "1":
    # As the paper's Table 2: one block per object (here: per scan), the fused cloud, best in bold.
    print("| scan | similarity | acc. mean | acc. median | comp. mean | comp. median | s |")
    print("|---|---|---|---|---|---|---|")
    for scan in sorted(per_scan):
        rs = per_scan[scan]
        best = [min(m[i] for _, m in rs) for i in range(4)]
        for sim, m in rs:
            cells = [("**%.2f**" if m[i] == best[i] else "%.2f") % m[i] for i in range(4)]
            print("| %s | %s | %s | %d |" % (scan, sim, " | ".join(cells), m[6]))
    print()
print("| similarity | cloud | scans | acc. mean | acc. median | comp. mean | comp. median | points < 20 mm % | GT < 20 mm % | s / scan |")
print("|---|---|---|---|---|---|---|---|---|---|")
for (sim, kind), rs in sorted(acc.items()):
    m = [sum(c) / len(rs) for c in zip(*rs)]
    print(f"| {sim} | {kind} | {len(rs)} | {m[0]:.2f} | {m[1]:.2f} | {m[2]:.2f} | {m[3]:.2f} | {m[4]:.1f} | {m[5]:.1f} | {m[6]:.0f} |")
if sys.argv[3] == "2":
    print("\nThe paper's Table 2 (DTU objects, 5 views, real scans: different data; printed for the ordering only):\n")
    print("| object | similarity | acc. mean | acc. median | comp. mean | comp. median |")
    print("|---|---|---|---|---|---|")
    paper = {"BIRD": [(2.452, 0.380, 4.035, 1.105), (1.375, 0.365, 4.253, 1.332), (1.594, 0.415, 5.269, 1.845),
                      (1.844, 0.562, 4.387, 1.410), (1.605, 0.305, 4.358, 1.133), (1.881, 0.271, 4.167, 1.044)],
             "FLOWER": [(2.537, 1.143, 2.768, 1.407), (2.018, 1.106, 2.920, 1.467), (2.795, 1.183, 4.747, 2.480),
                        (3.049, 1.420, 4.224, 2.358), (2.033, 0.843, 2.609, 1.267), (1.973, 0.771, 2.609, 1.208)],
             "CAN": [(1.824, 0.664, 2.283, 1.156), (1.187, 0.628, 2.092, 1.098), (1.769, 0.874, 3.067, 1.726),
                     (2.411, 1.207, 3.003, 1.823), (1.082, 0.477, 1.896, 0.833), (1.123, 0.478, 1.982, 0.874)],
             "BUDDHA": [(0.849, 0.250, 1.119, 0.561), (0.688, 0.299, 1.208, 0.656), (0.696, 0.263, 1.347, 0.618),
                        (0.688, 0.299, 1.208, 0.656), (0.682, 0.231, 1.017, 0.473), (0.637, 0.206, 1.057, 0.475)]}
    for obj, rs in paper.items():
        for sim, m in zip(["SAD", "ZNCC", "SIFT", "LIFT", "OUR concat", "OUR"], rs):
            print("| %s | %s | %.3f | %.3f | %.3f | %.3f |" % ((obj, sim) + m))
else:
    print("\nThe paper's Table 1 (DTU, 20 objects, real scans: different data; printed for the ordering only):\n")
    print("| similarity | #views | acc. mean | acc. median | comp. mean | comp. median |")
    print("|---|---|---|---|---|---|")
    for row in [("SAD", "4×2", 1.868, 0.617, 2.534, 1.148), ("ZNCC", "4×2", 1.237, 0.577, 2.260, 1.025),
                ("OUR stereo", "4×2", 1.339, 0.453, 2.964, 1.391), ("OUR 5-view", "5", 1.356, 0.472, 2.126, 0.868)]:
        print("| %s | %s | %.3f | %.3f | %.3f | %.3f |" % row)
print("\nmm; means over the scans; DTU protocol with a 20 mm cut-off (no ObsMask, no ground plane: synthetic scans).")
print("'single' = one view's own cloud (view %s); 'fused' = mpsim reconstruct's fused.ply. s / scan: the reconstruction's time." % sys.argv[4])
PY
