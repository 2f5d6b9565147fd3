"""PyTorch CPU reference timings for the op groups of benches/engine.rs: square f32 matmul
(512, 1024, 2048) and scaled-dot-product attention (B=1, 8 heads; self-attention N=192 with
d=64 and d=160, cross-attention Nq=192, Nk=1, d=64).

Prints one `name: median X ms` line per config, with the same names as the Rust bench, so
RESULTS.md can put the two side by side. Times are wall clock around a call that returns the
finished tensor, after warm-up; FLOPs count a multiply-add as 2. Two threads, like the
2-core machine lavapipe runs on.

Run: /work/venv/bin/python tools/bench/torch_ops.py [FILTER]   (FILTER: a regex on the name,
as for `cargo bench --bench engine -- FILTER`). tools/bench/torch_vit.py runs these too.
"""
import argparse
import math
import re
import statistics
import sys
import time

import torch
import torch.nn.functional as F

THREADS = 2

MATMUL_SIZES = [512, 1024, 2048]

# (name, heads, Nq, Nk, d)
ATTENTION = [
    ("self_b1_h8_n192_d64", 8, 192, 192, 64),
    ("self_b1_h8_n192_d160", 8, 192, 192, 160),
    ("cross_b1_h8_nq192_nk1_d64", 8, 192, 1, 64),
]


def setup(threads=THREADS):
    torch.set_num_threads(threads)
    try:
        # Only settable before any parallel work has started; one inter-op thread keeps the
        # total at `threads`.
        torch.set_num_interop_threads(1)
    except RuntimeError:
        pass
    torch.manual_seed(0)
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, "
        f"mkldnn {torch.backends.mkldnn.is_available()}"
    )
    sys.stdout.flush()


def time_median(fn, budget_s=2.0, warmup=2, min_runs=5, max_runs=50):
    """Median seconds of `fn()` over as many runs as fit `budget_s` (within the bounds)."""
    t_warm = math.inf
    for _ in range(warmup):
        t = time.perf_counter()
        fn()
        t_warm = min(t_warm, time.perf_counter() - t)
    runs = int(min(max(budget_s / max(t_warm, 1e-9), min_runs), max_runs))
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), runs


def report(name, seconds, flops=None, runs=None):
    extra = []
    if flops is not None:
        extra.append(f"{flops / seconds / 1e9:.2f} GFLOPS")
    if runs is not None:
        extra.append(f"{runs} runs")
    tail = f" ({'; '.join(extra)})" if extra else ""
    print(f"{name}: median {seconds * 1e3:.3f} ms{tail}")
    sys.stdout.flush()


def selected(name, pattern):
    return pattern is None or re.search(pattern, name) is not None


def bench_matmul(pattern):
    for n in MATMUL_SIZES:
        name = f"matmul/{n}"
        if not selected(name, pattern):
            continue
        a = torch.randn(n, n)
        b = torch.randn(n, n)
        with torch.no_grad():
            t, runs = time_median(lambda: torch.mm(a, b), budget_s=3.0)
        report(name, t, 2.0 * n**3, runs)


def bench_attention(pattern):
    for tag, heads, nq, nk, d in ATTENTION:
        name = f"attention/{tag}"
        if not selected(name, pattern):
            continue
        q = torch.randn(1, heads, nq, d)
        k = torch.randn(1, heads, nk, d)
        v = torch.randn(1, heads, nk, d)
        with torch.no_grad():
            t, runs = time_median(lambda: F.scaled_dot_product_attention(q, k, v), budget_s=1.0)
        report(name, t, 4.0 * heads * nq * nk * d, runs)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("filter", nargs="?", help="regex on the config name")
    args = ap.parse_args()
    setup()
    bench_matmul(args.filter)
    bench_attention(args.filter)


if __name__ == "__main__":
    main()
