"""Convert DenseFusion checkpoints to posefuse safetensors + a `densefusion` runner config.

    python tools/convert_densefusion.py --estimator trained_models/linemod/pose_model_9_0.0131.pth \
        --refiner trained_models/linemod/pose_refine_model_493_0.0062.pth \
        --out densefusion_linemod.safetensors --config-out densefusion_linemod.json

Both files are bare state_dicts (tools/train.py saves `estimator.state_dict()` and
`refiner.state_dict()`). The estimator's keys are written as they are (`cnn.model.module.*`
stays: the image branch sits in `nn.DataParallel`; the PSP `classifier.*` is kept, the runner
reads and drops it); the refiner's go under `refiner.` (its names clash with the
estimator's). O comes from `conv4_c.weight`; the refinement count is 4 for O = 13 (LINEMOD)
and 2 for O = 21 (YCB-Video) as tools/eval_*.py iterate, else --iterations.

The key set and shapes are checked against the modules of tools/ref/gen_densefusion.py (written
to lib/network.py's definitions) before anything is written: missing, unexpected and
mis-shaped keys are listed. Read with `weights_only=True`; torch + safetensors only.
"""
import argparse
import json
import os
import sys

import torch
from safetensors.torch import save_file

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "ref"))
from gen_densefusion import PoseNet, PoseRefineNet  # noqa: E402

ITERATIONS = {13: 4, 21: 2}


def load(path):
    sd = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(sd, dict) or not all(torch.is_tensor(v) for v in sd.values()):
        raise SystemExit(f"{path}: expected a bare state_dict of tensors")
    return {k: v.detach().to(torch.float32).contiguous() for k, v in sd.items()}


def check_keys(what, got, module, prefix="", model_name="DenseFusion's"):
    """Lists every key problem of `got` against the module's state_dict."""
    want = {prefix + k: tuple(v.shape) for k, v in module.state_dict().items()}
    have = {k: tuple(v.shape) for k, v in got.items()}
    missing = sorted(set(want) - set(have))
    unexpected = sorted(set(have) - set(want))
    shapes = sorted(f"{k}: {have[k]} (expected {want[k]})" for k in set(want) & set(have) if want[k] != have[k])
    if missing or unexpected or shapes:
        lines = [f"{what}: the keys do not match {model_name}"]
        for name, items in (("missing", missing), ("unexpected", unexpected), ("shape", shapes)):
            if items:
                lines.append(f"  {name} ({len(items)}): " + ", ".join(items[:8]) + (" ..." if len(items) > 8 else ""))
        raise SystemExit("\n".join(lines))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--estimator", required=True, help="PoseNet state_dict (.pth)")
    ap.add_argument("--refiner", help="PoseRefineNet state_dict (.pth), optional")
    ap.add_argument("--iterations", type=int, help="refinement iterations (default: 4 for 13 objects, 2 for 21)")
    ap.add_argument("--out", required=True, help="output .safetensors")
    ap.add_argument("--config-out", required=True, help="output runner config .json")
    args = ap.parse_args()

    est = load(args.estimator)
    if "conv4_c.weight" not in est:
        raise SystemExit(f"{args.estimator}: no conv4_c.weight: not a DenseFusion PoseNet state_dict")
    num_obj = est["conv4_c.weight"].shape[0]
    # N does not shape any parameter (AvgPool1d has none): any value builds the same keys.
    check_keys(args.estimator, est, PoseNet(500, num_obj))
    out = dict(est)
    config = {"num_obj": num_obj, "refine_iterations": 0}
    if args.refiner:
        ref = load(args.refiner)
        check_keys(args.refiner, ref, PoseRefineNet(500, num_obj))
        out.update({"refiner." + k: v for k, v in ref.items()})
        iterations = args.iterations if args.iterations is not None else ITERATIONS.get(num_obj)
        if iterations is None or iterations < 1:
            raise SystemExit(f"{num_obj} objects: give the refinement count with --iterations (LINEMOD 4, YCB 2)")
        config["refine_iterations"] = iterations
    save_file(out, args.out, metadata={"converter": "tools/convert_densefusion.py", "source": args.estimator})
    with open(args.config_out, "w") as f:
        json.dump(config, f, indent=2)
        f.write("\n")
    print(f"{args.out}: {len(out)} tensors; {args.config_out}: {config}")


if __name__ == "__main__":
    main()
