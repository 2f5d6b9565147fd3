"""Convert a PyTorch VIFPE state_dict to posefuse safetensors + a `vifpe` runner config.

    python tools/convert_vifpe.py --checkpoint vifpe.pth --out vifpe.safetensors --config-out vifpe.json

The module layout is tools/ref/gen_vifpe.py's `Vifpe` (the engine's keys): `ir.*` and `rgb.*`
torchvision maxvit_t encoders without the classifier, `fusion.{mix,weight_ir,weight_rgb}.{0,1}`,
`regressor_{fused,ir,rgb}.{position,orientation}.{0,2}`. A `module.` prefix is stripped,
`num_batches_tracked` dropped, a `classifier.*` left in an encoder dropped (the encoders run
without it); the keys are checked against that layout (hidden width read from
`regressor_fused.position.0.weight`) before anything is written. torch + safetensors (+ the
reference module for the check); no downloads.
"""
import argparse
import json
import os
import sys

import torch
from safetensors.torch import save_file

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "ref"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", required=True, help="a state_dict .pth (or a dict with 'state_dict' / 'model' / 'net')")
    ap.add_argument("--out", required=True)
    ap.add_argument("--config-out", required=True)
    args = ap.parse_args()
    ckpt = torch.load(args.checkpoint, map_location="cpu", weights_only=True)
    if isinstance(ckpt, dict):
        for k in ("state_dict", "model", "net"):
            if k in ckpt and isinstance(ckpt[k], dict):
                ckpt = ckpt[k]
    sd = {}
    for k, v in ckpt.items():
        if not torch.is_tensor(v):
            continue
        k = k[len("module."):] if k.startswith("module.") else k
        if k.endswith("num_batches_tracked") or k.startswith(("ir.classifier.", "rgb.classifier.")):
            continue
        sd[k] = v
    head = sd.get("regressor_fused.position.0.weight")
    if head is None:
        raise SystemExit("no regressor_fused.position.0.weight: not a VIFPE state_dict in gen_vifpe.py's layout")
    hidden = int(head.shape[0])
    import gen_vifpe  # the reference layout

    gen_vifpe.HIDDEN = hidden
    ref = gen_vifpe.Vifpe()
    for r in ("regressor_fused", "regressor_ir", "regressor_rgb"):
        setattr(ref, r, gen_vifpe.Regressor(hidden=hidden))
    want = {k: tuple(v.shape) for k, v in ref.state_dict().items() if not k.endswith("num_batches_tracked")}
    missing = sorted(set(want) - set(sd))
    unexpected = sorted(set(sd) - set(want))
    mismatched = sorted(k for k in set(want) & set(sd) if tuple(sd[k].shape) != want[k])
    if missing or unexpected or mismatched:
        raise SystemExit(f"{len(missing)} missing (e.g. {missing[:3]}), {len(unexpected)} unexpected "
                         f"(e.g. {unexpected[:3]}), {len(mismatched)} of another shape (e.g. {mismatched[:3]})")
    out = {k: (v.detach().to(torch.float32) if v.is_floating_point() else v.detach().to(torch.int64)).contiguous()
           for k, v in sd.items()}
    cfg = {"input_size": 224, "hidden": hidden}
    save_file(out, args.out, metadata={"converter": "tools/convert_vifpe.py", "source": args.checkpoint})
    with open(args.config_out, "w") as f:
        json.dump(cfg, f, indent=2)
        f.write("\n")
    print(f"{args.out}: {len(out)} tensors; {args.config_out}: {cfg}")


if __name__ == "__main__":
    main()
