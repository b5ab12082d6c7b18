"""PyTorch peer of `cargo xtask bench-models --ops` (benchmark peer only: the project never runs Python).

Times the forward and the backward of each op of both models at the same shapes as the Rust side
(`xtask/src/commands/bench_models/ops.rs`): the backward of sum(op(x) * g) for a fixed random g, with respect to the
same inputs, as `y.backward(g)`. Prints one `RESULT torch ops ...` line per op, in the Rust lines' format.

Usage: TORCH_THREADS=2 python3 xtask/peers/torch_ops.py [SIZE] [BATCH] [ITERS]
"""

import math
import os
import resource
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

TH = int(os.environ.get("TORCH_THREADS", "2"))
torch.set_num_threads(TH)
torch.manual_seed(0)


def cpu_model():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


CPU = cpu_model()


def median(xs):
    xs = sorted(xs)
    return xs[len(xs) // 2]


# Timed runs of a figure: at least `iters`, and more until they add up to MIN_TIMED_S seconds (at most MAX_RUNS),
# as the Rust side's `bench-models --ops` (xtask/src/commands/bench_models/ops.rs).
MIN_TIMED_S = 0.3
MAX_RUNS = 400


def wants_more(ts, iters):
    return len(ts) < max(iters, 1) or (sum(ts) < MIN_TIMED_S and len(ts) < MAX_RUNS)


def timed_runs(iters, run):
    """The median of the runs of `run` after one warm-up (`wants_more` decides how many) and their count; each
    run returns the seconds it timed."""
    run()
    ts = []
    while wants_more(ts, iters):
        ts.append(run())
    return median(ts), len(ts)


def time_op(model, op, size, bs, iters, fn, flops=None, bwd_factor=2.0):
    def forward():
        t = time.perf_counter()
        with torch.no_grad():
            fn()
        return time.perf_counter() - t

    g = torch.rand_like(fn()) * 2 - 1

    def backward():
        y = fn()
        t = time.perf_counter()
        y.backward(g)
        return time.perf_counter() - t

    # Medians, as the Rust side's (one slow run would move a mean by a whole run).
    f, fwd_runs = timed_runs(iters, forward)
    bwd, bwd_runs = timed_runs(iters, backward)
    line = (f"RESULT torch ops model={model} op={op} size={size} batch={bs} threads={TH} "
            f"fwd_ms={f*1e3:.2f} bwd_ms={bwd*1e3:.2f} fwd_runs={fwd_runs} bwd_runs={bwd_runs}")
    if flops is not None:
        line += f" fwd_gflops={flops/f/1e9:.1f} bwd_gflops={bwd_factor*flops/bwd/1e9:.1f}"
    print(line + f' cpu="{CPU}"', flush=True)


def main():
    size = int(sys.argv[1]) if len(sys.argv) > 1 else 400
    bs = int(sys.argv[2]) if len(sys.argv) > 2 else 32
    iters = int(sys.argv[3]) if len(sys.argv) > 3 else 3
    s = size
    for i, (ci, co, k) in enumerate([(3, 8, 7), (8, 8, 5), (8, 3, 3)]):
        if s < k + 1:
            break
        x = torch.rand(bs, ci, s, s, requires_grad=(i > 0))
        conv = nn.Conv2d(ci, co, k)
        so = s - k + 1
        flops = 2.0 * bs * co * so * so * ci * k * k
        # The first layer's backward is its weight gradient alone (the image needs none).
        time_op("intent", f"conv{i+1}", size, bs, iters, lambda: conv(x), flops, 1.0 if i == 0 else 2.0)
        z = torch.rand(bs, co, so, so, requires_grad=True)
        bn = nn.BatchNorm2d(co)
        bn.train()
        time_op("intent", f"bn-dropout-leaky-pool{i+1}", size, bs, iters,
                lambda: F.max_pool2d(F.leaky_relu(F.dropout(bn(z), 0.2, True), 0.01), 2))
        s = so // 2
    flat = 3 * s * s + 2
    fc = nn.Linear(flat, 100)
    f = torch.rand(bs, flat, requires_grad=True)
    time_op("intent", "linear-head", size, bs, iters, lambda: fc(f), 2.0 * bs * flat * 100)

    block = nn.Sequential(nn.Conv2d(16, 16, 3, padding=1), nn.BatchNorm2d(16), nn.LeakyReLU(0.01))
    block.train()
    h = torch.rand(bs, 16, size, size, requires_grad=True)
    time_op("dense", "conv3x3-bn-leaky", size, bs, iters, lambda: block(h), 2.0 * bs * 16 * size * size * 16 * 9)
    time_op("dense", "max-pool2x2", size, bs, iters, lambda: F.max_pool2d(h, 2))
    half = torch.rand(bs, 16, size // 2, size // 2, requires_grad=True)
    time_op("dense", "upsample-nearest2x", size, bs, iters,
            lambda: F.interpolate(half, scale_factor=2, mode="nearest"))
    m = size // 4
    fmap = torch.rand(bs, 32, m, m, requires_grad=True)
    n = torch.arange(bs * 10)
    cols = (n * 37 % size).float() + 0.3
    rows = (n * 53 % size).float() + 0.6
    # Pixel u of the picture is u / size in [0, 1] of the map (align_corners=False): grid in [-1, 1].
    grid = torch.stack([cols / size * 2 - 1, rows / size * 2 - 1], -1).reshape(bs, 10, 1, 2)
    time_op("dense", "bilinear-read", size, bs, iters,
            lambda: F.grid_sample(fmap, grid, mode="bilinear", padding_mode="zeros", align_corners=False))

    steps, d, ff = 10, 52, 2048
    enc = nn.TransformerEncoderLayer(d, 4, ff, 0.14, batch_first=True)
    enc.train()
    attn = nn.MultiheadAttention(d, 4, dropout=0.14, batch_first=True)
    norm = nn.LayerNorm(d)
    ff1 = nn.Linear(d, ff)
    x = torch.rand(bs, steps, d, requires_grad=True)
    rows_n = bs * steps
    layer_flops = rows_n * (2 * 4 * d * d + 2 * 2 * d * ff) + 2 * 2 * bs * steps * steps * d
    time_op("trajectory", "encoder-layer", size, bs, iters, lambda: enc(x), layer_flops)
    attn_flops = rows_n * 2 * 4 * d * d + 2 * 2 * bs * steps * steps * d
    time_op("trajectory", "self-attention", size, bs, iters, lambda: attn(x, x, x, need_weights=False)[0],
            attn_flops)
    time_op("trajectory", "linear-ff1", size, bs, iters, lambda: ff1(x), 2.0 * rows_n * d * ff)
    ff2 = nn.Linear(ff, d)
    time_op("trajectory", "feed-forward", size, bs, iters, lambda: ff2(F.dropout(F.relu(ff1(x)), 0.14, True)),
            2.0 * 2.0 * rows_n * d * ff)
    time_op("trajectory", "layer-norm", size, bs, iters, lambda: norm(x))
    scores = torch.rand(bs, 4, steps, steps, requires_grad=True)
    time_op("trajectory", "softmax", size, bs, iters, lambda: torch.softmax(scores, -1))
    # The attention core as nn.MultiheadAttention computes it in training: softmax(q k^T / sqrt(dh)), dropout on
    # the weights, times v (heads split from [B, T, D] queries, context merged back).
    q = torch.rand(bs, steps, d, requires_grad=True)
    kv = torch.rand(bs, 4, steps, d // 4, requires_grad=True)

    def attention_core():
        qs = q.reshape(bs, steps, 4, d // 4).transpose(1, 2)
        w = F.dropout(torch.softmax(qs @ kv.transpose(-1, -2) / math.sqrt(d // 4), -1), 0.14, True)
        return (w @ kv).transpose(1, 2).reshape(bs, steps, d)

    time_op("trajectory", "attention-core", size, bs, iters, attention_core)
    h = torch.rand(bs * steps, ff, requires_grad=True)
    time_op("trajectory", "gelu-dropout", size, bs, iters, lambda: F.dropout(F.gelu(h), 0.14, True))
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3
    print(f'RESULT torch ops-peak-rss size={size} batch={bs} peak_rss_mb={peak_mb:.0f} cpu="{CPU}"')


if __name__ == "__main__":
    main()
