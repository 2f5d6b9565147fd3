"""A plain numpy executor for `posefuse.tflite/1` graphs (tools/convert_tflite.py output), and a
check of it against the LiteRT fixture.

    python tools/ref/tflite_numpy.py PREFIX_DIR     # PREFIX_DIR holds pose_landmark_lite.{json,safetensors}
                                                    # and pose_detection.{json,safetensors}

Why: it proves that the JSON + safetensors pair carries everything needed to reproduce LiteRT
(nothing lost in conversion, DENSIFY folding included), and it spells out, in a few readable
lines each, the TFLite semantics the Rust importer must match:
  - SAME padding: total = max((ceil(in / s) - 1) * s + (k - 1) * d + 1 - in, 0), before =
    total // 2, the extra row/column after (bottom/right);
  - RESIZE_BILINEAR with half_pixel_centers: src = (dst + 0.5) * in / out - 0.5, the lower
    index clamped at 0 and the upper at in - 1 (edge replicate);
  - DEPTH_TO_SPACE (DCR order): out[h*b + i, w*b + j, c] = in[h, w, (i*b + j) * C_out + c];
  - CONV_2D filters are OHWI, DEPTHWISE_CONV_2D filters 1HW(C*m); activations are NHWC.
It also compares every stored constant with LiteRT's tensor of the same index (folded
DENSIFY constants with LiteRT's DENSIFY output), bit for bit, when the .tflite files are there.
Only the operators BlazePose uses are implemented. float32 throughout (float64 accumulation
would hide nothing: the check tolerances below are loose compared with the observed errors).
"""
import argparse
import json
import os
import sys

import numpy as np
from safetensors.numpy import load_file

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from gen_tflite import SEEDED, image_input, seeded_input  # noqa: E402

ACT = {"NONE": lambda x: x, "RELU": lambda x: np.maximum(x, 0), "RELU6": lambda x: np.clip(x, 0, 6),
       "RELU_N1_TO_1": lambda x: np.clip(x, -1, 1), "TANH": np.tanh}


