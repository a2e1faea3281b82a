#!/usr/bin/env bash
# The paper's comparison (Sec. 4, Table 1, Fig. 4–6) in one run: every similarity — SAD, ZNCC,
# SIFT, the learned descriptor (our LIFT stand-in, runs/descriptor), learned-stereo (pairwise
# learned + consensus), the learned multi-view score at 3, 5 and 9 views with mean(+variance)
# fusion and at 5 views with concatenation (runs/dense_concat) — in the same sweep settings on
# held-out real scenes (depth-map metrics), plus two fused-cloud tables on synthetic DTU-layout
# scans (scripts/reconstruct_table.sh): Table 1's rows (SAD, ZNCC, learned-stereo, learned) with
# every view a reference, and Table 2's (SAD, ZNCC, SIFT, descriptor, learned concat, learned)
# per scan with every 4th view a reference (SIFT and the descriptor take 10–20× the learned
# sweep's time). One Markdown report with the paper's Tables 1 and 2 beside ours (different
# data: marked) and one figure per scene like Fig. 4–6 (`mpsim figure`).
#
#   scripts/reproduce_table1.sh [OUT_DIR]      (default out/table1; needs ../shared/data)
#
# Environment: MPSIM, DATA (../shared/data), PLANES (256), SCALE_MB (0.5 for Middlebury 2005,
#   the 2006 folders are ThirdSize already), SCALE_VIDEO (0.5), WINDOW (classic window, 9),
#   SIFT_WINDOW (64, the paper's), DESCRIPTOR_MODEL (runs/descriptor), CONCAT_MODEL
#   (runs/dense_concat), BUDGET_MODEL (runs/dense_mv2_snapshot: mean+variance fusion trained
#   for concat's budget, the like-for-like fusion comparison; empty skips it), LEARNED_ARGS
#   ("--prune 16 --box-filter 5"), SCENES (which groups: "mb2005 mb2006 hololens sun3d"),
#   SYNTH_SCANS (5; 0 skips the fused-cloud tables), TABLE2_SCANS (SYNTH_SCANS),
#   TABLE2_REFS (1,5,…,49: every 4th view), QUICK=1 (Art only at scale 0.25, 64 planes,
#   no synthetic scans: a smoke test), VIDEO_ERROR_THRESHOLD (0.2 m: video figures' error
#   saturation), REUSE=1 (keep runs that finished: resume a report).
set -euo pipefail
cd "$(dirname "$0")/.."
MPSIM=${MPSIM:-target/release/mpsim}
DATA=${DATA:-../shared/data}
OUT=${1:-${OUT:-out/table1}}
PLANES=${PLANES:-256}
SCALE_MB=${SCALE_MB:-0.5}
SCALE_VIDEO=${SCALE_VIDEO:-0.5}
WINDOW=${WINDOW:-9}
SIFT_WINDOW=${SIFT_WINDOW:-64}
DESCRIPTOR_MODEL=${DESCRIPTOR_MODEL:-runs/descriptor}
CONCAT_MODEL=${CONCAT_MODEL:-runs/dense_concat}
BUDGET_MODEL=${BUDGET_MODEL-runs/dense_mv2_snapshot}
LEARNED_ARGS=${LEARNED_ARGS:---prune 16 --box-filter 5}
SCENES=${SCENES:-mb2005 mb2006 hololens sun3d}
SYNTH_SCANS=${SYNTH_SCANS:-5}
TABLE2_SCANS=${TABLE2_SCANS:-$SYNTH_SCANS}
TABLE2_REFS=${TABLE2_REFS:-$(seq -s, 1 4 49)}
if [ "${QUICK:-0}" = 1 ]; then
  SCENES=mb2005; PLANES=64; SCALE_MB=0.25; SYNTH_SCANS=0; TABLE2_SCANS=0
fi
mkdir -p "$OUT/runs" "$OUT/figures/views"
# One metrics CSV per scene: their units differ (Middlebury mm, video m), and `eval --append`
# refuses to mix columns.
rm -f "$OUT"/metrics-*.csv "$OUT/metrics.csv"
t_start=$SECONDS

