#!/usr/bin/env bash
# Training-step speed of mpsim against PyTorch on the CPU, for the paper's network (32/64/2048,
# batch 64), the tiny one (8/16/64, batch 256) and the shipped dense one (no pooling, 16/32/128,
# 3×3 head kernel, 11×11 patches, batch 256). Each round runs the torch peers
# (../shared/peers/torch_bench.py for paper + tiny, scripts/torch_bench_dense.py for dense) and
# then mpsim's examples/train_profile on the same three nets, back to back in this shell; the
# table gives per net the median over rounds of each side's median step (samples/s), their
# ratio, and the range of the per-round ratios. Both sides count a step the same way: forward,
# softmax cross-entropy, backward, SGD with momentum 0.9; one warm-up step, then the median of
# the timed ones.
#
#   scripts/bench_train_vs_torch.sh [ROUNDS]        (default 3; needs python3 + torch)
#
# Environment: THREADS (default 2, both sides: torch.set_num_threads / RAYON_NUM_THREADS),
# REPS (torch timed steps, default 3), STEPS (mpsim timed steps, default 8),
# PEER (default ../shared/peers/torch_bench.py). The machine is shared: the last line says how
# many cores other processes kept busy meanwhile; compare ratios, not absolute numbers.
set -euo pipefail
cd "$(dirname "$0")/.."
ROUNDS=${1:-3}
THREADS=${THREADS:-2}
REPS=${REPS:-3}
STEPS=${STEPS:-8}
PEER=${PEER:-../shared/peers/torch_bench.py}

cargo build --release --example train_profile >&2

python3 - "$ROUNDS" "$THREADS" "$REPS" "$STEPS" "$PEER" <<'EOF'
import json, os, re, resource, statistics, subprocess, sys, time

rounds, threads, reps, steps, peer = int(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4], sys.argv[5]
nets = ["paper", "tiny", "dense"]

def busy_jiffies():
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    return v[0] + v[1] + v[2] + v[5] + v[6]  # user nice system irq softirq

def run(cmd, env=None):
    print("  $ " + " ".join(cmd), file=sys.stderr)
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env).stdout
    return out

def torch_json(cmd):
    lines = [l for l in run(cmd).splitlines() if l.startswith("{")]
    return json.loads(lines[-1])

samples = {n: {"torch": [], "mpsim": []} for n in nets}
t0, b0 = time.time(), busy_jiffies()
for r in range(rounds):
    print(f"round {r + 1}/{rounds}", file=sys.stderr)
    t = torch_json(["python3", peer, "--threads", threads, "--reps", reps])
    samples["paper"]["torch"].append(t["paper_train_sps"])
    samples["tiny"]["torch"].append(t["tiny_train_sps"])
    t = torch_json(["python3", "scripts/torch_bench_dense.py", "--threads", threads, "--reps", reps])
    samples["dense"]["torch"].append(t["dense_train_sps"])
    for n in nets:
        env = dict(os.environ, NET=n, STEPS=steps, RAYON_NUM_THREADS=threads)
        out = run(["target/release/examples/train_profile"], env)
        m = re.search(r"(\d+) samples/s median", out)
        if not m:
            sys.exit(f"train_profile printed no rate: {out!r}")
        samples[n]["mpsim"].append(float(m.group(1)))
wall = time.time() - t0
busy = (busy_jiffies() - b0) / os.sysconf("SC_CLK_TCK")
ru = resource.getrusage(resource.RUSAGE_CHILDREN)
mine = ru.ru_utime + ru.ru_stime

print(f"\n{threads} threads each side, {rounds} rounds (torch: median of {reps} steps, mpsim: median of {steps})\n")
print("| net | torch samples/s | mpsim samples/s | mpsim / torch | per-round ratios |")
print("|---|---:|---:|---:|---|")
for n in nets:
    tt, mm = samples[n]["torch"], samples[n]["mpsim"]
    ratios = [m / t for m, t in zip(mm, tt)]
    print(f"| {n} | {statistics.median(tt):.1f} | {statistics.median(mm):.1f} | "
          f"{statistics.median(mm) / statistics.median(tt):.2f} | {min(ratios):.2f} – {max(ratios):.2f} |")
cores = os.cpu_count() or 1
print(f"\nother processes kept {max(0.0, busy - mine) / wall:.2f} of {cores} cores busy during the {wall:.0f} s run")
EOF