def pad_amounts(size, k, s, d, padding):
    if padding == "VALID":
        return 0, 0, (size - (k - 1) * d - 1) // s + 1
    out = -(-size // s)
    total = max((out - 1) * s + (k - 1) * d + 1 - size, 0)
    return total // 2, total - total // 2, out


def windows(x, kh, kw, o):
    """Padded NHWC x -> (N, OH, OW, KH, KW, C) strided view."""
    pt, pb, oh = pad_amounts(x.shape[1], kh, o["stride_h"], o.get("dilation_h_factor", 1), o["padding"])
    pl, pr, ow = pad_amounts(x.shape[2], kw, o["stride_w"], o.get("dilation_w_factor", 1), o["padding"])
    x = np.pad(x, ((0, 0), (pt, pb), (pl, pr), (0, 0)))
    dh, dw = o.get("dilation_h_factor", 1), o.get("dilation_w_factor", 1)
    n, _, _, c = x.shape
    sn, sh, sw, sc = x.strides
    return np.lib.stride_tricks.as_strided(
        x, (n, oh, ow, kh, kw, c), (sn, sh * o["stride_h"], sw * o["stride_w"], sh * dh, sw * dw, sc))


def resize_bilinear(x, size, align_corners, half_pixel):
    def coords(n_in, n_out):
        scale = (n_in - 1) / (n_out - 1) if align_corners and n_out > 1 else n_in / n_out
        src = (np.arange(n_out, dtype=np.float32) + 0.5) * np.float32(scale) - 0.5 if half_pixel \
            else np.arange(n_out, dtype=np.float32) * np.float32(scale)
        lo = np.maximum(np.floor(src), 0).astype(int)
        hi = np.minimum(np.ceil(src), n_in - 1).astype(int)
        return lo, hi, (src - lo).astype(np.float32)
    y0, y1, fy = coords(x.shape[1], size[0])
    x0, x1, fx = coords(x.shape[2], size[1])
    fy, fx = fy[None, :, None, None], fx[None, None, :, None]
    top = x[:, y0][:, :, x0] * (1 - fx) + x[:, y0][:, :, x1] * fx
    bot = x[:, y1][:, :, x0] * (1 - fx) + x[:, y1][:, :, x1] * fx
    return top * (1 - fy) + bot * fy


def run(graph, consts, x):
    env = {int(k.split(".")[1]): v for k, v in consts.items()}
    env[graph["inputs"][0]] = x.astype(np.float32)
    for e in graph["operators"]:
        o, op = e["options"], e["op"]
        a = [env[i] if i >= 0 else None for i in e["inputs"]]
        if op == "DEQUANTIZE":
            y = a[0].astype(np.float32)
        elif op == "CONV_2D":
            w = a[1]  # O H W I
            y = np.einsum("nhwijc,oijc->nhwo", windows(a[0], w.shape[1], w.shape[2], o), w, optimize=True)
            y = ACT[o["fused_activation_function"]](y + (a[2] if len(a) > 2 and a[2] is not None else 0))
        elif op == "DEPTHWISE_CONV_2D":
            w = a[1][0]  # H W C*m
            xin = np.repeat(a[0], o["depth_multiplier"], axis=3) if o["depth_multiplier"] > 1 else a[0]
            y = np.einsum("nhwijc,ijc->nhwc", windows(xin, w.shape[0], w.shape[1], o), w, optimize=True)
            y = ACT[o["fused_activation_function"]](y + (a[2] if len(a) > 2 and a[2] is not None else 0))
        elif op == "MAX_POOL_2D":
            y = ACT[o["fused_activation_function"]](windows(a[0], o["filter_height"], o["filter_width"], o).max(axis=(3, 4)))
        elif op == "ADD":
            y = ACT[o["fused_activation_function"]](a[0] + a[1])
        elif op == "PAD":
            y = np.pad(a[0], [tuple(p) for p in a[1].tolist()])
        elif op == "RESHAPE":
            y = a[0].reshape(env[e["outputs"][0]].shape if e["outputs"][0] in env else
                             [int(s) for s in a[1]] if len(a) > 1 else o["new_shape"])
        elif op == "CONCATENATION":
            y = ACT[o["fused_activation_function"]](np.concatenate(a, axis=o["axis"]))
        elif op == "RESIZE_BILINEAR":
            y = resize_bilinear(a[0], [int(s) for s in a[1]], o["align_corners"], o["half_pixel_centers"])
        elif op == "DEPTH_TO_SPACE":
            b = o["block_size"]
            n, h, w, c = a[0].shape
            y = a[0].reshape(n, h, w, b, b, c // (b * b)).transpose(0, 1, 3, 2, 4, 5).reshape(n, h * b, w * b, c // (b * b))
        elif op == "LOGISTIC":
            y = 1 / (1 + np.exp(-a[0]))
        else:
            raise NotImplementedError(op)
        env[e["outputs"][0]] = np.ascontiguousarray(y, dtype=np.float32)
    return env


def check_constants(tflite_path, graph, consts):
    """Every stored constant equals LiteRT's tensor bit for bit (a folded DENSIFY's constant
    equals LiteRT's DENSIFY output). Returns the number of mismatches."""
    from gen_tflite import interpreter
    it = interpreter(tflite_path, builtin=True, threads=1, preserve=True)
    d = it.get_input_details()[0]
    it.set_tensor(d["index"], np.zeros(d["shape"], np.float32))
    it.invoke()
    fold = {f["input"]: f["output"] for f in graph.get("folded", [])}
    bad = 0
    for k, a in consts.items():
        i = int(k.split(".")[1])
        ref = it.get_tensor(fold.get(i, i))
        if ref.dtype != a.dtype or ref.shape != a.shape or not np.array_equal(ref, a):
            bad += 1
            print(f"  constant {k} differs from LiteRT's tensor {fold.get(i, i)}")
    print(f"  {graph['source']}: {len(consts)} constants equal LiteRT's ({len(fold)} densified)" if not bad else "")
    return bad


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("converted", help="folder with pose_landmark_lite.{json,safetensors} and pose_detection.{json,safetensors}")
    ap.add_argument("--tflite-dir", default=os.path.join(HERE, "..", "..", "target", "blazepose"),
                    help="folder with the source .tflite files, to compare the constants with LiteRT's (skipped if absent)")
    ap.add_argument("--fixture", default=os.path.join(HERE, "..", "..", "tests", "fixtures", "tflite_blazepose.safetensors"))
    args = ap.parse_args()
    from safetensors import safe_open
    with safe_open(args.fixture, "np") as f:
        meta = f.metadata()
    fx = load_file(args.fixture)
    keys = json.loads(meta["keys"])
    worst, bad = 0.0, 0
    for model, prefix in (("landmark_lite", "pose_landmark_lite"), ("detector", "pose_detection")):
        graph = json.load(open(os.path.join(args.converted, prefix + ".json")))
        consts = load_file(os.path.join(args.converted, prefix + ".safetensors"))
        src = os.path.join(args.tflite_dir, graph["source"])
        if os.path.exists(src):
            bad += check_constants(src, graph, consts)
        for case in ("seeded", "image"):
            x = seeded_input(model, int(meta["seed"])) if case == "seeded" else image_input(model, fx["image.input_u8"])
            env = run(graph, consts, x)
            for k, m in keys.items():
                if m.get("model") != model or m.get("case") != case or "index" not in m:
                    continue
                y = env[m["index"]]
                if "slice" in m:
                    y = y[tuple(slice(a, b) for a, b in m["slice"])]
                ref = fx[k].astype(np.float32)
                err = float(np.abs(y - ref).max())
                scale = float(np.abs(ref).max()) or 1.0
                rel = err / scale
                worst = max(worst, rel)
                print(f"  {k:40s} max |numpy - LiteRT| {err:.3g} (rel. to max {rel:.2g})")
    print(f"worst relative error {worst:.2g}")
    sys.exit(0 if worst < 2e-3 and not bad else 1)


if __name__ == "__main__":
    main()
