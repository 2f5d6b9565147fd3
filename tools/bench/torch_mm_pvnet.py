"""mm-PVNet at 480 x 640 on the CPU with PyTorch (2 threads), for benches/pvnet.rs: the reference
of tools/ref/gen_mm_pvnet.py (our reading of the paper on clean-pvnet's modules; seeded weights,
eval, no_grad, batch 1) on a seeded image and a synthetic depth map, with its colourisation in
NumPy + OpenCV (part of the forward, as in the engine's graph; also timed alone), then the
vectorised voting of tools/bench/torch_ransac.py (128 hypotheses) on the fused outputs.

Prints one JSON line: {"bench": "torch_mm_pvnet", "network_ms", "colorize_ms", "voting_ms",
"foreground", "runs", "threads", "torch"}, medians over `runs` timed runs after one warm-up.

Run: python tools/bench/torch_mm_pvnet.py [--runs N]   (torch, numpy, safetensors, cv2)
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
import gen_mm_pvnet  # noqa: E402
import torch_ransac  # noqa: E402
from seeded import seeded_tensor  # noqa: E402
from torch_pvnet import median_ms  # noqa: E402

NH = 128
H, W = 480, 640


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(2)
    model = gen_mm_pvnet.MmPVNet(2 * gen_mm_pvnet.K).eval()
    sd = model.state_dict()
    model.load_state_dict(
        {k: (torch.from_numpy(seeded_tensor(k, v.shape, gen_mm_pvnet.SEED)) if v.dtype == torch.float32 else v) for k, v in sd.items()}
    )
    image = torch.from_numpy(seeded_tensor("image", (1, 3, H, W), 7) * 2.0)
    depth = torch.from_numpy(gen_mm_pvnet.depth_map(0, H, W))[None]
    with torch.no_grad():
        network_ms = median_ms(lambda: model(image, depth), args.runs)
        out = model(image, depth)
    mask = (out["rgb_seg"][0, 1] > out["rgb_seg"][0, 0]).numpy()
    d = depth[0].numpy()
    colorize_ms = median_ms(lambda: gen_mm_pvnet.colorize(mask, d, gen_mm_pvnet.DIAMETER), args.runs)
    fmask = out["seg"][0, 1] > out["seg"][0, 0]
    vertex = out["vertex"][0].contiguous()
    draws = torch_ransac.draws(gen_mm_pvnet.K, NH, 0)
    voting_ms = median_ms(lambda: torch_ransac.vote(fmask, vertex, draws, k_chunk=1), args.runs)
    print(json.dumps({
        "bench": "torch_mm_pvnet",
        "network_ms": round(network_ms, 2),
        "colorize_ms": round(colorize_ms, 2),
        "voting_ms": round(voting_ms, 2),
        "foreground": int(fmask.sum()),
        "runs": args.runs,
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
    }))


if __name__ == "__main__":
    main()
