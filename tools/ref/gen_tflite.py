"""Golden fixture for the TFLite importer: LiteRT runs of BlazePose's lite landmark model and
person detector, plus LiteRT CPU timings of all four models.

    python tools/ref/gen_tflite.py            # fixture (+ --bench for the timing table)
    python tools/ref/gen_tflite.py --bench-only

Needs the .tflite files from tools/fetch_blazepose.py (default folder target/blazepose) and
the reference stack (ai-edge-litert, tflite, numpy, safetensors, opencv-python-headless,
scikit-image); no TensorFlow.

Reference runtime: `ai_edge_litert.interpreter.Interpreter` with the built-in op resolver and
no default delegate (OpResolverType.BUILTIN_WITHOUT_DEFAULT_DELEGATES: TFLite's own reference
/optimised CPU kernels, not XNNPACK, whose fp16-weight handling and summation order differ).

Inputs (two cases):
  seeded: the project's seeded generator (tools/ref/seeded.py `seeded_tensor`, the same as
          posefuse_engine::weights::seeded_tensor in Rust), so the Rust test regenerates the
          input bit for bit instead of loading it: v = seeded_tensor(KEY, shape, seed), which
          for these shapes (leading dimension 1) is 0.1 r with r uniform in [-1, 1); then, in
          float32 (a multiply, then an add; no fused multiply-add):
            landmark input = v * 5 + 0.5   KEY "tflite.landmark_input", shape (1, 256, 256, 3), in [0, 1)
            detector input = v * 10        KEY "tflite.detector_input", shape (1, 224, 224, 3), in [-1, 1)
          The first 16 values of each are stored (`seeded.{model}.input_head`) to check that.
  image:  scikit-image's `astronaut` (512 x 512 RGB, public domain) resized to 256 x 256 with
          cv2.INTER_AREA (a plain resize, not MediaPipe's ROI crop), stored as uint8
          `image.input_u8` (1, 256, 256, 3); in float32:
            landmark input = q / 255                          in [0, 1]
            detector input = q[:, 16:240, 16:240, :] / 127.5 - 1   in [-1, 1] (224 x 224 centre crop)
          (a division then a subtraction, as Rust's `q as f32 / 127.5 - 1.0`).

Keys (metadata `keys` maps each key to its model, case, tensor name and index, shape and the
dtype it is stored in):
  image.input_u8                             uint8 (1, 256, 256, 3)
  seeded.{model}.input_head                  float32 (16,): the first values of the seeded input
  {model}.{case}.{output tensor name}        every graph output; float32, except outputs of at least
                                             65,536 values (the 256 x 256 segmentation
                                             logits and the 64 x 64 x 39 heatmap) every 7th value, f32
  {model}.image.tensors.{i}                  a few intermediate activations (image case), whole
                                             when small, else a corner slice (metadata `slice`,
                                             per-axis [start, stop]): the top-left and bottom-
                                             right 8 x 8 windows (.tl, .br) of the first 8 channels
  model = landmark_lite | detector.

Timings (--bench): median of --runs invocations after --warmup, batch 1, --threads threads,
for the built-in resolver and for the default resolver (which applies the XNNPACK delegate);
printed and written between `<!-- bench:begin -->` / `<!-- bench:end -->` in --md.
"""
import argparse
import hashlib
import json
import os
import platform
import subprocess
import sys
import time

import numpy as np
from ai_edge_litert.interpreter import Interpreter, OpResolverType
from safetensors.numpy import save_file

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
sys.path.insert(0, os.path.join(ROOT, "tools"))
from convert_tflite import convert  # noqa: E402  (option decoding for picking intermediates)
from tflite_inventory import replace_section  # noqa: E402
from seeded import seeded_tensor  # noqa: E402  (tools/ref/seeded.py)

MODELS = {"detector": "pose_detection.tflite", "landmark_lite": "pose_landmark_lite.tflite",
          "landmark_full": "pose_landmark_full.tflite", "landmark_heavy": "pose_landmark_heavy.tflite"}
FIXTURE_MODELS = ("landmark_lite", "detector")
SUBSAMPLE_ABOVE, SUBSAMPLE_STRIDE = 65536, 7
CORNER, MAX_CH, WHOLE_UP_TO = 8, 8, 2048


def interpreter(path, builtin=True, threads=2, preserve=False):
    kw = {"experimental_op_resolver_type": OpResolverType.BUILTIN_WITHOUT_DEFAULT_DELEGATES} if builtin else {}
    it = Interpreter(model_path=path, num_threads=threads, experimental_preserve_all_tensors=preserve, **kw)
    it.allocate_tensors()
    return it


SEEDED = {"landmark_lite": ("tflite.landmark_input", (1, 256, 256, 3), np.float32(5.0), np.float32(0.5)),
          "detector": ("tflite.detector_input", (1, 224, 224, 3), np.float32(10.0), np.float32(0.0))}


def seeded_input(model, seed):
    key, shape, mul, add = SEEDED[model]
    v = seeded_tensor(key, shape, seed)
    return (v * mul + add) if add else (v * mul)


