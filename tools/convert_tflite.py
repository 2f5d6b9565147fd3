"""Convert a float TFLite model into posefuse's `posefuse.tflite/1` pair: OUT.safetensors + OUT.json.

    python tools/convert_tflite.py target/blazepose/pose_landmark_lite.tflite assets/blazepose/pose_landmark_lite

Why: the Rust engine (posefuse) imports TFLite graphs without linking TensorFlow or parsing
flatbuffers: this tool flattens subgraph 0 of a .tflite file into a JSON graph description and
a safetensors file with the constant tensors, byte for byte as TFLite stores them.

OUT.safetensors: every constant tensor (a tensor whose buffer holds data) under `tensors.{i}`,
i = its index in subgraph 0, in TFLite's layout (e.g. CONV_2D filters OHWI, DEPTHWISE_CONV_2D
filters 1HWC) and dtype: float32 -> F32, float16 -> F16, int32 -> I32, int64 -> I32 when every
value fits (else refused). Metadata {"format": "posefuse.tflite/1", "source", "sha256"}.

OUT.json:
  {"format": "posefuse.tflite/1", "source": file name, "sha256": of the .tflite,
   "inputs": [tensor indices], "outputs": [tensor indices],
   "tensors": [{"index", "name", "shape", "dtype" (TFLite TensorType, lower case), "constant"}],
   "operators": [{"index", "op" (BuiltinOperator name), "inputs" (-1 = omitted optional
                  input), "outputs", "options" {schema field names in snake_case; enums as
                  their names}}],
   "folded": [...]}   (only when a DENSIFY was folded, see below)
Custom operators get "op": "CUSTOM" and "custom_code" (plus "custom_options" as base64 when
the operator carries any).

Sparse constants: a TFLite sparse tensor (SparsityParameters: DENSE / SPARSE_CSR dimensions,
optional block map) is only legal as the input of a DENSIFY operator. The converter decodes
it here (the same traversal as TFLite's FormatConverter::SparseToDense), stores the dense
values under the sparse tensor's own index (its `shape` is already the dense shape), drops the
DENSIFY operator and points its consumers at that constant instead. Each fold is listed in
the top-level "folded" array ({"index": operator index, "op": "DENSIFY", "input", "output"});
operator "index" values keep the .tflite numbering, so they have gaps where ops were folded.
The DENSIFY output tensor stays in "tensors" (constant false) but nothing references it.

Refused (message + exit status 1): more than one subgraph, quantized tensors (scales or
zero points; named with their index), variable tensors, dynamic shapes (shape_signature with
-1), sparse tensors not consumed only by DENSIFY, constants of any other dtype, constants stored
outside the flatbuffer that do not fit the file, builtin options of a type this tool does not
know (see OPTIONS), BuiltinOptions2, operator intermediates, and options that only make sense
for quantized models set away from their defaults.

Needs numpy, safetensors and the PyPI `tflite` flatbuffer bindings (no TensorFlow).
"""
import argparse
import base64
import hashlib
import json
import os
import sys

import numpy as np

try:
    import tflite
    from tflite.ActivationFunctionType import ActivationFunctionType
    from tflite.BuiltinOperator import BuiltinOperator
    from tflite.BuiltinOptions import BuiltinOptions
    from tflite.CustomOptionsFormat import CustomOptionsFormat
    from tflite.DimensionType import DimensionType
    from tflite.FullyConnectedOptionsWeightsFormat import FullyConnectedOptionsWeightsFormat
    from tflite.Padding import Padding
    from tflite.SparseIndexVector import SparseIndexVector
    from tflite.TensorType import TensorType
except ImportError:  # pragma: no cover
    sys.exit("convert_tflite: needs the PyPI `tflite` package (pip install tflite)")
from safetensors.numpy import save_file

FORMAT = "posefuse.tflite/1"


class Refused(Exception):
    """The model lies outside what posefuse.tflite/1 describes."""


def enum_names(cls):
    return {v: k for k, v in vars(cls).items() if not k.startswith("_") and isinstance(v, int)}


