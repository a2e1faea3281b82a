#!/usr/bin/env bash
# mpsim's learned similarity against the PyTorch CPU peer (../shared/peers/torch_bench.py): the
# same networks and shapes measured one right after the other in this shell, then one Markdown
# table of mpsim / torch per key (paper_train_sps, paper_sweep_sps, tiny_train_sps,
# tiny_sweep_sps, sgemm_gflops). Run it with nothing else busy: absolute numbers on a shared
# machine are noisy, ratios from one run much less so.
#
#   scripts/bench_vs_torch.sh [OUT_DIR]       (default out/bench_vs_torch; needs python3 + torch)
#
# Environment: MPSIM (binary, default target/release/mpsim), THREADS (default 2, both sides),
# REPS (timed repetitions, default 3, both sides), PEER (default ../shared/peers/torch_bench.py),
# TORCH_JSON / MPSIM_JSON: read that side's JSON from this file instead of running it (a saved
# run, or a test of the table).
set -euo pipefail
cd "$(dirname "$0")/.."
MPSIM=${MPSIM:-target/release/mpsim}
PEER=${PEER:-../shared/peers/torch_bench.py}
THREADS=${THREADS:-2}
REPS=${REPS:-3}
OUT=${1:-out/bench_vs_torch}
mkdir -p "$OUT"

torch_json=${TORCH_JSON:-}
if [ -z "$torch_json" ]; then
  torch_json="$OUT/torch.json"
  echo "torch: python3 $PEER --threads $THREADS --reps $REPS" >&2
  # The peer prints one JSON line; keep the last line that looks like one (torch may warn).
  python3 "$PEER" --threads "$THREADS" --reps "$REPS" | grep '^{' | tail -n 1 >"$torch_json.tmp"
  mv "$torch_json.tmp" "$torch_json"
fi
mpsim_json=${MPSIM_JSON:-}
if [ -z "$mpsim_json" ]; then
  mpsim_json="$OUT/mpsim.json"
  echo "mpsim: $MPSIM bench --suite learned --threads $THREADS --repeats $REPS" >&2
  "$MPSIM" bench --suite learned --threads "$THREADS" --repeats "$REPS" --json "$mpsim_json" >&2
fi

python3 - "$mpsim_json" "$torch_json" <<'EOF'
import json, sys
keys = ["paper_train_sps", "paper_sweep_sps", "tiny_train_sps", "tiny_sweep_sps", "sgemm_gflops"]
what = {"paper_train_sps": "samples/s", "paper_sweep_sps": "scores/s", "tiny_train_sps": "samples/s",
        "tiny_sweep_sps": "scores/s", "sgemm_gflops": "GFLOP/s"}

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

m, t = load(sys.argv[1], "mpsim"), load(sys.argv[2], "torch")
fmt = lambda v: "n/a" if not isinstance(v, (int, float)) else f"{v:.1f}"
rows = []
for k in keys:
    a, b = m.get(k), t.get(k)
    ratio = f"{a / b:.2f}" if isinstance(a, (int, float)) and isinstance(b, (int, float)) and b > 0 else "n/a"
    rows.append([k, what[k], fmt(a), fmt(b), ratio])
head = ["key", "unit", "mpsim", "torch", "mpsim / torch"]
w = [max(len(r[i]) for r in rows + [head]) for i in range(len(head))]
line = lambda cells: "| " + " | ".join(c.ljust(w[i]) for i, c in enumerate(cells)) + " |"
print(line(head))
print("|" + "|".join("-" * (x + 2) for x in w) + "|")
for r in rows:
    print(line(r))
missing = [k for k in keys if k not in m]
if missing:
    print(f"\nmpsim has no value for {', '.join(missing)} (--no-paper-model, or not the peer's shapes)")
EOF
