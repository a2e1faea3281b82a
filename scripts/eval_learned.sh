#!/usr/bin/env bash
# The learned similarity against the BEST classic configuration chosen on the same data, on
# scenes held out of training, at the same resolution and planes, for 3, 5 and 9 views (9 only
# where the scene has ≥ 9 views). The classic grid: SAD/ZNCC × window {5, 9, 15, 32} ×
# consensus {mean, bestk:2} × box filter {none, 5} (bestk:2 is left out at 3 views, where it is
# the mean of the same two pairs). One sweep per similarity × window × consensus gives every
# BOXES filter (`mpsim infer --also-filters`: each map exactly the one its own sweep gives).
# Choosing the classic configuration on the evaluation data favours the classic side; the
# learned side has one fixed model.
#
# Metrics (one per scene family, both over all GT-valid pixels; a pixel without an estimate is
# a miss):
#   Middlebury   bad-2: % of GT pixels more than 2 px of full-resolution disparity off, lower is
#                better. With the scene's own depth range and 256 planes, 1 plane step = 1 px of
#                full-resolution disparity (2005 and 2006 layouts), so bad-2 = 100 − "≤2 planes %".
#   video        % of GT pixels within 5 % of the GT depth, higher is better.
# For a scene with several frames (video) a configuration's metric is its mean over the frames,
# and the classic configuration is chosen on that mean.
#
#   scripts/eval_learned.sh [OUT_DIR]        (default $OUT or out/eval_learned; needs ../shared/data)
#
# Prints ONE Markdown table at the end (also $OUT/summary.md, $OUT/summary.csv); the per-run
# metrics are in $OUT/metrics-<scene>.csv (one CSV per scene: their units differ). Its last
# column pairs the frames: the learned cost's mean lead over the best classic configuration
# (positive: learned better), a 95 % bootstrap interval over the frames where there are ≥ 3,
# and the frames it wins, so a scene's verdict can be told from its frame-to-frame noise.
#
# Environment:
#   MPSIM      binary (default target/release/mpsim)
#   MODEL      model.bpk for the learned runs (default: none, i.e. mpsim's default model)
#   DATA       shared data (default ../shared/data)
#   OUT        output folder (default out/eval_learned; the first argument wins)
#   PARTS      scene groups to run (default "mb2005 mb2006 hololens sun3d"; "custom": SCENES)
#   SCENES     your own scenes with GT depth maps, for PARTS "custom": space-separated
#              DIR:REFS:METRIC entries, REFS comma-separated reference views, METRIC bad2
#              (100 − "≤2 planes %": 2 px of disparity on a Middlebury-style rig at 256
#              planes) or rel5 (≤5 % of the GT depth); the layout is detected; a scene's
#              metric is the mean over its REFS. Views a scene lacks fail their runs (set
#              VIEWS), e.g. SCENES="/data/kitchen:12,40:rel5 /data/rig:1:bad2" PARTS=custom
#   PLANES     depth planes (default 256; bad-2 = 100 − "≤2 planes %" holds only at 256)
#   SCALE      one image scale for every part, overriding the three below
#   SCALE_MB2005 (default 0.5), SCALE_MB2006 (default 1: the folders are ThirdSize already),
#   SCALE_VIDEO (default 0.5), SCALE_CUSTOM (default 0.5)
#   MB2005_SCENES "Art", MB2006_SCENES "Midd2 Rocks1 Wood2"
#   MB_REFS    Middlebury reference views (default "1"; "1 5": both views with GT, a scene's
#              metric is then the mean over them, as over a video's frames)
#   HOLOLENS_FRAMES "00110 00120 00130 00140 00150", SUN3D_FRAMES "000965 000970 000975 000980"
#   VIEWS "3 5 9"; SIMS "sad zncc"; WINDOWS "5 9 15 32"; CONSENSUS "mean bestk:2"; BOXES "0 5"
#              (a BOXES entry "NgE" is the guided filter, --box-filter N --guided-eps E)
#   LEARNED    1 (default) runs the learned similarity, 0 the classic grid only
#   LEARNED_ARGS extra infer arguments of the learned runs, e.g. "--prune 16" (the cascade);
#              without them the learned runs use infer's default, the preset for the scene's
#              layout (README, "Presets": video for the posed-video frames, stills for
#              Middlebury), or with MODEL set the paper's bare sweep ("--preset auto" gives
#              a model of your own the presets)
#   SWEEP_ARGS extra infer arguments of every sweep, classic and learned alike, e.g.
#              "--align-sources" (drifting video poses; docs/results.md, "Sources aligned to each other")
#   LEARNED_SIMILARITY  learned (default) or learned-stereo (the network on pairs + --consensus)
#   LEARNED_TAG  names the learned runs "learned-TAG" (default "learned"), so several learned
#              settings can share one $OUT and its classic runs (REUSE=1): the table of each
#              invocation compares its own learned setting with the best classic one
#   REUSE=1    keep a run whose folder already holds depth.pfm + sweep.json (resume a long run)
#   RUNS       folder of the run folders (default $OUT/runs): with REUSE=1, re-evaluate another
#              OUT's runs into this OUT's tables without sweeping again
#   ALIGN=1    evaluate with `mpsim eval --align-scale` (each depth map scaled by its median
#              GT / predicted depth first): scale-invariant, for video whose pose scale drifts
#              (`mpsim check-gt`); the bar's metric is the unaligned one
#   TABLE_ONLY=1  print the table from the files in $OUT without running anything
set -euo pipefail
cd "$(dirname "$0")/.."
MPSIM=${MPSIM:-target/release/mpsim}
DATA=${DATA:-../shared/data}
OUT=${1:-${OUT:-out/eval_learned}}
PARTS=${PARTS:-mb2005 mb2006 hololens sun3d}
PLANES=${PLANES:-256}
SCALE_MB2005=${SCALE:-${SCALE_MB2005:-0.5}}
SCALE_MB2006=${SCALE:-${SCALE_MB2006:-1}}
SCALE_VIDEO=${SCALE:-${SCALE_VIDEO:-0.5}}
SCALE_CUSTOM=${SCALE:-${SCALE_CUSTOM:-0.5}}
SCENES=${SCENES:-}
MB2005_SCENES=${MB2005_SCENES:-Art}
MB2006_SCENES=${MB2006_SCENES:-Midd2 Rocks1 Wood2}
MB_REFS=${MB_REFS:-1}
HOLOLENS_FRAMES=${HOLOLENS_FRAMES:-00110 00120 00130 00140 00150}
SUN3D_FRAMES=${SUN3D_FRAMES:-000965 000970 000975 000980}
VIEWS=${VIEWS:-3 5 9}
SIMS=${SIMS:-sad zncc}
WINDOWS=${WINDOWS:-5 9 15 32}
CONSENSUS=${CONSENSUS:-mean bestk:2}
BOXES=${BOXES:-0 5}
LEARNED=${LEARNED:-1}
REUSE=${REUSE:-0}
RUNS=${RUNS:-$OUT/runs}
ALIGN=${ALIGN:-0}
align_args=()
[ "$ALIGN" = 1 ] && align_args=(--align-scale)
TABLE_ONLY=${TABLE_ONLY:-0}
mkdir -p "$OUT"
failed=0