OP_NAMES = enum_names(BuiltinOperator)
OPTION_TYPE_NAMES = enum_names(BuiltinOptions)
DTYPE_NAMES = {v: k.lower() for v, k in enum_names(TensorType).items()}
PADDING = enum_names(Padding)
ACTIVATION = enum_names(ActivationFunctionType)
FC_WEIGHTS = enum_names(FullyConnectedOptionsWeightsFormat)
DIM_DENSE, DIM_SPARSE = DimensionType.DENSE, DimensionType.SPARSE_CSR

# Constant dtypes: TFLite type -> (numpy dtype of the little-endian bytes)
CONST_DTYPES = {TensorType.FLOAT32: "<f4", TensorType.FLOAT16: "<f2", TensorType.INT32: "<i4", TensorType.INT64: "<i8"}


def _enum(table, what):
    def conv(v):
        if v not in table:
            raise Refused(f"unknown {what} value {v}")
        return table[v]
    return conv


def _vec(name):
    """A vector field: omitted when absent ("if present"), else a list of ints."""
    def get(o):
        if getattr(o, name + "IsNone")():
            return None
        return [int(x) for x in getattr(o, name + "AsNumpy")()]
    return get


pad, act = _enum(PADDING, "Padding"), _enum(ACTIVATION, "ActivationFunctionType")
# Option table type -> [(json field, getter name or callable, converter)].
# `None` as converter: the field must keep its default (second item of the tuple is the getter,
# third the allowed default) -- used for quantisation-only fields.
OPTIONS = {
    "Conv2DOptions": [("padding", "Padding", pad), ("stride_w", "StrideW", int), ("stride_h", "StrideH", int),
                      ("dilation_w_factor", "DilationWFactor", int), ("dilation_h_factor", "DilationHFactor", int),
                      ("fused_activation_function", "FusedActivationFunction", act),
                      ("!quantized_bias_type", "QuantizedBiasType", 0)],
    "DepthwiseConv2DOptions": [("padding", "Padding", pad), ("stride_w", "StrideW", int), ("stride_h", "StrideH", int),
                               ("depth_multiplier", "DepthMultiplier", int),
                               ("dilation_w_factor", "DilationWFactor", int), ("dilation_h_factor", "DilationHFactor", int),
                               ("fused_activation_function", "FusedActivationFunction", act)],
    "Pool2DOptions": [("padding", "Padding", pad), ("stride_w", "StrideW", int), ("stride_h", "StrideH", int),
                      ("filter_width", "FilterWidth", int), ("filter_height", "FilterHeight", int),
                      ("fused_activation_function", "FusedActivationFunction", act)],
    "ResizeBilinearOptions": [("align_corners", "AlignCorners", bool), ("half_pixel_centers", "HalfPixelCenters", bool)],
    "ResizeNearestNeighborOptions": [("align_corners", "AlignCorners", bool), ("half_pixel_centers", "HalfPixelCenters", bool)],
    "ConcatenationOptions": [("axis", "Axis", int), ("fused_activation_function", "FusedActivationFunction", act)],
    "AddOptions": [("fused_activation_function", "FusedActivationFunction", act)],
    "SubOptions": [("fused_activation_function", "FusedActivationFunction", act)],
    "MulOptions": [("fused_activation_function", "FusedActivationFunction", act)],
    "DivOptions": [("fused_activation_function", "FusedActivationFunction", act)],
    "ReshapeOptions": [("new_shape", _vec("NewShape"), lambda v: v)],
    "DepthToSpaceOptions": [("block_size", "BlockSize", int)],
    "SpaceToDepthOptions": [("block_size", "BlockSize", int)],
    "SoftmaxOptions": [("beta", "Beta", float)],
    "ReducerOptions": [("keep_dims", "KeepDims", bool)],
    "FullyConnectedOptions": [("fused_activation_function", "FusedActivationFunction", act),
                              ("weights_format", "WeightsFormat", _enum(FC_WEIGHTS, "weights format")),
                              ("keep_num_dims", "KeepNumDims", bool),
                              ("!asymmetric_quantize_inputs", "AsymmetricQuantizeInputs", False),
                              ("!quantized_bias_type", "QuantizedBiasType", 0)],
    "PadOptions": [],
    "PadV2Options": [],
    "DequantizeOptions": [],
    "LogisticOptions": [],
}


