"""Convert a clean-pvnet (or mm-PVNet) checkpoint to posefuse safetensors + a runner config.

    python tools/convert_pvnet.py --checkpoint data/model/pvnet/cat/199.pth \
        --out pvnet_cat.safetensors --config-out pvnet_cat.json
    python tools/convert_pvnet.py --checkpoint mm_pvnet_cat.pth --diameter 0.1508 \
        --out mm_pvnet_cat.safetensors --config-out mm_pvnet_cat.json

An mm-PVNet checkpoint (keys `rgb.*`, `depth.resnet18_8s.*`, `fusion.*`: the module layout of
tools/ref/gen_mm_pvnet.py's `MmPVNet`) is recognised by `fusion.convraw.3.weight` and gets an
`mm-pvnet` config, which needs the object's diameter in metres (--diameter).

A clean-pvnet checkpoint (lib/utils/net_utils.py `save_model`) is a dict with the network's
state_dict under `net` (and `optim`, `scheduler`, `recorder`, `epoch`); a bare state_dict is
accepted too. A `module.` prefix (DataParallel) is stripped, `num_batches_tracked` dropped;
every other key is written as is (f32), so the engine's loader reports anything it does not
expect. K comes from `convraw.3.weight`: its output channels are seg_dim + 2K (seg_dim is 2
in clean-pvnet; --seg-dim otherwise).

The checkpoint is read with `weights_only=True` first; a checkpoint whose training state
holds pickled Python objects needs --trust-pickle (only for files you trust: unpickling runs
code). torch + safetensors only; no downloads.
"""
import argparse
import json

import torch
from safetensors.torch import save_file


def load_state_dict(path, trust_pickle):
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - torch raises several types for refused pickles
        if not trust_pickle:
            raise SystemExit(f"{path}: not loadable with weights_only=True ({e}); rerun with --trust-pickle if you trust it")
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    sd = ckpt.get("net", ckpt) if isinstance(ckpt, dict) else ckpt
    if not isinstance(sd, dict):
        raise SystemExit(f"{path}: expected a state_dict or a dict with 'net', found {type(sd).__name__}")
    out = {}
    for k, v in sd.items():
        if k.startswith("module."):
            k = k[len("module."):]
        if k.endswith("num_batches_tracked") or not torch.is_tensor(v):
            continue
        out[k] = v.detach().to(torch.float32).contiguous()
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", required=True, help="clean-pvnet .pth (a dict with 'net') or a bare state_dict")
    ap.add_argument("--out", required=True, help="output .safetensors")
    ap.add_argument("--config-out", required=True, help="output runner config .json")
    ap.add_argument("--seg-dim", type=int, default=2, help="segmentation channels (clean-pvnet: 2)")
    ap.add_argument("--diameter", type=float, help="mm-PVNet: the object's diameter in metres")
    ap.add_argument("--trust-pickle", action="store_true", help="allow full unpickling of the checkpoint")
    args = ap.parse_args()

    sd = load_state_dict(args.checkpoint, args.trust_pickle)
    mm = "fusion.convraw.3.weight" in sd
    key = "fusion.convraw.3.weight" if mm else "convraw.3.weight"
    head = sd.get(key)
    if head is None:
        raise SystemExit("no convraw.3.weight (PVNet) or fusion.convraw.3.weight (mm-PVNet): not a clean-pvnet Resnet18 checkpoint")
    vertex = head.shape[0] - args.seg_dim
    if vertex <= 0 or vertex % 2:
        raise SystemExit(f"{key} has {head.shape[0]} outputs: not seg_dim {args.seg_dim} + 2K")
    config = {"num_keypoints": vertex // 2, "seg_dim": args.seg_dim, "bn_eps": 1e-5}
    if mm:
        if args.diameter is None or not args.diameter > 0:
            raise SystemExit("an mm-PVNet checkpoint: give the object's diameter in metres with --diameter")
        config["diameter"] = args.diameter
    save_file(sd, args.out, metadata={"converter": "tools/convert_pvnet.py", "source": args.checkpoint})
    with open(args.config_out, "w") as f:
        json.dump(config, f, indent=2)
        f.write("\n")
    print(f"{args.out}: {len(sd)} tensors; {args.config_out}: {config}")


if __name__ == "__main__":
    main()
