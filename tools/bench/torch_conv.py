"""PyTorch CPU reference timings for the `voxelposenet/*` and `resnet18/*` configs of
benches/engine.rs: VoxelPoseNet-SE (tools/ref/gen_voxelposenet.py, K = 18, widths
64/128/256) at S = 32 (batch 1) and 64 (batch 1 and 2), and torchvision's resnet18 at 224 x 224, batch 1 and
8; eval, no_grad, random init, two threads.

Prints `name: median X ms` with the Rust bench's names.

Run: /work/venv/bin/python tools/bench/torch_conv.py [FILTER]
"""
import argparse
import os
import re
import sys
import time

import torch
import torchvision

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "ref"))
from gen_voxelposenet import VoxelPoseNetSE  # noqa: E402


def median_ms(f, runs):
    f()
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return sorted(times)[len(times) // 2] * 1e3


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("filter", nargs="?", default="")
    args = ap.parse_args()
    torch.set_num_threads(2)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    cases = {
        "voxelposenet/s32_b1": (lambda: VoxelPoseNetSE(18), (1, 19, 32, 32, 32)),
        "voxelposenet/s64_b1": (lambda: VoxelPoseNetSE(18), (1, 19, 64, 64, 64)),
        "voxelposenet/s64_b2": (lambda: VoxelPoseNetSE(18), (2, 19, 64, 64, 64)),
        "resnet18/224_b1": (torchvision.models.resnet18, (1, 3, 224, 224)),
        "resnet18/224_b8": (torchvision.models.resnet18, (8, 3, 224, 224)),
    }
    with torch.no_grad():
        for name, (make, shape) in cases.items():
            if not re.search(args.filter, name):
                continue
            model = make().eval()
            x = torch.rand(*shape)
            print(f"{name}: median {median_ms(lambda: model(x), 5):.1f} ms")


if __name__ == "__main__":
    main()
