"""Convert the public HMR2.0 checkpoint into posefuse's .safetensors (+ a runner config).

    python tools/convert_hmr2.py logs/train/multiruns/hmr2/0/checkpoints/epoch=35-step=1000000.ckpt \
        hmr2.safetensors [--config hmr2.json]

The checkpoint comes from 4D-Humans' `hmr2_data.tar.gz` (its README has the download link);
`model_config.yaml` two directories above the .ckpt is read to check the head settings
posefuse implements (TRANSFORMER_INPUT 'zero', IEF_ITERS 1, 6-D joints) and the backbone size.

Kept: `backbone.*` (the ViTPose-H encoder) and `smpl_head.*` (the decoder head and its
mean-parameter buffers). Dropped: `smpl.*` (SMPL's own data, which may not be redistributed:
convert the SMPL model separately with tools/convert_smpl.py), `discriminator.*` and
anything else. The written config runs the model with `posefuse run hmr2`.

Needs torch and safetensors. Lightning pickles other objects (hyper-parameters, callbacks)
next to the weights; classes that are not installed are unpickled as stand-ins.
"""
import argparse
import json
import os
import pickle
import re
import sys

import torch
from safetensors.torch import save_file


class _Stub:
    def __init__(self, *args, **kwargs):
        pass

    def __setstate__(self, state):
        pass


class _StubUnpickler(pickle.Unpickler):
    def find_class(self, module, name):
        try:
            return super().find_class(module, name)
        except (ImportError, AttributeError):
            return type(name, (_Stub,), {})


class _StubPickle:
    Unpickler = _StubUnpickler
    load = pickle.load
    __name__ = "stub_pickle"


def load_state_dict(path):
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception:  # noqa: BLE001 - Lightning checkpoints hold more than tensors
        ckpt = torch.load(path, map_location="cpu", weights_only=False, pickle_module=_StubPickle)
    sd = ckpt.get("state_dict", ckpt) if isinstance(ckpt, dict) else ckpt
    if not isinstance(sd, dict):
        raise SystemExit(f"{path}: no state_dict found (top-level keys: {list(ckpt)[:10]})")
    return sd


def read_model_config(ckpt_path):
    cfg_path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(ckpt_path))), "..", "model_config.yaml")
    for candidate in [cfg_path, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(ckpt_path))), "model_config.yaml")]:
        if os.path.exists(candidate):
            return candidate, open(candidate).read()
    return None, None


def check_config(text, where):
    """Refuses head settings posefuse does not implement (a plain-text scan; no yaml needed)."""
    def value(key):
        m = re.search(rf"^\s*{key}\s*:\s*([^\s#]+)", text, re.MULTILINE)
        return m.group(1).strip("'\"") if m else None

    problems = []
    if value("TRANSFORMER_INPUT") not in (None, "zero"):
        problems.append(f"TRANSFORMER_INPUT {value('TRANSFORMER_INPUT')} (posefuse implements 'zero')")
    if value("IEF_ITERS") not in (None, "1"):
        problems.append(f"IEF_ITERS {value('IEF_ITERS')} (posefuse implements 1)")
    if value("JOINT_REP") not in (None, "6d"):
        problems.append(f"JOINT_REP {value('JOINT_REP')} (posefuse implements 6d)")
    if problems:
        raise SystemExit(f"{where}: unsupported head settings: " + "; ".join(problems))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("ckpt")
    ap.add_argument("dst")
    ap.add_argument("--config", help="where to write the runner's JSON config (default: next to dst)")
    ap.add_argument("--backbone-heads", type=int, help="attention heads of the backbone (default: by its width)")
    args = ap.parse_args()

    sd = load_state_dict(args.ckpt)
    kept = {k: v.detach().to(torch.float32).contiguous() for k, v in sd.items()
            if k.startswith(("backbone.", "smpl_head.")) and torch.is_tensor(v)}
    dropped = sorted({k.split(".")[0] for k in sd if k not in kept})
    if not any(k.startswith("backbone.") for k in kept) or not any(k.startswith("smpl_head.") for k in kept):
        raise SystemExit(f"{args.ckpt}: expected backbone.* and smpl_head.* keys, found prefixes "
                         f"{sorted({k.split('.')[0] for k in sd})}")
    where, text = read_model_config(args.ckpt)
    head_count = 8
    if text is not None:
        check_config(text, where)
        m = re.search(r"^\s*heads\s*:\s*(\d+)", text, re.MULTILINE)
        head_count = int(m.group(1)) if m else 8
    else:
        print("note: model_config.yaml not found next to the checkpoint; assuming HMR2's defaults", file=sys.stderr)

    pos = kept["backbone.pos_embed"]
    d = pos.shape[-1]
    depth = len({k.split(".")[2] for k in kept if k.startswith("backbone.blocks.")})
    hidden = kept["backbone.blocks.0.mlp.fc1.weight"].shape[0]
    heads = args.backbone_heads or {1280: 16, 1024: 16, 768: 12, 384: 6}.get(d)
    if heads is None:
        raise SystemExit(f"backbone width {d}: cannot infer the head count; pass --backbone-heads")
    layers = len({k.split(".")[4] for k in kept if k.startswith("smpl_head.transformer.transformer.layers.")})
    inner = kept["smpl_head.transformer.transformer.layers.0.0.fn.to_qkv.weight"].shape[0] // 3
    dim = kept["smpl_head.decpose.weight"].shape[1]
    mlp_dim = kept["smpl_head.transformer.transformer.layers.0.2.fn.net.0.weight"].shape[0]
    joints = kept["smpl_head.decpose.weight"].shape[0] // 6
    config = {
        "vit": {"img_size": [256, 192], "patch_size": 16, "embed_dim": d, "depth": depth, "num_heads": heads,
                "mlp_ratio": hidden / d},
        "head": {"dim": dim, "depth": layers, "heads": head_count, "dim_head": inner // head_count, "mlp_dim": mlp_dim, "joints": joints},
    }
    save_file(kept, args.dst, metadata={"source": os.path.basename(args.ckpt), "format": "hmr2"})
    cfg_path = args.config or os.path.splitext(args.dst)[0] + ".json"
    with open(cfg_path, "w") as f:
        json.dump(config, f, indent=2)
    print(f"{args.dst}: {len(kept)} tensors (dropped: {', '.join(dropped) or 'nothing'}); config {cfg_path}",
          file=sys.stderr)


if __name__ == "__main__":
    main()