# One line per run in $OUT/runs-<part>.tsv: scene, metric, frame, views, kind, config, label, csv.
# The table is built from these files and the metric CSVs.
run_dir() { # scene_tag ref views config → the run folder
  echo "$RUNS/$1-$2-n$3-$4"
}

done_run() { # run folder → true when REUSE=1 and it holds a finished run
  [ "$REUSE" = 1 ] && [ -f "$1/depth.pfm" ] && [ -f "$1/sweep.json" ]
}

sweep() { # scene_dir format ref views scale run log [infer args...]: false (counted) on failure
  local dir=$1 fmt=$2 ref=$3 views=$4 scale=$5 run=$6 log=$7
  shift 7
  local fmt_args=()
  [ -n "$fmt" ] && fmt_args=(--format "$fmt")
  if ! "$MPSIM" infer --scene "$dir" "${fmt_args[@]}" --ref "$ref" --views "$views" --scale "$scale" \
    --planes "$PLANES" --out "$run" ${SWEEP_ARGS:-} "$@" >"$log" 2>&1; then
    echo "FAILED: $(basename "$run") (see $log)" >&2
    failed=$((failed + 1))
    return 1
  fi
}

measure() { # part scene_tag scene_dir format ref views metric kind config log: eval one run folder
  local part=$1 tag=$2 dir=$3 fmt=$4 ref=$5 views=$6 metric=$7 kind=$8 config=$9 log=${10}
  local label="$tag-$ref-n$views-$config"
  local run="$RUNS/$label" csv="$OUT/metrics-$tag.csv"
  local fmt_args=()
  [ -n "$fmt" ] && fmt_args=(--format "$fmt")
  if [ ! -f "$run/depth.pfm" ]; then
    echo "FAILED: $label has no depth.pfm (see $log)" >&2
    failed=$((failed + 1))
    return 0
  fi
  if ! "$MPSIM" eval --depth "$run/depth.pfm" --scene "$dir" "${fmt_args[@]}" --ref "$ref" --label "$label" \
    "${align_args[@]}" --csv "$csv" --append >>"$log" 2>&1; then
    echo "FAILED: eval of $label (see $log)" >&2
    failed=$((failed + 1))
    return 0
  fi
  printf '%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\n' "$tag" "$metric" "$ref" "$views" "$kind" "$config" "$label" "$csv" \
    >>"$OUT/runs-$part.tsv"
}

