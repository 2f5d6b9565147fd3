"""PVNet at 480 x 640 on the CPU with PyTorch (2 threads), for benches/pvnet.rs: clean-pvnet's
network as tools/ref/gen_pvnet.py rewrites it (seeded weights, eval, no_grad, batch 1, the
golden test's seeded image), then the vectorised voting of tools/bench/torch_ransac.py (128
hypotheses, clean-pvnet's default and the pvnet runner's) on the network's own outputs (mask =
argmax of seg) and on torch_ransac.py's synthetic field (a disk of radius 80, ~20 000 pixels).
PnP is not timed here (no OpenCV; the engine's PnP runs on the host in f64 either way).

Prints one JSON line: {"bench": "torch_pvnet", "network_ms", "voting_network_ms",
"voting_synthetic_ms", "foreground_network", "foreground_synthetic", "runs", "threads",
"torch"}, medians over `runs` timed runs after one warm-up.

Run: python tools/bench/torch_pvnet.py [--runs N]   (torch, numpy, safetensors)
"""
import argparse
import json
import os
import sys
import time

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "ref"))
sys.path.insert(0, HERE)
import gen_pvnet  # noqa: E402
import torch_ransac  # noqa: E402

NH = 128


def median_ms(f, runs):
    f()
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return 1e3 * float(np.median(times))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    torch.set_num_threads(2)
    model, _ = gen_pvnet.build_model()
    image = gen_pvnet.large_image()
    with torch.no_grad():
        network_ms = median_ms(lambda: model(image), args.runs)
        seg, vertex = model(image)
    draws = torch_ransac.draws(gen_pvnet.K, NH, 0)
    mask = seg[0, 1] > seg[0, 0]
    vertex = vertex[0].contiguous()
    # One keypoint at a time: the (K, NH, n, 2) temporaries of all 9 at once would take GBs.
    voting_network_ms = median_ms(lambda: torch_ransac.vote(mask, vertex, draws, k_chunk=1), args.runs)
    smask, svertex, _ = torch_ransac.synthetic_field()
    smask, svertex = torch.from_numpy(smask), torch.from_numpy(svertex)
    voting_synthetic_ms = median_ms(lambda: torch_ransac.vote(smask, svertex, draws), args.runs)
    print(json.dumps({
        "bench": "torch_pvnet",
        "network_ms": round(network_ms, 2),
        "voting_network_ms": round(voting_network_ms, 2),
        "voting_synthetic_ms": round(voting_synthetic_ms, 2),
        "foreground_network": int(mask.sum()),
        "foreground_synthetic": int(smask.sum()),
        "runs": args.runs,
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
    }))


if __name__ == "__main__":
    main()
