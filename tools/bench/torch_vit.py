"""PyTorch CPU reference timings for benches/engine.rs: timm VisionTransformer
`forward_features` (eval, no_grad) at 256x192, patch 16 — ViT-S/16 (384 wide, 12 blocks,
6 heads) and ViT-B/16 (768, 12, 12), batch 1 and 8 — plus the matmul and attention configs of
tools/bench/torch_ops.py.

Prints one `name: median X ms` line per config, with the same names as the Rust bench
(`vit/s16_b1`, ..., `matmul/512`, `attention/...`). Each ViT time is a full forward on a
preallocated input after warm-up; weights are timm's random init (values do not change CPU
time). FLOPs use the same model count as the Rust bench (multiply-add = 2). Two threads.

Run: /work/venv/bin/python tools/bench/torch_vit.py [FILTER]   (FILTER: a regex on the name).
"""
import argparse
import os
import sys

import timm
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from torch_ops import bench_attention, bench_matmul, report, selected, setup, time_median  # noqa: E402

IMG = (256, 192)
PATCH = 16
# name -> (embed_dim, depth, num_heads)
SIZES = {"s16": (384, 12, 6), "b16": (768, 12, 12)}
BATCHES = [1, 8]
MLP_RATIO = 4.0


def build(embed_dim, depth, num_heads):
    return timm.models.vision_transformer.VisionTransformer(
        img_size=IMG,
        patch_size=PATCH,
        embed_dim=embed_dim,
        depth=depth,
        num_heads=num_heads,
        mlp_ratio=MLP_RATIO,
        qkv_bias=True,
        class_token=True,
        num_classes=0,
    ).eval()


def vit_flops(embed_dim, depth):
    """forward_features FLOPs for one image; the same count as vit_flops in benches/engine.rs."""
    patches = (IMG[0] // PATCH) * (IMG[1] // PATCH)
    tokens = patches + 1
    d = float(embed_dim)
    hidden = d * MLP_RATIO
    patch_embed = 2.0 * patches * (3 * PATCH * PATCH) * d
    block = 2.0 * tokens * (4.0 * d * d + 2.0 * d * hidden) + 4.0 * tokens * tokens * d
    return patch_embed + depth * block


def bench_vit(pattern):
    for tag, (embed_dim, depth, heads) in SIZES.items():
        model = None
        for batch in BATCHES:
            name = f"vit/{tag}_b{batch}"
            if not selected(name, pattern):
                continue
            if model is None:
                model = build(embed_dim, depth, heads)
            image = torch.randn(batch, 3, *IMG)
            with torch.no_grad():
                # Batch 8 runs take seconds: fewer runs, same warm-up.
                budget = 10.0 if batch == 1 else 15.0
                t, runs = time_median(lambda: model.forward_features(image), budget_s=budget, warmup=2, min_runs=3, max_runs=20)
            report(name, t, vit_flops(embed_dim, depth) * batch, runs)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("filter", nargs="?", help="regex on the config name")
    args = ap.parse_args()
    setup()
    bench_matmul(args.filter)
    bench_attention(args.filter)
    bench_vit(args.filter)


if __name__ == "__main__":
    main()
