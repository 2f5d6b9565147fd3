"""maxvit_t (batch 1 and 8) and VIFPE (batch 1) at 224 x 224 on the CPU with PyTorch (2 threads),
for benches/maxvit.rs: torchvision 0.29's maxvit_t and tools/ref/gen_vifpe.py's reference,
eval, no_grad, seeded weights (the numbers do not depend on them), seeded inputs.

Prints one JSON line: {"bench": "torch_maxvit", "maxvit_b1_ms", "maxvit_b8_ms", "vifpe_b1_ms",
"runs", "threads", "torch"}, medians over `runs` timed runs after one warm-up.

Run: python tools/bench/torch_maxvit.py [--runs N]   (torch, torchvision, numpy, safetensors)
"""
import argparse
import json
import os
import sys

import torch
import torchvision

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "ref"))
sys.path.insert(0, HERE)
import gen_vifpe  # noqa: E402
from torch_pvnet import median_ms  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    torch.set_num_threads(2)
    g = torch.Generator().manual_seed(3)
    maxvit = torchvision.models.maxvit_t().eval()
    vifpe = gen_vifpe.Vifpe().eval()
    x1 = torch.randn(1, 3, 224, 224, generator=g)
    x8 = torch.randn(8, 3, 224, 224, generator=g)
    with torch.no_grad():
        b1 = median_ms(lambda: maxvit(x1), args.runs)
        b8 = median_ms(lambda: maxvit(x8), max(args.runs // 2, 2))
        v1 = median_ms(lambda: vifpe(x1, x1), args.runs)
    print(json.dumps({
        "bench": "torch_maxvit",
        "maxvit_b1_ms": round(b1, 2),
        "maxvit_b8_ms": round(b8, 2),
        "vifpe_b1_ms": round(v1, 2),
        "runs": args.runs,
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
    }))


if __name__ == "__main__":
    main()
