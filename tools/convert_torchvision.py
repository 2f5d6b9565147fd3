"""Convert a torchvision checkpoint (a state_dict saved by torch.save, e.g. the ImageNet weights
users download themselves) to posefuse safetensors + a runner config.

    python tools/convert_torchvision.py --model maxvit_t --checkpoint maxvit_t-bc5ab103.pth \
        --out maxvit_t.safetensors --config-out maxvit.json
    python tools/convert_torchvision.py --model resnet18 --checkpoint resnet18-f37072fd.pth \
        --out resnet18.safetensors --config-out resnet18.json

The keys are written as they are (float tensors as f32; integer buffers such as maxvit's
`relative_position_index` kept as int64, which the engine reads and checks; `num_batches_tracked`
dropped), after checking them against the architecture built by torchvision (`--model`), so a
checkpoint of another model is refused before anything is written. torch, torchvision and
safetensors only; no downloads.
"""
import argparse
import json

import torch
import torchvision
from safetensors.torch import save_file

MODELS = {
    "maxvit_t": ("maxvit", lambda sd: {"input_size": 224, "num_classes": int(sd["classifier.5.weight"].shape[0])}),
    "resnet18": ("resnet18", lambda sd: {}),
}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", required=True, choices=sorted(MODELS))
    ap.add_argument("--checkpoint", required=True, help="a state_dict .pth (or a dict with 'state_dict' / 'model')")
    ap.add_argument("--out", required=True, help="output .safetensors")
    ap.add_argument("--config-out", required=True, help="output runner config .json")
    args = ap.parse_args()

    ckpt = torch.load(args.checkpoint, map_location="cpu", weights_only=True)
    if isinstance(ckpt, dict):
        for k in ("state_dict", "model"):
            if k in ckpt and isinstance(ckpt[k], dict):
                ckpt = ckpt[k]
    sd = {k[len("module."):] if k.startswith("module.") else k: v for k, v in ckpt.items() if torch.is_tensor(v)}
    sd = {k: v for k, v in sd.items() if not k.endswith("num_batches_tracked")}
    want = {k: tuple(v.shape) for k, v in getattr(torchvision.models, args.model)().state_dict().items()
            if not k.endswith("num_batches_tracked")}
    missing = sorted(set(want) - set(sd))
    unexpected = sorted(set(sd) - set(want))
    mismatched = sorted(k for k in set(want) & set(sd) if tuple(sd[k].shape) != want[k])
    if missing or unexpected or mismatched:
        raise SystemExit(f"not a torchvision {args.model} state_dict: {len(missing)} missing (e.g. {missing[:3]}), "
                         f"{len(unexpected)} unexpected (e.g. {unexpected[:3]}), {len(mismatched)} of another shape "
                         f"(e.g. {mismatched[:3]})")
    out = {k: (v.detach().to(torch.float32) if v.is_floating_point() else v.detach().to(torch.int64)).contiguous()
           for k, v in sd.items()}
    runner, config = MODELS[args.model]
    cfg = config(sd)
    save_file(out, args.out, metadata={"converter": "tools/convert_torchvision.py", "model": args.model})
    with open(args.config_out, "w") as f:
        json.dump(cfg, f, indent=2)
        f.write("\n")
    print(f"{args.out}: {len(out)} tensors for `posefuse run {runner}`; {args.config_out}: {cfg}")


if __name__ == "__main__":
    main()
