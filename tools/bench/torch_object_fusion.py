"""DTTDNet (the released m8p4 + filter: N = 1000, O = 20) on a 160 x 160 crop, and DenseFusion
(YCB-Video's estimator, N = 1000, O = 21) with 2 refiner iterations on the same crop, batch 1,
on the CPU with PyTorch (2 threads), for benches/object_fusion.rs: the modules of
tools/ref/gen_dttdnet.py and tools/ref/gen_densefusion.py (the repos' definitions), eval,
no_grad, seeded weights (the numbers do not depend on them), seeded inputs.

Prints one JSON line: {"bench": "torch_object_fusion", "dttdnet_ms", "densefusion_ms",
"densefusion_refined_ms", "runs", "threads", "torch"}, medians over `runs` timed runs after one
warm-up ("densefusion_ms": the estimator alone; "densefusion_refined_ms": estimator, selection
and the 2 refiner iterations, as tools/eval_ycb.py runs them).

Run: python tools/bench/torch_object_fusion.py [--runs N]   (torch, numpy)
"""
import argparse
import json
import os
import sys

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "ref"))
sys.path.insert(0, HERE)
import gen_densefusion  # noqa: E402
import gen_dttdnet  # noqa: E402
from torch_pvnet import median_ms  # noqa: E402

N, CROP = 1000, 160


def inputs(g, num_obj):
    img = torch.randn(1, 3, CROP, CROP, generator=g)
    points = torch.randn(1, N, 3, generator=g) * 0.05 + torch.tensor([0.0, 0.0, 0.7])
    choose = torch.sort(torch.randint(0, CROP * CROP, (1, N), generator=g), dim=1)[0]
    obj = torch.randint(0, num_obj, (1,), generator=g)
    return img, points, choose, obj


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    torch.set_num_threads(2)
    g = torch.Generator().manual_seed(3)
    dttd = gen_dttdnet.PoseNet(N, 20, base_latent=256, embedding_dim=512, layer_num_m=8, layer_num_p=4).eval()
    est = gen_densefusion.PoseNet(N, 21).eval()
    ref = gen_densefusion.PoseRefineNet(N, 21).eval()
    d_in = inputs(g, 20)
    f_in = inputs(g, 21)

    def densefusion_refined():
        img, points, choose, obj = f_in
        pred_r, pred_t, pred_c, emb = est(img, points, choose, obj)
        which = pred_c.view(1, N).argmax(1)
        rot = pred_r[0, which[0]] / torch.norm(pred_r[0, which[0]])
        trans = points[0, which[0]] + pred_t[0, which[0]]
        gen_densefusion.refine(ref, points, emb, obj, rot.numpy(), trans.numpy(), 2)

    with torch.no_grad():
        dttdnet_ms = median_ms(lambda: dttd(*d_in), args.runs)
        densefusion_ms = median_ms(lambda: est(*f_in), args.runs)
        refined_ms = median_ms(densefusion_refined, args.runs)
    print(json.dumps({
        "bench": "torch_object_fusion",
        "dttdnet_ms": round(dttdnet_ms, 2),
        "densefusion_ms": round(densefusion_ms, 2),
        "densefusion_refined_ms": round(refined_ms, 2),
        "runs": args.runs,
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
    }))


if __name__ == "__main__":
    main()
