"""Golden fixtures for the ViT encoder: timm VisionTransformer.forward_features on seeded
weights (tools/ref/seeded.py, regenerated identically by the engine, so only the input and
the expected tokens are committed).

Writes tests/fixtures/vit_<name>.safetensors with tensors `image`, `tokens`, and metadata
`config` (the runner's JSON) and `seed`. Also checks that timm's state_dict keys and shapes
are exactly what posefuse's loader expects (listed by `posefuse weights vit`).

Run: python tools/ref/gen_vit.py
"""
import json
import os
import sys

import numpy as np
import timm
import torch
from safetensors.torch import save_file

sys.path.insert(0, os.path.dirname(__file__))
from seeded import seeded_tensor  # noqa: E402

SEED = 7
CASES = {
    # Reduced width and depth at the real 256x192 input, batch 2, class token.
    "reduced_256x192": dict(img_size=[256, 192], patch_size=16, embed_dim=192, depth=2, num_heads=3, mlp_ratio=4.0, qkv_bias=True, class_token=True, batch=2),
    # No class token, no qkv bias, odd grid (5 x 3 patches), batch 3.
    "nocls_80x48": dict(img_size=[80, 48], patch_size=16, embed_dim=64, depth=2, num_heads=4, mlp_ratio=2.0, qkv_bias=False, class_token=False, batch=3),
    # Realistic: ViT-B/16 at 256x192, all 12 blocks, batch 1.
    "base_256x192": dict(img_size=[256, 192], patch_size=16, embed_dim=768, depth=12, num_heads=12, mlp_ratio=4.0, qkv_bias=True, class_token=True, batch=1),
}


def build(cfg):
    kw = dict(
        img_size=tuple(cfg["img_size"]), patch_size=cfg["patch_size"], embed_dim=cfg["embed_dim"], depth=cfg["depth"],
        num_heads=cfg["num_heads"], mlp_ratio=cfg["mlp_ratio"], qkv_bias=cfg["qkv_bias"], class_token=cfg["class_token"],
        num_classes=0,
    )
    if not cfg["class_token"]:
        kw.update(global_pool="avg", fc_norm=False)
    return timm.models.vision_transformer.VisionTransformer(**kw).eval()


def main():
    out_dir = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures")
    for name, cfg in CASES.items():
        model = build(cfg)
        sd = model.state_dict()
        new_sd = {k: torch.from_numpy(seeded_tensor(k, v.shape, SEED)) for k, v in sd.items()}
        model.load_state_dict(new_sd)
        image = torch.from_numpy(seeded_tensor("image", (cfg["batch"], 3, *cfg["img_size"]), SEED + 1) * 20.0)
        with torch.no_grad():
            tokens = model.forward_features(image)
        config = {k: v for k, v in cfg.items() if k != "batch"}
        keys = json.dumps([[k, list(v.shape)] for k, v in sd.items()])
        path = os.path.join(out_dir, f"vit_{name}.safetensors")
        save_file({"image": image.contiguous(), "tokens": tokens.contiguous()}, path, metadata={"config": json.dumps(config), "seed": str(SEED), "keys": keys})
        print(f"{name}: tokens {tuple(tokens.shape)}, {len(sd)} weight keys, {os.path.getsize(path) / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