def image_input(model, q):
    q = q.astype(np.float32)
    if model == "detector":
        return q[:, 16:240, 16:240, :] / np.float32(127.5) - np.float32(1.0)
    return q / np.float32(255.0)


def pick_intermediates(graph):
    """Operator outputs worth checking first on the Rust side: the first op of each kind and
    variant whose semantics are easy to get wrong (asymmetric SAME padding at stride 2,
    DEPTH_TO_SPACE channel order, half-pixel resize, pooling, the final logistic)."""
    want = [
        ("CONV_2D", lambda o: True),
        ("DEPTHWISE_CONV_2D", lambda o: o["padding"] == "SAME" and o["stride_w"] == 1),
        ("DEPTHWISE_CONV_2D", lambda o: o["padding"] == "SAME" and o["stride_w"] == 2),
        ("DEPTHWISE_CONV_2D", lambda o: o["padding"] == "VALID" and o["stride_w"] == 2),
        ("PAD", lambda o: True),
        ("MAX_POOL_2D", lambda o: True),
        ("ADD", lambda o: True),
        ("RESIZE_BILINEAR", lambda o: True),
        ("DEPTH_TO_SPACE", lambda o: True),
        ("CONCATENATION", lambda o: True),
        ("LOGISTIC", lambda o: True),
    ]
    picks = []
    for kind, cond in want:
        for e in graph["operators"]:
            if e["op"] == kind and cond(e["options"]) and e["outputs"][0] not in graph["outputs"]:
                picks.append(e)
                break
    return picks


def corner_slices(shape):
    """Whole tensor if small; else top-left and bottom-right CORNER x CORNER windows (SAME
    padding's extra row/column lies bottom/right) of the first MAX_CH channels."""
    if int(np.prod(shape)) <= WHOLE_UP_TO or len(shape) != 4:
        return [("", [[0, s] for s in shape])]
    n, h, w, c = shape
    ch = [0, min(c, MAX_CH)]
    if h <= CORNER and w <= CORNER:
        return [("", [[0, n], [0, h], [0, w], ch])]
    tl = [[0, n], [0, min(h, CORNER)], [0, min(w, CORNER)], ch]
    br = [[0, n], [max(h - CORNER, 0), h], [max(w - CORNER, 0), w], ch]
    return [(".tl", tl), (".br", br)]


def fixture(args):
    from skimage.data import astronaut
    import cv2

    image = cv2.resize(astronaut(), (256, 256), interpolation=cv2.INTER_AREA)[None].astype(np.uint8)
    tensors = {"image.input_u8": image}
    keys = {"image.input_u8": {"case": "image", "shape": list(image.shape), "stored": "uint8"}}
    models_meta = {}

    for model in FIXTURE_MODELS:
        path = os.path.join(args.models_dir, MODELS[model])
        graph, _, _ = convert(path)
        T = {t["index"]: t for t in graph["tensors"]}
        models_meta[model] = {"file": MODELS[model], "sha256": hashlib.sha256(open(path, "rb").read()).hexdigest()}
        picks = pick_intermediates(graph)
        for case in ("seeded", "image"):
            it = interpreter(path, builtin=True, threads=1, preserve=(case == "image"))
            if case == "seeded":
                x = seeded_input(model, args.seed)
                key = f"seeded.{model}.input_head"
                tensors[key] = np.ascontiguousarray(x.reshape(-1)[:16])
                k, shape, mul, add = SEEDED[model]
                keys[key] = {"model": model, "case": "seeded", "seeded_key": k, "seed": args.seed,
                             "shape": list(shape), "formula": f"seeded_tensor * {mul}" + (f" + {add}" if add else ""),
                             "range": [float(x.min()), float(x.max())], "stored": "float32 (first 16 values)"}
            else:
                x = image_input(model, image)
            d = it.get_input_details()
            assert len(d) == 1 and tuple(d[0]["shape"]) == x.shape, (d, x.shape)
            it.set_tensor(d[0]["index"], x)
            it.invoke()
            for o in it.get_output_details():
                name = T[o["index"]]["name"] or f"output.{graph['outputs'].index(o['index'])}"
                y = it.get_tensor(o["index"]).astype(np.float32)
                # The segmentation logits and the heatmap: every 7th value of the flat output
                # (7 is coprime with 256, 64 and 39, so every row, column and channel is hit),
                # exact f32, a sixth of what float16 of the whole would take.
                stride = SUBSAMPLE_STRIDE if y.size >= SUBSAMPLE_ABOVE else 1
                key = f"{model}.{case}.{name}"
                tensors[key] = np.ascontiguousarray(y.reshape(-1)[::stride]) if stride > 1 else y
                keys[key] = {"model": model, "case": case, "tensor": name, "index": int(o["index"]),
                             "output": graph["outputs"].index(o["index"]), "shape": list(y.shape),
                             "stored": "float32" if stride == 1 else f"float32, flat[::{stride}]", "stride": stride}
                print(f"  {key:40s} {y.shape} stride {stride} range [{y.min():.4g}, {y.max():.4g}]")
            if case != "image":
                continue
            for e in picks:
                ti = e["outputs"][0]
                y = it.get_tensor(ti).astype(np.float32)
                for suffix, sl in corner_slices(list(y.shape)):
                    key = f"{model}.image.tensors.{ti}{suffix}"
                    tensors[key] = np.ascontiguousarray(y[tuple(slice(a, b) for a, b in sl)])
                    keys[key] = {"model": model, "case": "image", "tensor": T[ti]["name"], "index": ti,
                                 "op_index": e["index"], "op": e["op"], "options": e["options"],
                                 "shape": list(y.shape), "slice": sl, "stored": "float32"}
                    print(f"  {key:40s} {e['op']} {tuple(y.shape)} slice {sl}")

    meta = {
        "format": "posefuse.tflite-fixture/1",
        "runtime": "ai-edge-litert Interpreter, BUILTIN_WITHOUT_DEFAULT_DELEGATES, 1 thread",
        "seed": str(args.seed),
        "seeded_input": (f"seeded_tensor(KEY, shape, {args.seed}) (tools/ref/seeded.py): landmark "
                         "KEY tflite.landmark_input (1,256,256,3), v*5+0.5; detector KEY tflite.detector_input "
                         "(1,224,224,3), v*10 (float32)"),
        "image_input": "skimage.data.astronaut() resized to 256x256 with cv2.INTER_AREA, RGB uint8",
        "landmark_image_input": "image.input_u8 / 255 (float32)",
        "detector_image_input": "image.input_u8[:, 16:240, 16:240, :] / 127.5 - 1 (float32)",
        "subsampled_outputs": (f"graph outputs with at least {SUBSAMPLE_ABOVE} values are stored as every "
                               f"{SUBSAMPLE_STRIDE}th value of the flattened output (keys[..].stride)"),
        "models": json.dumps(models_meta),
        "keys": json.dumps(keys),
    }
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    save_file(tensors, args.out, metadata=meta)
    print(f"wrote {args.out}: {len(tensors)} tensors, {os.path.getsize(args.out):,} B")


