"""Convert a timm VisionTransformer checkpoint to posefuse safetensors + runner config.

    python tools/convert_timm_vit.py --model vit_base_patch16_224 \
        --checkpoint /path/to/pytorch_model.bin --img-size 256 192 \
        --out vit_b16_256x192.safetensors --config-out vit_b16_256x192.json

--checkpoint accepts a timm/torch state_dict (.bin/.pth/.pt) or .safetensors file (no
downloads: fetch the file yourself). The position embedding is resampled to the new grid
with timm's own resample_abs_pos_embed when --img-size differs from the checkpoint's.
Classifier keys (head.*, fc_norm.*) are dropped; the engine ignores them anyway.
"""
import argparse
import json

import timm
import torch
from safetensors.torch import load_file, save_file
from timm.layers import resample_abs_pos_embed


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", required=True, help="timm architecture name, e.g. vit_base_patch16_224")
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--img-size", type=int, nargs=2, metavar=("H", "W"), required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--config-out", required=True)
    args = ap.parse_args()

    if args.checkpoint.endswith(".safetensors"):
        sd = load_file(args.checkpoint)
    else:
        sd = torch.load(args.checkpoint, map_location="cpu", weights_only=True)
        sd = sd.get("state_dict", sd.get("model", sd))
    model = timm.create_model(args.model, pretrained=False, img_size=tuple(args.img_size), num_classes=0)
    prefix_tokens = 0 if model.no_embed_class else model.num_prefix_tokens
    grid = model.patch_embed.grid_size
    if "pos_embed" in sd and sd["pos_embed"].shape != model.pos_embed.shape:
        sd["pos_embed"] = resample_abs_pos_embed(sd["pos_embed"], new_size=list(grid), num_prefix_tokens=prefix_tokens)
    sd = {k: v for k, v in sd.items() if not k.startswith(("head.", "fc_norm."))}
    missing, unexpected = model.load_state_dict(sd, strict=False)
    if missing or unexpected:
        raise SystemExit(f"checkpoint does not match {args.model}: missing {missing}, unexpected {unexpected}")
    blk = model.blocks[0]
    config = {
        "img_size": list(args.img_size),
        "patch_size": model.patch_embed.patch_size[0],
        "embed_dim": model.embed_dim,
        "depth": len(model.blocks),
        "num_heads": blk.attn.num_heads,
        "mlp_ratio": blk.mlp.fc1.out_features / model.embed_dim,
        "qkv_bias": blk.attn.qkv.bias is not None,
        "class_token": model.cls_token is not None,
        "ln_eps": blk.norm1.eps,
        "final_norm": not isinstance(model.norm, torch.nn.Identity),
    }
    save_file({k: v.contiguous().float() for k, v in model.state_dict().items()}, args.out)
    with open(args.config_out, "w") as f:
        json.dump(config, f, indent=2)
    print(f"wrote {args.out} and {args.config_out}: {config}")


if __name__ == "__main__":
    main()
