#!/usr/bin/env python3
"""PyTorch CPU peer for training the shipped "dense" network (no pooling, 16/32 channels, head 128
with a 3×3 first head kernel, 11×11 patches, 5 views, mean fusion, batch 256): one step is
zero_grad + forward + softmax cross-entropy + backward + SGD-with-momentum update, counted the way
../shared/peers/torch_bench.py counts (one warm-up step, median of --reps timed steps).

usage: torch_bench_dense.py [--threads 2] [--reps 3]
Prints one JSON line: dense_train_sps."""
import json, sys, time, torch, torch.nn as nn, torch.nn.functional as F

args = sys.argv[1:]
threads = int(args[args.index('--threads') + 1]) if '--threads' in args else 2
reps = int(args[args.index('--reps') + 1]) if '--reps' in args else 3
torch.set_num_threads(threads)

class Dense(nn.Module):
    def __init__(s, c1=16, c2=32, h=128, hk=3):
        super().__init__()
        s.c1, s.c2 = nn.Conv2d(1, c1, 5), nn.Conv2d(c1, c2, 5)
        s.h1, s.h2, s.h3 = nn.Conv2d(c2, h, hk), nn.Conv2d(h, h, 1), nn.Conv2d(h, 2, 1)
    def branch(s, x):                      # [N,1,11,11] -> [N,c2,3,3] (no pooling)
        return torch.tanh(s.c2(torch.tanh(s.c1(x))))
    def forward(s, x):                     # x [B,V,11,11] -> logits [B,2]
        B, V = x.shape[:2]
        f = s.branch(x.reshape(B * V, 1, *x.shape[2:]))
        f = f.reshape(B, V, *f.shape[1:]).mean(1)
        return s.h3(F.relu(s.h2(F.relu(s.h1(f))))).flatten(1)

def med(f):
    f(); t = []
    for _ in range(reps):
        s = time.perf_counter(); f(); t.append(time.perf_counter() - s)
    return sorted(t)[len(t) // 2]

batch = 256
net = Dense(); opt = torch.optim.SGD(net.parameters(), lr=1e-4, momentum=0.9)
x = torch.randn(batch, 5, 11, 11); y = torch.arange(batch) % 2
def step():
    opt.zero_grad(); F.cross_entropy(net(x), y).backward(); opt.step()
print(json.dumps({'dense_train_sps': round(batch / med(step), 1)}))
