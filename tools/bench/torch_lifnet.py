"""PyTorch CPU reference timings for the `lifnet/*` configs of benches/engine.rs: LIF-Net in
the fusion modality (tools/ref/gen_hmr2.py's LifNet: ViTPose-S/B/H at 256x192, LIF-Net's
PointNet++ SSG encoder on 512 points with yanx27's batched FPS loop, one-token
nn.MultiheadAttention fusion, HMR2's decoder head at its real sizes), eval, no_grad, random
init (values do not change CPU time), batch 1 and 8, two threads.

Prints `name: median X ms` with the Rust bench's names.

Run: /work/venv/bin/python tools/bench/torch_lifnet.py [FILTER]
"""
import argparse
import os
import re
import sys
import time

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, "..", "ref"))
import torch_pointnet2  # noqa: E402,F401  (patches the reference encoder's FPS to the batched loop)
from gen_hmr2 import LifNet  # noqa: E402
from gen_pointnet2 import human_cloud  # noqa: E402

SIZES = {"s16": (384, 12, 6), "b16": (768, 12, 12), "h16": (1280, 32, 16)}
LIFNET_PN = torch_pointnet2.LIFNET
HEAD = dict(dim=1024, depth=6, heads=8, dim_head=64, mlp_dim=1024)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("filter", nargs="?", default="")
    args = ap.parse_args()
    torch.set_num_threads(2)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    for tag, (d, depth, heads) in SIZES.items():
        for batch in (1, 8):
            name = f"lifnet/{tag}_b{batch}"
            if not re.search(args.filter, name):
                continue
            model = LifNet(d, depth, heads, HEAD, LIFNET_PN, "fusion", "global").eval()
            image = torch.randn(batch, 3, 256, 192)
            points = human_cloud(batch, 512, 3)
            runs = 3 if (tag == "h16" or batch > 1) else 7
            with torch.no_grad():
                model(image, points)
                times = []
                for _ in range(runs):
                    t = time.perf_counter()
                    model(image, points)
                    times.append(time.perf_counter() - t)
            times.sort()
            print(f"{name}: median {times[len(times) // 2] * 1e3:.1f} ms", flush=True)


if __name__ == "__main__":
    main()