# tag | scene dir | format | reference | scale | views available
scenes=()
for g in $SCENES; do
  case $g in
    mb2005) scenes+=("Art|$DATA/middlebury2005/Art|middlebury2005|1|$SCALE_MB|7") ;;
    mb2006) for s in Midd2 Rocks1 Wood2; do scenes+=("$s|$DATA/middlebury2006/$s|middlebury2006|1|1|7"); done ;;
    hololens) scenes+=("HoloLens-00130|$DATA/hololens/000||00130|$SCALE_VIDEO|200") ;;
    sun3d) scenes+=("SUN3D-000970|$DATA/sun3d/fragment-1||000970|$SCALE_VIDEO|50") ;;
  esac
done

for entry in "${scenes[@]}"; do
  IFS='|' read -r tag dir fmt ref scale nviews <<<"$entry"
  csv="$OUT/metrics-$tag.csv"
  fmt_args=()
  [ -n "$fmt" ] && fmt_args=(--format "$fmt")
  fig_runs=()
  view_runs=() # the paper's Fig. 7: the mean-fusion network on 3, 5 and 9 views, no retraining
  # label | views | infer arguments
  rows=("SAD|5|--similarity sad --window $WINDOW"
        "ZNCC|5|--similarity zncc --window $WINDOW"
        "SIFT|5|--similarity sift --window $SIFT_WINDOW"
        "descriptor|5|--similarity descriptor --model $DESCRIPTOR_MODEL"
        "learned-stereo|5|--similarity learned-stereo $LEARNED_ARGS"
        "learned 3-view|3|--similarity learned $LEARNED_ARGS"
        "learned 5-view|5|--similarity learned $LEARNED_ARGS"
        "learned 9-view|9|--similarity learned $LEARNED_ARGS"
        "learned concat|5|--similarity learned --model $CONCAT_MODEL $LEARNED_ARGS")
  [ -n "$BUDGET_MODEL" ] && rows+=("learned 5-view, concat's budget|5|--similarity learned --model $BUDGET_MODEL $LEARNED_ARGS")
  for row in "${rows[@]}"; do
    IFS='|' read -r label views args <<<"$row"
    [ "$views" -gt "$nviews" ] && continue
    run="$OUT/runs/$tag-${label// /_}"
    # shellcheck disable=SC2086
    if [ "${REUSE:-0}" = 1 ] && [ -f "$run/depth.pfm" ] && [ -f "$run/sweep.json" ]; then
      : # REUSE=1: a finished run is kept (resume an interrupted report)
    elif ! "$MPSIM" infer --scene "$dir" "${fmt_args[@]}" --ref "$ref" --views "$views" --scale "$scale" \
      --planes "$PLANES" --out "$run" $args >"$run.log" 2>&1; then
      echo "FAILED: $tag $label (see $run.log)" >&2
      continue
    fi
    if ! "$MPSIM" eval --depth "$run/depth.pfm" --scene "$dir" "${fmt_args[@]}" --ref "$ref" --relative 5 \
      --label "$tag|$label" --csv "$csv" --append >>"$run.log" 2>&1; then
      echo "FAILED: eval of $tag $label (see $run.log)" >&2
      continue
    fi
    # The figure shows the shipped model's rows; the budget-matched control only in the tables.
    [ "$views" = 5 ] && [ "${label#*budget}" = "$label" ] && fig_runs+=("$label=$run")
    case $label in "learned 3-view" | "learned 5-view" | "learned 9-view") view_runs+=("$label=$run") ;; esac
    echo "$tag $label done" >&2
  done
  # Video depths are metres over 1–7 m rooms: the figure saturates at 0.2 m (≈ 5 % of a 4 m
  # depth, the video metric) on every frame alike, not at the default's 5 % of each frame's
  # depth-range middle.
  fig_args=()
  [ -z "$fmt" ] && fig_args=(--error-threshold "${VIDEO_ERROR_THRESHOLD:-0.2}")
  "$MPSIM" figure --scene "$dir" "${fmt_args[@]}" "${fig_args[@]}" --ref "$ref" --scale "$scale" \
    --title "$tag (held out), 5 views, $PLANES planes" --out "$OUT/figures/$tag.png" "${fig_runs[@]}" >&2
  if [ "${#view_runs[@]}" = 3 ]; then
    "$MPSIM" figure --scene "$dir" "${fmt_args[@]}" "${fig_args[@]}" --ref "$ref" --scale "$scale" \
      --title "$tag: learned, 3 / 5 / 9 views" \
      --out "$OUT/figures/views/$tag.png" "${view_runs[@]}" >&2
  fi
