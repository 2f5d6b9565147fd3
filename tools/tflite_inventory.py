"""Summarise converted `posefuse.tflite/1` models (tools/convert_tflite.py) as markdown.

    python tools/tflite_inventory.py target/conv/pose_detection target/conv/pose_landmark_lite ... \
        [--tflite-dir target/blazepose] [--md tools/tflite_inventory.md]

For each OUT_PREFIX (OUT_PREFIX.json + OUT_PREFIX.safetensors) it lists what the Rust importer
must implement: operator counts, every distinct combination of the options that change the
arithmetic (padding, strides, dilation, activation, depth multiplier, kernel size, resize flags
and output sizes, PAD amounts read from the constant paddings tensor, reshape targets, concat
axes, broadcasting in ADD), graph inputs/outputs, and file sizes.

Why a separate tool: the inventory is regenerated whenever the converter changes, and its
markdown goes between `<!-- inventory:begin -->` / `<!-- inventory:end -->` in --md, so the
LiteRT timing table that tools/ref/gen_tflite.py keeps in the same file is left alone.
"""
import argparse
import collections
import json
import os

from safetensors.numpy import load_file

BEGIN, END = "<!-- inventory:begin -->", "<!-- inventory:end -->"


def replace_section(md_path, begin, end, body, title="# BlazePose TFLite inventory\n\n"):
    """Put body between the begin/end markers of md_path (appending the section if absent)."""
    text = open(md_path).read() if os.path.exists(md_path) else title
    block = f"{begin}\n{body.rstrip()}\n{end}"
    if begin in text and end in text:
        head, rest = text.split(begin, 1)
        text = head + block + rest.split(end, 1)[1]
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    with open(md_path, "w") as f:
        f.write(text)


def summarise(prefix, tflite_dir):
    g = json.load(open(prefix + ".json"))
    st = load_file(prefix + ".safetensors")
    T = {t["index"]: t for t in g["tensors"]}

    def shape(i):
        return tuple(T[i]["shape"]) if i >= 0 else None

    def const(i):
        return st.get(f"tensors.{i}")

    counts = collections.Counter(e["op"] for e in g["operators"])
    combos = collections.defaultdict(collections.Counter)
    for e in g["operators"]:
        o, op, ins = e["options"], e["op"], e["inputs"]
        if op in ("CONV_2D", "DEPTHWISE_CONV_2D"):
            w = shape(ins[1])
            k = f"{w[1]}x{w[2]}"
            key = (f"k {k}, {o['padding']}, stride {o['stride_h']}x{o['stride_w']}, "
                   f"dilation {o['dilation_h_factor']}x{o['dilation_w_factor']}, {o['fused_activation_function']}")
            if op == "DEPTHWISE_CONV_2D":
                key += f", depth_multiplier {o['depth_multiplier']}"
            key += ", bias" if len(ins) > 2 and ins[2] >= 0 else ", no bias"
        elif op in ("MAX_POOL_2D", "AVERAGE_POOL_2D"):
            key = (f"{o['filter_height']}x{o['filter_width']}, {o['padding']}, stride {o['stride_h']}x{o['stride_w']}, "
                   f"{o['fused_activation_function']}")
        elif op in ("RESIZE_BILINEAR", "RESIZE_NEAREST_NEIGHBOR"):
            size = const(ins[1])
            key = (f"align_corners {o['align_corners']}, half_pixel_centers {o['half_pixel_centers']}: "
                   f"{shape(ins[0])[1:3]} -> {tuple(int(x) for x in size)}")
        elif op == "PAD":
            p = const(ins[1])
            key = f"paddings {p.tolist()} (constant value 0)" if p is not None else "paddings: not constant"
        elif op == "RESHAPE":
            s = const(ins[1]) if len(ins) > 1 else None
            key = f"{shape(ins[0])} -> {shape(e['outputs'][0])}"
            key += f" (shape tensor {s.tolist() if s is not None else 'none'}, new_shape {o.get('new_shape', 'absent')})"
        elif op == "CONCATENATION":
            key = f"axis {o['axis']}, {o['fused_activation_function']}, {len(ins)} inputs"
        elif op in ("ADD", "MUL", "SUB"):
            a, b = shape(ins[0]), shape(ins[1])
            key = f"{o['fused_activation_function']}, " + ("same shapes" if a == b else f"broadcast {a} + {b}")
        elif op == "DEPTH_TO_SPACE":
            key = f"block_size {o['block_size']}: {shape(ins[0])} -> {shape(e['outputs'][0])}"
        elif op == "DEQUANTIZE":
            key = f"{T[ins[0]]['dtype']} {'constant' if T[ins[0]]['constant'] else 'activation'} -> {T[e['outputs'][0]]['dtype']}"
        elif op == "LOGISTIC":
            key = f"{shape(ins[0])}"
        else:
            key = json.dumps(o, sort_keys=True)
        combos[op][key] += 1

    name = os.path.basename(prefix)
    lines = [f"## {name}", ""]
    tfl = os.path.join(tflite_dir, g["source"]) if tflite_dir else None
    size_tfl = f"{os.path.getsize(tfl):,} B" if tfl and os.path.exists(tfl) else "?"
    lines.append(f"- source `{g['source']}` sha256 `{g['sha256']}`")
    lines.append(f"- sizes: .tflite {size_tfl}; .safetensors {os.path.getsize(prefix + '.safetensors'):,} B; "
                 f".json {os.path.getsize(prefix + '.json'):,} B")
    lines.append(f"- {len(g['tensors'])} tensors ({len(st)} constant), {len(g['operators'])} operators"
                 + (f" after folding {len(g['folded'])} DENSIFY (sparse fp16 weights, stored dense)" if g.get("folded") else ""))
    dt = collections.Counter(str(a.dtype) for a in st.values())
    lines.append(f"- constant dtypes: {dict(dt)}")
    for kind in ("inputs", "outputs"):
        lines.append(f"- {kind}: " + "; ".join(f"{i} `{T[i]['name']}` {tuple(T[i]['shape'])} {T[i]['dtype']}" for i in g[kind]))
    lines += ["", "| op | count |", "| --- | --- |"]
    lines += [f"| {op} | {n} |" for op, n in sorted(counts.items())]
    if g.get("folded"):
        lines.append(f"| (DENSIFY, folded) | {len(g['folded'])} |")
    lines.append("")
    for op in sorted(combos):
        lines.append(f"- **{op}**")
        for key, n in sorted(combos[op].items(), key=lambda kv: -kv[1]):
            lines.append(f"  - {n} × {key}")
    lines.append("")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("prefixes", nargs="+", help="converted OUT_PREFIX paths (without .json/.safetensors)")
    ap.add_argument("--tflite-dir", default=None, help="folder holding the source .tflite files (for their sizes)")
    ap.add_argument("--md", default=None, help="markdown file whose inventory section to replace (else print)")
    args = ap.parse_args()
    body = "\n".join(summarise(p, args.tflite_dir) for p in args.prefixes)
    if args.md:
        replace_section(args.md, BEGIN, END, body)
        print(f"updated {args.md}")
    else:
        print(body)


if __name__ == "__main__":
    main()