def bench(args):
    rows = []
    for model, fname in MODELS.items():
        path = os.path.join(args.models_dir, fname)
        row = [model]
        for builtin in (True, False):
            it = interpreter(path, builtin=builtin, threads=args.threads)
            d = it.get_input_details()[0]
            it.set_tensor(d["index"], np.random.default_rng(0).uniform(0, 1, d["shape"]).astype(np.float32))
            for _ in range(args.warmup):
                it.invoke()
            t = []
            for _ in range(args.runs):
                t0 = time.perf_counter()
                it.invoke()
                t.append(time.perf_counter() - t0)
            row.append(float(np.median(t)) * 1e3)
            del it
        rows.append(row)
        print(f"  {model:16s} builtin {row[1]:8.2f} ms   xnnpack {row[2]:8.2f} ms")
    try:
        cpu = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        cpu = next((l.split(":", 1)[1].strip() for l in cpu.splitlines() if l.startswith("Model name")), platform.processor())
    except OSError:
        cpu = platform.processor()
    import ai_edge_litert
    body = ["## LiteRT CPU timings", "",
            f"ai-edge-litert {getattr(ai_edge_litert, '__version__', '?')}, {args.threads} threads, batch 1, "
            f"median of {args.runs} runs after {args.warmup} warm-up runs; {cpu}, {os.cpu_count()} logical CPUs "
            f"(`python tools/ref/gen_tflite.py --bench-only`).", "",
            "| model | built-in resolver (no delegate) ms | default resolver + XNNPACK ms |", "| --- | --- | --- |"]
    body += [f"| {m} | {a:.2f} | {b:.2f} |" for m, a, b in rows]
    replace_section(args.md, "<!-- bench:begin -->", "<!-- bench:end -->", "\n".join(body))
    print(f"updated {args.md}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models-dir", default=os.path.join(ROOT, "target", "blazepose"), help="folder with the .tflite files")
    ap.add_argument("--out", default=os.path.join(ROOT, "tests", "fixtures", "tflite_blazepose.safetensors"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--bench", action="store_true", help="also time LiteRT on all four models")
    ap.add_argument("--bench-only", action="store_true", help="only time LiteRT, write no fixture")
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--md", default=os.path.join(ROOT, "tools", "tflite_inventory.md"), help="markdown file for the timing table")
    args = ap.parse_args()
    for f in (MODELS[m] for m in (MODELS if (args.bench or args.bench_only) else FIXTURE_MODELS)):
        if not os.path.exists(os.path.join(args.models_dir, f)):
            sys.exit(f"gen_tflite: {os.path.join(args.models_dir, f)} missing; run tools/fetch_blazepose.py first")
    if not args.bench_only:
        fixture(args)
    if args.bench or args.bench_only:
        bench(args)


if __name__ == "__main__":
    main()