def decode_options(op, type_name):
    if type_name == "NONE":
        return {}
    if type_name not in OPTIONS:
        raise Refused(f"builtin options {type_name} are not supported by {FORMAT} (known: {sorted(OPTIONS)})")
    cls = getattr(tflite, type_name)
    cls = getattr(cls, type_name, cls)  # the package exports the class; older ones the module
    table = op.BuiltinOptions()
    o = cls()
    o.Init(table.Bytes, table.Pos)
    out = {}
    for field, getter, conv in OPTIONS[type_name]:
        v = getter(o) if callable(getter) else getattr(o, getter)()
        if field.startswith("!"):
            if v != conv:
                raise Refused(f"{type_name}.{field[1:]} = {v} (a quantisation setting) is not supported")
            continue
        if v is None:
            continue
        out[field] = conv(v)
    return out


def index_vector(dm, which):
    """DimensionMetadata array_segments / array_indices (a union of int32/uint16/uint8 vectors)."""
    kind = getattr(dm, f"Array{which}Type")()
    table = getattr(dm, f"Array{which}")()
    cls = {SparseIndexVector.Int32Vector: tflite.Int32Vector, SparseIndexVector.Uint16Vector: tflite.Uint16Vector,
           SparseIndexVector.Uint8Vector: tflite.Uint8Vector}.get(kind)
    if cls is None or table is None:
        raise Refused(f"sparse dimension without array_{which.lower()}")
    v = cls()
    v.Init(table.Bytes, table.Pos)
    return np.asarray(v.ValuesAsNumpy(), dtype=np.int64).reshape(-1) if v.ValuesLength() else np.zeros(0, np.int64)


def densify(values, shape, sp):
    """TFLite sparse storage -> dense array of `shape` (FormatConverter::SparseToDense, vectorised).

    Levels follow traversal_order (original dims, then block dims); a DENSE level has
    dense_size entries, a SPARSE_CSR level lists per parent position the child indices
    array_indices[array_segments[p]:array_segments[p+1]]. Leaves come in storage order."""
    rank = len(shape)
    order = [int(x) for x in sp.TraversalOrderAsNumpy()] if sp.TraversalOrderLength() else list(range(rank))
    block_map = [int(x) for x in sp.BlockMapAsNumpy()] if sp.BlockMapLength() else []
    if sp.DimMetadataLength() != len(order):
        raise Refused("sparsity: dim_metadata and traversal_order differ in length")
    pos = np.zeros(1, np.int64)          # parent position per partial path
    idx = np.zeros((1, 0), np.int64)      # per-level index per partial path
    block_size = {}
    for level in range(len(order)):
        dm = sp.DimMetadata(level)
        if dm.Format() == DIM_DENSE:
            n = int(dm.DenseSize())
            pos = (pos[:, None] * n + np.arange(n)[None, :]).reshape(-1)
            idx = np.concatenate([np.repeat(idx, n, axis=0), np.tile(np.arange(n), len(idx))[:, None]], axis=1)
            if order[level] >= rank:
                block_size[order[level] - rank] = n
        elif dm.Format() == DIM_SPARSE:
            seg, ind = index_vector(dm, "Segments"), index_vector(dm, "Indices")
            if pos.size and pos.max() + 1 >= seg.size:
                raise Refused("sparsity: array_segments too short")
            start, end = seg[pos], seg[pos + 1]
            counts = end - start
            child = np.repeat(start - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts) + np.arange(counts.sum())
            idx = np.concatenate([np.repeat(idx, counts, axis=0), ind[child][:, None]], axis=1)
            pos = child
            if order[level] >= rank:
                raise Refused("sparsity: a sparse block dimension is not supported")
        else:
            raise Refused(f"sparsity: unknown dimension format {dm.Format()}")
    if len(pos) != values.size:
        raise Refused(f"sparsity: {values.size} stored values but the index arrays address {len(pos)}")
    orig = np.zeros((len(pos), rank), np.int64)
    for level, dim in enumerate(order[:rank]):
        orig[:, dim] = idx[:, level]
    for level in range(rank, len(order)):
        b = order[level] - rank
        dim = block_map[b]
        orig[:, dim] = orig[:, dim] * block_size[b] + idx[:, level]
    dense = np.zeros(int(np.prod(shape)), values.dtype)
    dense[np.ravel_multi_index(orig.T, shape)] = values
    return dense.reshape(shape)


