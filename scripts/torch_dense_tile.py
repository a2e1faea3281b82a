#!/usr/bin/env python3
"""PyTorch CPU peer of `mpsim bench --suite learned`'s tile row for the shipped net's geometry
(`runs/dense_rank2`: dense branch 5×5·16 → tanh → 5×5·32 → tanh, no pooling; mean and variance
over the 5 views; head 3×3·128 → ReLU → 1×1·128 → ReLU → 1×1·2), in the shape of
../shared/peers/torch_bench.py's sweep: one 128² tile, 4 planes × 4 sources, the reference branch
once, 118² scores per plane.

usage: torch_dense_tile.py [--threads 2] [--reps 3]      prints {"dense_sweep_sps": …}"""
import json, sys, time, torch, torch.nn as nn, torch.nn.functional as F

args = sys.argv[1:]
threads = int(args[args.index('--threads') + 1]) if '--threads' in args else 2
reps = int(args[args.index('--reps') + 1]) if '--reps' in args else 3
torch.set_num_threads(threads)

c1, c2, h = 16, 32, 128
conv1, conv2 = nn.Conv2d(1, c1, 5), nn.Conv2d(c1, c2, 5)
h1, h2, h3 = nn.Conv2d(2 * c2, h, 3), nn.Conv2d(h, h, 1), nn.Conv2d(h, 2, 1)

def branch(x):                                  # [N, 1, 128, 128] -> [N, c2, 120, 120]
    return torch.tanh(conv2(torch.tanh(conv1(x))))

def med(f):
    f(); t = []
    for _ in range(reps):
        s = time.perf_counter(); f(); t.append(time.perf_counter() - s)
    return sorted(t)[len(t) // 2]

ref, src = torch.randn(1, 1, 128, 128), torch.randn(16, 1, 128, 128)   # 4 planes x 4 sources
def sweep():
    with torch.no_grad():
        fr = branch(ref)                                           # [1, c2, 120, 120]
        fs = branch(src).reshape(4, 4, c2, 120, 120)
        views = torch.cat([fr.expand(4, 1, c2, 120, 120), fs], 1)  # [4, 5, c2, 120, 120]
        fused = torch.cat([views.mean(1), views.var(1, unbiased=False)], 1)  # [4, 2·c2, 120, 120]
        h3(F.relu(h2(F.relu(h1(fused)))))                          # [4, 2, 118, 118]
print(json.dumps({'dense_sweep_sps': round(118 * 118 * 4 / med(sweep), 1)}))
