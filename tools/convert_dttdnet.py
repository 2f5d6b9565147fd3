"""Convert a DTTDNet checkpoint to posefuse safetensors + a `dttdnet` runner config.

    python tools/convert_dttdnet.py --checkpoint m8p4_filter.pth \
        --out dttdnet_m8p4_filter.safetensors --config-out dttdnet_m8p4_filter.json

The released checkpoints (`m8p4.pth`, `m8p4_filter.pth`) are bare state_dicts loaded with
`strict=True`; the keys are written as they are. The config is read from the shapes: N from
`ptnet.decoder.fc3.weight` (3 N rows; the filter's N/2 + 1 bins would not tell odd from
even), O from `posepred.conv_c.mlp.6.weight`, base_latent from `ptnet.ptfeat.weight`,
embedding_dim from the point fusion's projection, the layer counts from the encoder layers
present, `filter_enhance` from `filter_enhance.complex_weight`.

The key set and shapes are checked against the modules of tools/ref/gen_dttdnet.py (written
to DTTD2's model files) before anything is written. Read with `weights_only=True`; torch +
safetensors only.
"""
import argparse
import json
import os
import re
import sys

import torch
from safetensors.torch import save_file

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "ref"))
from convert_densefusion import check_keys  # noqa: E402  (tools/ is the script's directory)
from gen_dttdnet import PoseNet  # noqa: E402


def layers(sd, branch):
    pat = re.compile(rf"fusion\.layers\.0\.{branch}\.transformer\.transformer\.layers\.(\d+)\.")
    found = {int(m.group(1)) for k in sd if (m := pat.match(k))}
    return max(found) + 1 if found else 0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", required=True, help="DTTDNet state_dict (.pth)")
    ap.add_argument("--out", required=True, help="output .safetensors")
    ap.add_argument("--config-out", required=True, help="output runner config .json")
    args = ap.parse_args()

    sd = torch.load(args.checkpoint, map_location="cpu", weights_only=True)
    if not isinstance(sd, dict) or not all(torch.is_tensor(v) for v in sd.values()):
        raise SystemExit(f"{args.checkpoint}: expected a bare state_dict of tensors")
    sd = {k: v.detach().to(torch.float32).contiguous() for k, v in sd.items()}
    need = ["ptnet.decoder.fc3.weight", "posepred.conv_c.mlp.6.weight", "ptnet.ptfeat.weight",
            "fusion.layers.0.point_fusion.linear_projection.weight"]
    absent = [k for k in need if k not in sd]
    if absent:
        raise SystemExit(f"{args.checkpoint}: not a DTTDNet PoseNet state_dict (no {', '.join(absent)})")
    config = {
        "num_points": sd["ptnet.decoder.fc3.weight"].shape[0] // 3,
        "num_obj": sd["posepred.conv_c.mlp.6.weight"].shape[0],
        "base_latent": sd["ptnet.ptfeat.weight"].shape[0],
        "embedding_dim": sd["fusion.layers.0.point_fusion.linear_projection.weight"].shape[0],
        "layer_num_m": layers(sd, "modality_fusion"),
        "layer_num_p": layers(sd, "point_fusion"),
        "filter_enhance": "filter_enhance.complex_weight" in sd,
    }
    model = PoseNet(config["num_points"], config["num_obj"], config["base_latent"], config["embedding_dim"],
                    config["layer_num_m"], config["layer_num_p"])
    if not config["filter_enhance"]:
        model.filter_enhance = None
    check_keys(args.checkpoint, sd, model, model_name="DTTDNet's")
    save_file(sd, args.out, metadata={"converter": "tools/convert_dttdnet.py", "source": args.checkpoint})
    with open(args.config_out, "w") as f:
        json.dump(config, f, indent=2)
        f.write("\n")
    print(f"{args.out}: {len(sd)} tensors; {args.config_out}: {config}")


if __name__ == "__main__":
    main()