def convert(path):
    """Returns (graph dict, {safetensors key: array}, metadata)."""
    raw = open(path, "rb").read()
    if raw[4:8] != b"TFL3":
        raise Refused(f"{path} is not a TFLite flatbuffer (no TFL3 identifier)")
    sha = hashlib.sha256(raw).hexdigest()
    model = tflite.Model.GetRootAsModel(raw, 0)
    if model.SubgraphsLength() != 1:
        raise Refused(f"{model.SubgraphsLength()} subgraphs; {FORMAT} describes exactly one")
    sg = model.Subgraphs(0)

    def buffer_bytes(t):
        b = model.Buffers(t.Buffer())
        if b is None:
            return None
        if b.DataLength():
            return b.DataAsNumpy().tobytes()
        off, size = int(b.Offset()), int(b.Size())
        if off > 1 and size:  # stored after the flatbuffer (models > 2 GB)
            if off + size > len(raw):
                raise Refused(f"buffer {t.Buffer()} runs past the end of the file")
            return raw[off:off + size]
        return None

    # Operators first: which tensors feed DENSIFY (the only legal place for sparse tensors).
    ops = []
    for i in range(sg.OperatorsLength()):
        op = sg.Operators(i)
        code = model.OperatorCodes(op.OpcodeIndex())
        b = max(code.BuiltinCode(), code.DeprecatedBuiltinCode())
        name = OP_NAMES.get(b)
        if name is None:
            raise Refused(f"operator {i}: unknown builtin code {b}")
        if op.IntermediatesLength():
            raise Refused(f"operator {i} ({name}) has intermediate tensors (quantised LSTM?)")
        if op.BuiltinOptions2Type():
            raise Refused(f"operator {i} ({name}) uses BuiltinOptions2, which {FORMAT} does not describe")
        e = {"index": i, "op": name,
             "inputs": [int(x) for x in op.InputsAsNumpy()] if op.InputsLength() else [],
             "outputs": [int(x) for x in op.OutputsAsNumpy()] if op.OutputsLength() else []}
        if name == "CUSTOM":
            e["custom_code"] = code.CustomCode().decode() if code.CustomCode() else ""
            if op.CustomOptionsLength():
                e["custom_options"] = base64.b64encode(op.CustomOptionsAsNumpy().tobytes()).decode()
        try:
            e["options"] = decode_options(op, OPTION_TYPE_NAMES.get(op.BuiltinOptionsType(), str(op.BuiltinOptionsType())))
        except Refused as err:
            raise Refused(f"operator {i} ({name}): {err}") from None
        ops.append(e)

    consumers = {}
    for e in ops:
        for t in e["inputs"]:
            consumers.setdefault(t, []).append(e)

    tensors, arrays = [], {}
    for i in range(sg.TensorsLength()):
        t = sg.Tensors(i)
        tname = t.Name().decode("utf-8", "replace") if t.Name() else ""
        where = f"tensor {i} '{tname}'"
        shape = [int(x) for x in t.ShapeAsNumpy()] if t.ShapeLength() else []
        q = t.Quantization()
        if q is not None and (q.ScaleLength() or q.ZeroPointLength() or q.DetailsType()):
            raise Refused(f"{where} is quantised ({DTYPE_NAMES.get(t.Type())}, "
                          f"{q.ScaleLength()} scales); {FORMAT} holds float models only")
        if t.IsVariable():
            raise Refused(f"{where} is a variable tensor")
        if t.ShapeSignatureLength() and any(int(x) < 0 for x in t.ShapeSignatureAsNumpy()):
            raise Refused(f"{where} has a dynamic shape signature {list(t.ShapeSignatureAsNumpy())}")
        dtype = DTYPE_NAMES.get(t.Type())
        if dtype is None:
            raise Refused(f"{where} has unknown TensorType {t.Type()}")
        data = buffer_bytes(t)
        if data is not None:
            if t.Type() not in CONST_DTYPES:
                raise Refused(f"{where} is a {dtype} constant; only float32, float16, int32 and int64 are supported")
            a = np.frombuffer(data, dtype=CONST_DTYPES[t.Type()])
            if t.Sparsity() is not None:
                users = consumers.get(i, [])
                if not users or any(u["op"] != "DENSIFY" for u in users):
                    raise Refused(f"{where} is sparse but not consumed only by DENSIFY")
                a = densify(a, shape, t.Sparsity())
            else:
                if a.size != int(np.prod(shape)):
                    raise Refused(f"{where}: buffer holds {a.size} values, shape {shape} needs {int(np.prod(shape))}")
                a = a.reshape(shape)
            if t.Type() == TensorType.INT64:
                if a.size and (a.min() < -2**31 or a.max() >= 2**31):
                    raise Refused(f"{where}: int64 constant with values outside int32")
                a = a.astype("<i4")
            arrays[f"tensors.{i}"] = np.ascontiguousarray(a.astype(a.dtype.newbyteorder("=")))
        elif t.Sparsity() is not None:
            raise Refused(f"{where} is sparse without data")
        tensors.append({"index": i, "name": tname, "shape": shape, "dtype": dtype, "constant": data is not None})

    # Fold DENSIFY(sparse constant) -> the densified constant itself.
    folded, kept, rename = [], [], {}
    for e in ops:
        if e["op"] == "DENSIFY":
            src, dst = e["inputs"][0], e["outputs"][0]
            if f"tensors.{src}" not in arrays:
                raise Refused(f"operator {e['index']} (DENSIFY) has a non-constant input {src}")
            rename[dst] = src
            folded.append({"index": e["index"], "op": "DENSIFY", "input": src, "output": dst})
        else:
            kept.append(e)
    for e in kept:
        e["inputs"] = [rename.get(t, t) for t in e["inputs"]]
    graph_outputs = [int(sg.Outputs(j)) for j in range(sg.OutputsLength())]
    if any(t in rename for t in graph_outputs):
        raise Refused("a DENSIFY output is a graph output")

    graph = {
        "format": FORMAT,
        "source": os.path.basename(path),
        "sha256": sha,
        "inputs": [int(sg.Inputs(j)) for j in range(sg.InputsLength())],
        "outputs": graph_outputs,
        "tensors": tensors,
        "operators": kept,
    }
    if folded:
        graph["folded"] = folded
    meta = {"format": FORMAT, "source": os.path.basename(path), "sha256": sha}
    return graph, arrays, meta


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", help="input .tflite file")
    ap.add_argument("out_prefix", help="writes OUT_PREFIX.safetensors and OUT_PREFIX.json")
    args = ap.parse_args()
    try:
        graph, arrays, meta = convert(args.model)
    except Refused as e:
        print(f"convert_tflite: refused {args.model}: {e}", file=sys.stderr)
        sys.exit(1)
    except OSError as e:
        print(f"convert_tflite: {e}", file=sys.stderr)
        sys.exit(1)
    d = os.path.dirname(args.out_prefix)
    if d:
        os.makedirs(d, exist_ok=True)
    save_file(arrays, args.out_prefix + ".safetensors", metadata=meta)
    with open(args.out_prefix + ".json", "w") as f:
        json.dump(graph, f, indent=1)
        f.write("\n")
    counts = {}
    for e in graph["operators"]:
        counts[e["op"]] = counts.get(e["op"], 0) + 1
    print(f"{args.model}: {len(graph['tensors'])} tensors ({len(arrays)} constant), {len(graph['operators'])} operators"
          + (f" ({len(graph['folded'])} DENSIFY folded)" if "folded" in graph else ""))
    print("  ops: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    print(f"  wrote {args.out_prefix}.safetensors ({os.path.getsize(args.out_prefix + '.safetensors')} B) and {args.out_prefix}.json")


if __name__ == "__main__":
    main()