one() { # part scene_tag scene_dir format ref views scale metric kind config [infer args...]
  local part=$1 tag=$2 dir=$3 fmt=$4 ref=$5 views=$6 scale=$7 metric=$8 kind=$9 config=${10}
  shift 10
  local run log="$OUT/logs/$tag-$ref-n$views-$config.log" t0=$SECONDS
  run=$(run_dir "$tag" "$ref" "$views" "$config")
  if ! done_run "$run"; then
    sweep "$dir" "$fmt" "$ref" "$views" "$scale" "$run" "$log" "$@" || return 0
  fi
  measure "$part" "$tag" "$dir" "$fmt" "$ref" "$views" "$metric" "$kind" "$config" "$log"
  echo "$tag-$ref-n$views-$config: $((SECONDS - t0)) s" >&2
}

filter_args() { # BOXES entry → infer's filter flags ("NgE": the guided filter, ε E, over N×N)
  local box=$1
  echo "--box-filter ${box%g*}"
  [ "$box" != "${box#*g}" ] && echo "--guided-eps ${box#*g}"
  return 0
}

unit() { # part scene_tag scene_dir format ref views scale metric: the classic grid + the learned run
  local part=$1 tag=$2 dir=$3 fmt=$4 ref=$5 views=$6 scale=$7 metric=$8
  local boxes=($BOXES)
  for sim in $SIMS; do
    for win in $WINDOWS; do
      for cons in $CONSENSUS; do
        [ "$cons" = bestk:2 ] && [ "$views" -le 3 ] && continue
        # One sweep per similarity, window and consensus: the first BOXES entry is its filter,
        # the others come from the same costs (--also-filters), each exactly its own sweep.
        local prefix="$sim-w$win-${cons/:/}" todo=0 box t0=$SECONDS
        local log="$OUT/logs/$tag-$ref-n$views-$prefix.log"
        for box in "${boxes[@]}"; do
          done_run "$(run_dir "$tag" "$ref" "$views" "$prefix-box$box")" || todo=1
        done
        if [ "$todo" = 1 ]; then
          local also=(${boxes[@]:1})
          local also_args=()
          if [ ${#also[@]} -gt 0 ]; then
            also_args=(--also-filters "$(IFS=,; echo "${also[*]}")"
              --also-out "$(run_dir "$tag" "$ref" "$views" "$prefix-box{filter}")")
          fi
          # shellcheck disable=SC2046 # filter_args prints separate words on purpose
          sweep "$dir" "$fmt" "$ref" "$views" "$scale" "$(run_dir "$tag" "$ref" "$views" "$prefix-box${boxes[0]}")" \
            "$log" --similarity "$sim" --window "$win" --consensus "$cons" $(filter_args "${boxes[0]}") \
            "${also_args[@]}" || continue
        fi
        for box in "${boxes[@]}"; do
          measure "$part" "$tag" "$dir" "$fmt" "$ref" "$views" "$metric" classic "$prefix-box$box" "$log"
        done
        echo "$tag-$ref-n$views-$prefix (${#boxes[@]} filters): $((SECONDS - t0)) s" >&2
      done
    done
  done
  if [ "$LEARNED" = 1 ]; then
    local model_args=()
    [ -n "${MODEL:-}" ] && model_args=(--model "$MODEL")
    one "$part" "$tag" "$dir" "$fmt" "$ref" "$views" "$scale" "$metric" learned "learned${LEARNED_TAG:+-$LEARNED_TAG}" \
      --similarity "${LEARNED_SIMILARITY:-learned}" "${model_args[@]}" ${LEARNED_ARGS:-}
  fi
}

views_of() { # scene view count → the VIEWS that fit
  local n=$1 v out=""
  for v in $VIEWS; do [ "$v" -le "$n" ] && out="$out $v"; done
  echo "$out"
}

# A part's CSVs and run list are rewritten when it runs.
start_part() { # part scene_tag...
  local part=$1
  shift
  rm -f "$OUT/runs-$part.tsv"
  for tag in "$@"; do rm -f "$OUT/metrics-$tag.csv"; done
  : >"$OUT/runs-$part.tsv"
}

if [ "$TABLE_ONLY" != 1 ]; then
  mkdir -p "$RUNS" "$OUT/logs"
  for part in $PARTS; do
    case $part in
      mb2005)
        start_part mb2005 $MB2005_SCENES
        for s in $MB2005_SCENES; do
          for r in $MB_REFS; do
            for v in $(views_of 7); do
              unit mb2005 "$s" "$DATA/middlebury2005/$s" middlebury2005 "$r" "$v" "$SCALE_MB2005" bad2
            done
          done
        done ;;
      mb2006)
        start_part mb2006 $MB2006_SCENES
        for s in $MB2006_SCENES; do
          for r in $MB_REFS; do
            for v in $(views_of 7); do
              unit mb2006 "$s" "$DATA/middlebury2006/$s" middlebury2006 "$r" "$v" "$SCALE_MB2006" bad2
            done
          done
        done ;;
      hololens)
        start_part hololens HoloLens
        n=$(find "$DATA/hololens/000/images" -name '*.png' | wc -l)
        for f in $HOLOLENS_FRAMES; do
          for v in $(views_of "$n"); do
            unit hololens HoloLens "$DATA/hololens/000" video "$f" "$v" "$SCALE_VIDEO" rel5
          done
        done ;;
      sun3d)
        start_part sun3d SUN3D
        n=$(find "$DATA/sun3d/fragment-1/images" -name '*.png' | wc -l)
        for f in $SUN3D_FRAMES; do
          for v in $(views_of "$n"); do
            unit sun3d SUN3D "$DATA/sun3d/fragment-1" video "$f" "$v" "$SCALE_VIDEO" rel5
          done
        done ;;
      custom)
        [ -n "$SCENES" ] || { echo "PARTS custom needs SCENES=\"DIR:REFS:METRIC ...\"" >&2; exit 2; }
        tags=()
        for e in $SCENES; do
          IFS=: read -r dir refs metric extra <<<"$e"
          if [ -z "$refs" ] || [ -n "$extra" ] || { [ "$metric" != bad2 ] && [ "$metric" != rel5 ]; }; then
            echo "SCENES entry '$e': expected DIR:REFS:METRIC with METRIC bad2 or rel5" >&2
            exit 2
          fi
          [ -d "$dir" ] || { echo "SCENES entry '$e': $dir is not a folder" >&2; exit 2; }
          tags+=("$(basename "$dir")")
        done
        start_part custom "${tags[@]}"
        for e in $SCENES; do
          IFS=: read -r dir refs metric <<<"$e"
          for r in ${refs//,/ }; do
            for v in $VIEWS; do
              unit custom "$(basename "$dir")" "$dir" "" "$r" "$v" "$SCALE_CUSTOM" "$metric"
            done
          done
        done ;;
      *) echo "unknown part '$part' (parts: mb2005 mb2006 hololens sun3d custom)" >&2; exit 2 ;;
    esac
  done
fi

tsvs=()
for part in $PARTS; do
  [ -f "$OUT/runs-$part.tsv" ] && tsvs+=("$OUT/runs-$part.tsv")
done
if [ ${#tsvs[@]} -eq 0 ]; then
  echo "no runs in $OUT for parts: $PARTS" >&2
  exit 1
fi
python3 - "$OUT" "$PLANES" "$ALIGN" "${tsvs[@]}" <<'EOF'
import csv, sys
out, planes, align, tsvs = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "1", sys.argv[4:]
COLUMN = {"bad2": "≤2 planes %", "rel5": "≤5% of depth %"}
NAME = {"bad2": "bad-2 %", "rel5": "≤5 % of depth %"}

rows_by_csv = {}
def metric_of(path, label, metric):
    if path not in rows_by_csv:
        with open(path, newline="") as f:
            rows_by_csv[path] = {r["label"]: r for r in csv.DictReader(f)}
    r = rows_by_csv[path].get(label)
    if r is None:
        sys.exit(f"{path}: no row labelled {label}")
    col = COLUMN[metric]
    if col not in r:
        sys.exit(f"{path}: no column '{col}' (an mpsim eval without it?)")
    v = float(r[col])
    return 100.0 - v if metric == "bad2" else v

# (scene, views) → {(kind, config): {frame: metric}}.
units, metric_kind, frames = {}, {}, {}
for tsv in tsvs:
    with open(tsv) as f:
        for line in f:
            scene, metric, ref, views, kind, config, label, path = line.rstrip("\n").split("\t")
            key = (scene, int(views))
            units.setdefault(key, {}).setdefault((kind, config), {})[ref] = metric_of(path, label, metric)
            metric_kind[key] = metric
            frames.setdefault(key, set()).add(ref)

import random
def paired(metric, learned, classic):
    """Per frame, learned's lead over the classic configuration (positive: learned better, in
    the metric's points), as (frames won, mean lead, 95 % bootstrap interval of the mean lead;
    None below 3 frames). The interval resamples frames (2000 draws, fixed seed), so it says how
    much the mean could move with other frames of the same scene; it ignores that the classic
    side was picked as the best of its grid on these very frames, which biases it upward."""
    refs = sorted(learned)
    lead = [(learned[r] - classic[r]) * (-1 if metric == "bad2" else 1) for r in refs]
    won = sum(1 for d in lead if d > 0)
    mean = sum(lead) / len(lead)
    if len(lead) < 3:
        return won, mean, None
    rng = random.Random(2017)
    draws = sorted(sum(rng.choice(lead) for _ in lead) / len(lead) for _ in range(2000))
    return won, mean, (draws[49], draws[1949])

better = lambda metric, a, b: a < b if metric == "bad2" else a > b
table = []
for (scene, views), runs in units.items():
    metric = metric_kind[(scene, views)]
    n = len(frames[(scene, views)])
    mean = lambda xs: sum(xs) / len(xs)
    # Only configurations measured on every frame compete.
    classic = {c: mean(list(v.values())) for (k, c), v in runs.items() if k == "classic" and len(v) == n}
    learned_runs = [v for (k, c), v in runs.items() if k == "learned" and len(v) == n]
    learned = [mean(list(v.values())) for v in learned_runs]
    best = None
    for c, v in classic.items():
        if best is None or better(metric, v, best[1]):
            best = (c, v)
    l = learned[0] if learned else None
    lead = "n/a"
    if best is not None and l is not None:
        won, m, ci = paired(metric, learned_runs[0], runs[("classic", best[0])])
        lead = f"{m:+.2f}" + (f" [{ci[0]:+.2f}, {ci[1]:+.2f}]" if ci else "") + f", {won}/{n}"
    if best is None and l is None:
        continue
    if best is None or l is None:
        winner = "n/a"
    elif abs(best[1] - l) < 0.05:
        winner = "tie"
    else:
        winner = "learned" if better(metric, l, best[1]) else "classic"
    table.append([scene, str(views), str(n), NAME[metric],
                  best[0] if best else "n/a", f"{best[1]:.2f}" if best else "n/a",
                  f"{l:.2f}" if l is not None else "n/a", winner, lead])

head = ["scene", "views", "frames", "metric", "best classic", "classic", "learned", "winner",
        "learned's lead [95 % CI], frames won"]
w = [max(len(r[i]) for r in table + [head]) for i in range(len(head))]
fmt = lambda cells: "| " + " | ".join(c.ljust(w[i]) for i, c in enumerate(cells)) + " |"
md = [fmt(head), "|" + "|".join("-" * (x + 2) for x in w) + "|"] + [fmt(r) for r in table]
notes = ["", "bad-2: % of GT pixels > 2 px of full-resolution disparity off (lower is better); "
             "≤5 % of depth: % of GT pixels within 5 % of the GT depth (higher is better). "
             "Several frames: mean over the frames; the best classic configuration is chosen on that mean.",
         "Lead: learned minus the best classic configuration per frame, in points, positive where learned is better; "
             "the interval is a 95 % bootstrap over the frames (3 or more), and it ignores that the classic side "
             "was chosen on these frames."]
if align:
    notes.append("Scale-aligned (ALIGN=1): each depth map was multiplied by its median GT / predicted depth before measuring.")
if planes != 256:
    notes.append(f"{planes} planes: bad-2 here is 100 − '≤2 planes %', which is 2 px of disparity only at 256 planes.")
text = "\n".join(md + notes) + "\n"
print(text, end="")
import io, os
def write_atomic(path, data):  # temp + rename, as mpsim writes its outputs
    with open(path + ".tmp", "w", newline="") as f:
        f.write(data)
    os.replace(path + ".tmp", path)
write_atomic(f"{out}/summary.md", text)
buf = io.StringIO()
wr = csv.writer(buf)
wr.writerow(head)
wr.writerows(table)
write_atomic(f"{out}/summary.csv", buf.getvalue())
EOF
if [ "$failed" -gt 0 ]; then
  echo "$failed run(s) failed; see $OUT/logs" >&2
  exit 1
fi