done

if [ "$SYNTH_SCANS" -gt 0 ]; then
  SCANS=$SYNTH_SCANS SIMS="sad zncc learned-stereo learned" PLANES=192 \
    scripts/reconstruct_table.sh "$OUT/reconstruct" >"$OUT/reconstruct.log" 2>&1 || echo "FAILED: reconstruct table (see $OUT/reconstruct.log)" >&2
fi
if [ "$TABLE2_SCANS" -gt 0 ]; then
  SCANS=$TABLE2_SCANS SIMS="sad zncc sift descriptor learned-concat learned" PLANES=192 REFS=$TABLE2_REFS \
    PER_SCAN=1 PAPER_TABLE=2 SIFT_WINDOW=$SIFT_WINDOW DESCRIPTOR_MODEL=$DESCRIPTOR_MODEL CONCAT_MODEL=$CONCAT_MODEL \
    scripts/reconstruct_table.sh "$OUT/table2" >"$OUT/table2.log" 2>&1 || echo "FAILED: Table 2 (see $OUT/table2.log)" >&2
fi

python3 - "$OUT" "$((SECONDS - t_start))" <<'PY'
import csv, sys, os, glob
out, secs = sys.argv[1], int(sys.argv[2])
rows = [r for path in sorted(glob.glob(os.path.join(out, "metrics-*.csv"))) for r in csv.DictReader(open(path))]
lines = ["# The paper's comparison, reproduced on held-out real scenes and synthetic scans", ""]
lines += ["Generated by `scripts/reproduce_table1.sh` in %d s. All similarities share the sweep settings (views, planes, scale, sub-pixel); the learned rows use the shipped model." % secs, ""]
lines += ["## Depth maps (held-out real scenes)", "",
          "| scene | similarity | ≤1 plane % | ≤2 planes % (100 − bad-2 on Middlebury) | ≤5 % of depth | MAE |", "|---|---|---|---|---|---|"]
def col(r, *names, unit=False):
    for n in names:
        for k in r:
            if k.startswith(n):
                return r[k] + (" " + k[k.find("[") + 1:k.find("]")] if unit and "[" in k else "")
    return "?"
for r in rows:
    scene, label = r.get("label", "?|?").split("|", 1)
    lines.append("| %s | %s | %s | %s | %s | %s |" % (scene, label, col(r, "≤1 plane"), col(r, "≤2 planes"), col(r, "≤5% of depth", "≤5 % of depth"), col(r, "MAE", unit=True)))
lines += ["", "Figures (reference, GT, each 5-view similarity's depth and log-scaled error, dark blue 0 → dark red at the threshold):", ""]
for f in sorted(os.listdir(os.path.join(out, "figures"))):
    if f.endswith(".png"):
        lines.append("![%s](figures/%s)" % (f[:-4], f))
views = sorted(os.listdir(os.path.join(out, "figures", "views")))
if views:
    lines += ["", "As the paper's Fig. 7, the mean-fusion network (trained on 5 views) on 3, 5 and 9 views, where the scene has 9:", ""]
    lines += ["![%s, 3/5/9 views](figures/views/%s)" % (f[:-4], f) for f in views]
table = os.path.join(out, "reconstruct", "table.md")
lines += ["", "## Fused clouds (synthetic DTU-layout scans), beside the paper's Table 1", ""]
lines += [open(table).read() if os.path.exists(table) else "(not run: SYNTH_SCANS=0)"]
table2 = os.path.join(out, "table2", "table.md")
lines += ["", "## Fused clouds per scan, all six similarities (synthetic DTU-layout scans, every 4th view a reference), beside the paper's Table 2", ""]
lines += [open(table2).read() if os.path.exists(table2) else "(not run: TABLE2_SCANS=0)"]
open(os.path.join(out, "report.md"), "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY
