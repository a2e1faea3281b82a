#!/usr/bin/env bash
# mpsim's learned similarity against the PyTorch CPU peer (../shared/peers/torch_bench.py): the
# same networks and shapes, the two sides alternating ROUNDS times in this shell (torch, mpsim,
# torch, mpsim, …), then one Markdown table per key (paper_train_sps, paper_sweep_sps,
# tiny_train_sps, tiny_sweep_sps, dense_sweep_sps — the shipped net's geometry, whose peer is
# scripts/torch_dense_tile.py —, sgemm_gflops): each side's median over the rounds and the
# median, lowest and highest of the per-round ratios. Why rounds: on these VMs the clock of a
# whole run swings up to 2× within minutes (the same binary measured 3639 and 7852 paper
# scores/s ten minutes apart), so one torch run beside one mpsim run can be off by that much;
# a ratio from neighbouring runs, repeated, is what the table trusts.
#
#   scripts/bench_vs_torch.sh [OUT_DIR]       (default out/bench_vs_torch; needs python3 + torch)
#
# Environment: MPSIM (binary, default target/release/mpsim), THREADS (default 2, both sides),
# REPS (timed repetitions inside each run, default 3, both sides), ROUNDS (default 3), MAP_PLANES
# (planes of mpsim's whole-depth-map rows, default 16; 0 leaves them out: they are not peer
# keys), PEER (default ../shared/peers/torch_bench.py), TORCH_JSON / MPSIM_JSON: read that side's
# JSON from this file instead of running it (one round: a saved run, or a test of the table).
set -euo pipefail
cd "$(dirname "$0")/.."
MPSIM=${MPSIM:-target/release/mpsim}
PEER=${PEER:-../shared/peers/torch_bench.py}
DENSE_PEER=${DENSE_PEER:-scripts/torch_dense_tile.py}
THREADS=${THREADS:-2}
REPS=${REPS:-3}
ROUNDS=${ROUNDS:-3}
MAP_PLANES=${MAP_PLANES:-16}
OUT=${1:-out/bench_vs_torch}
mkdir -p "$OUT"
if [ -n "${TORCH_JSON:-}${MPSIM_JSON:-}" ]; then
  ROUNDS=1
fi

pairs=()
for round in $(seq 1 "$ROUNDS"); do
  torch_json=${TORCH_JSON:-}
  if [ -z "$torch_json" ]; then
    torch_json="$OUT/torch-$round.json"
    echo "round $round/$ROUNDS torch: python3 $PEER --threads $THREADS --reps $REPS" >&2
    # The peer prints one JSON line; keep the last line that looks like one (torch may warn).
    python3 "$PEER" --threads "$THREADS" --reps "$REPS" | grep '^{' | tail -n 1 >"$torch_json.tmp"
    # The shipped net's geometry is not in the shared peer: our own peer of its tile, merged in.
    python3 "$DENSE_PEER" --threads "$THREADS" --reps "$REPS" | grep '^{' | tail -n 1 >"$torch_json.dense"
    python3 -c 'import json, sys; a = json.loads(open(sys.argv[1]).read()); a.update(json.loads(open(sys.argv[2]).read())); print(json.dumps(a))' \
      "$torch_json.tmp" "$torch_json.dense" >"$torch_json.merged"
    rm -f "$torch_json.tmp" "$torch_json.dense"
    mv "$torch_json.merged" "$torch_json"
  fi
  mpsim_json=${MPSIM_JSON:-}
  if [ -z "$mpsim_json" ]; then
    mpsim_json="$OUT/mpsim-$round.json"
    echo "round $round/$ROUNDS mpsim: $MPSIM bench --suite learned --threads $THREADS --repeats $REPS --map-planes $MAP_PLANES" >&2
    "$MPSIM" bench --suite learned --threads "$THREADS" --repeats "$REPS" --map-planes "$MAP_PLANES" \
      --json "$mpsim_json" >&2
  fi
  pairs+=("$mpsim_json" "$torch_json")
done

python3 - "${pairs[@]}" <<'PY'
import json, statistics, sys
keys = ["paper_train_sps", "paper_sweep_sps", "tiny_train_sps", "tiny_sweep_sps", "dense_sweep_sps", "sgemm_gflops"]
what = {"paper_train_sps": "samples/s", "paper_sweep_sps": "scores/s", "tiny_train_sps": "samples/s",
        "tiny_sweep_sps": "scores/s", "dense_sweep_sps": "scores/s", "sgemm_gflops": "GFLOP/s"}

def load(path, side):
    try:
        with open(path) as f:
            text = f.read().strip()
        data = json.loads(text.splitlines()[-1] if side == "torch" else text)
    except (OSError, ValueError, IndexError) as e:
        sys.exit(f"{path}: cannot read the {side} JSON: {e}")
    if side == "mpsim":
        if not isinstance(data, dict) or not isinstance(data.get("keys"), dict):
            sys.exit(f"{path}: no 'keys' object (written by an mpsim without --json keys?)")
        data = data["keys"]
    if not isinstance(data, dict):
        sys.exit(f"{path}: expected a JSON object of numbers")
    return data

files = sys.argv[1:]
rounds = [(load(files[i], "mpsim"), load(files[i + 1], "torch")) for i in range(0, len(files), 2)]
num = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)
fmt = lambda v: "n/a" if v is None else f"{v:.1f}"
rows = []
for k in keys:
    ms = [m[k] for m, _ in rounds if num(m.get(k))]
    ts = [t[k] for _, t in rounds if num(t.get(k))]
    ratios = [m[k] / t[k] for m, t in rounds if num(m.get(k)) and num(t.get(k)) and t[k] > 0]
    med = lambda v: statistics.median(v) if v else None
    spread = f"{min(ratios):.2f}–{max(ratios):.2f}" if len(ratios) > 1 else "–"
    ratio = f"{med(ratios):.2f}" if ratios else "n/a"
    rows.append([k, what[k], fmt(med(ms)), fmt(med(ts)), ratio, spread])
head = ["key", "unit", "mpsim (median)", "torch (median)", "mpsim / torch (median of rounds)", "range"]
w = [max(len(r[i]) for r in rows + [head]) for i in range(len(head))]
line = lambda cells: "| " + " | ".join(c.ljust(w[i]) for i, c in enumerate(cells)) + " |"
print(f"{len(rounds)} round(s), torch and mpsim alternating")
print(line(head))
print("|" + "|".join("-" * (x + 2) for x in w) + "|")
for r in rows:
    print(line(r))
missing = [k for k in keys if not any(num(m.get(k)) for m, _ in rounds)]
if missing:
    print(f"\nmpsim has no value for {', '.join(missing)} (--no-paper-model, or not the peer's shapes)")
PY
