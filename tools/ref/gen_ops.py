"""Golden fixtures for every engine op, computed with PyTorch on seeded random inputs.

Writes tests/fixtures/ops.safetensors. Each case `name` stores its tensors as `name.<tensor>`
(inputs `in0`, `in1`, ... and expected output `out`) and its parameters as JSON in the file
metadata under `name` (always with an "op" field). tests/ops_golden.rs replays every case.

Run: python tools/ref/gen_ops.py   (needs torch and safetensors; CI does not run it)
"""
import json
import math
import os

import torch
import torch.nn.functional as F
from safetensors.torch import save_file

torch.manual_seed(20261213)
tensors = {}
meta = {}


def case(name, op, inputs, out, **params):
    assert name not in meta, name
    for i, t in enumerate(inputs):
        tensors[f"{name}.in{i}"] = t.contiguous().clone()
    tensors[f"{name}.out"] = out.contiguous().clone()
    meta[name] = json.dumps({"op": op, **params})


def r(*shape):
    return torch.randn(*shape, dtype=torch.float32)


# linear: odd sizes, leading batch dims, with and without bias, fused activations.
x, w, b = r(2, 5, 37), r(19, 37), r(19)
case("linear_odd", "linear", [x, w, b], F.linear(x, w, b), bias=True, act="none")
x, w = r(3, 129), r(65, 129)
case("linear_nobias", "linear", [x, w], F.linear(x, w), bias=False, act="none")
x, w, b = r(2, 7, 64), r(96, 64), r(96)
case("linear_gelu", "linear", [x, w, b], F.gelu(F.linear(x, w, b)), bias=True, act="gelu")
x, w, b = r(150, 200), r(300, 200), r(300)
case("linear_large", "linear", [x, w, b], F.linear(x, w, b), bias=True, act="none")

# batched matmul with broadcasting.
a, b = r(3, 33, 17), r(3, 17, 29)
case("matmul_batched", "matmul", [a, b], a @ b)
a, b = r(2, 3, 9, 13), r(13, 11)
case("matmul_broadcast_rhs", "matmul", [a, b], a @ b)
a, b = r(4, 1, 6, 5), r(3, 5, 7)
case("matmul_broadcast_both", "matmul", [a, b], a @ b)
a, b = r(70, 130), r(130, 45)
case("matmul_2d", "matmul", [a, b], a @ b)

# elementwise binary with broadcasting.
for opname, fn in [("add", torch.add), ("sub", torch.sub), ("mul", torch.mul), ("div", torch.div)]:
    a, b = r(2, 3, 5, 7), r(3, 1, 7)
    if opname == "div":
        b = b.sign() * (b.abs() + 0.5)
    case(f"{opname}_broadcast", opname, [a, b], fn(a, b))
a, b = r(1000), r(1000)
case("add_same", "add", [a, b], a + b)
a, b = r(4, 1), r(1, 6)
case("mul_outer", "mul", [a, b], a * b)

# unary activations on a range wide enough to cover saturation (odd size: 1000 elements).
x = torch.linspace(-12, 12, 1000) + 0.01 * r(1000)
case("relu", "relu", [x], F.relu(x))
case("gelu", "gelu", [x], F.gelu(x))
case("gelu_tanh", "gelu_tanh", [x], F.gelu(x, approximate="tanh"))
case("silu", "silu", [x], F.silu(x))
case("leaky_relu", "leaky_relu", [x], F.leaky_relu(x, 0.01), slope=0.01)
case("leaky_relu_02", "leaky_relu", [x], F.leaky_relu(x, 0.2), slope=0.2)
case("sigmoid", "sigmoid", [x], torch.sigmoid(x))
case("tanh", "tanh", [x], torch.tanh(x))
xs = r(3, 5, 7) * 3
case("gelu_small", "gelu", [xs], F.gelu(xs))

# softmax: odd widths, large logits (stability), long rows.
x = r(5, 7, 13) * 4
case("softmax_odd", "softmax", [x], F.softmax(x, dim=-1))
x = r(3, 300) * 50 + 1000
case("softmax_large_logits", "softmax", [x], F.softmax(x, dim=-1))
x = r(2, 1)
case("softmax_len1", "softmax", [x], F.softmax(x, dim=-1))
x = r(700, 45) * 3
case("softmax_many_rows", "softmax", [x], F.softmax(x, dim=-1))

# layer norm.
x, w, b = r(2, 7, 37) * 3 + 1, r(37), r(37)
case("layer_norm_odd", "layer_norm", [x, w, b], F.layer_norm(x, (37,), w, b, 1e-5), eps=1e-5)
x, w, b = r(5, 768) + 10, r(768), r(768)
case("layer_norm_768", "layer_norm", [x, w, b], F.layer_norm(x, (768,), w, b, 1e-6), eps=1e-6)

# data movement.
x = r(2, 3, 4, 5)
case("permute_4d", "permute", [x], x.permute(2, 0, 3, 1), dims=[2, 0, 3, 1])
x = r(2, 5, 3, 4, 6)
case("permute_5d", "permute", [x], x.permute(2, 0, 3, 1, 4), dims=[2, 0, 3, 1, 4])
x = r(3, 7, 5)
case("transpose", "transpose", [x], x.transpose(0, 2), dims=[0, 2])
x = r(4, 6, 10)
case("reshape", "reshape", [x], x.reshape(24, 2, 5), shape=[24, -1, 5])
a, b, c = r(2, 3, 5), r(2, 4, 5), r(2, 1, 5)
case("concat_dim1", "concat", [a, b, c], torch.cat([a, b, c], dim=1), dim=1)
a, b = r(2, 3, 5), r(2, 3, 2)
case("concat_last", "concat", [a, b], torch.cat([a, b], dim=-1), dim=-1)
a, b = r(1, 3, 5), r(2, 3, 5)
case("concat_first", "concat", [a, b], torch.cat([a, b], dim=0), dim=0)
x = r(3, 10, 4)
case("narrow_mid", "narrow", [x], x.narrow(1, 2, 5), dim=1, start=2, length=5)
x = r(6, 4)
case("narrow_first", "narrow", [x], x.narrow(0, 1, 3), dim=0, start=1, length=3)
x = r(5, 7, 3)
idx = torch.tensor([4, 0, 2, 2, 6], dtype=torch.int32)
case("index_select_mid", "index_select", [x, idx], x.index_select(1, idx.long()), dim=1)
x = r(9, 4)
idx = torch.tensor([8, 1, 1], dtype=torch.int32)
case("index_select_rows", "index_select", [x, idx], x.index_select(0, idx.long()), dim=0)

# reductions.
x = r(3, 17, 5)
case("mean_mid", "mean", [x], x.mean(dim=1), dim=1, keepdim=False)
case("mean_last_keep", "mean", [x], x.mean(dim=-1, keepdim=True), dim=-1, keepdim=True)
case("max_mid", "max", [x], x.max(dim=1).values, dim=1, keepdim=False)
case("max_first", "max", [x], x.max(dim=0).values, dim=0, keepdim=False)
case("argmax_mid", "argmax", [x], x.argmax(dim=1).to(torch.int32), dim=1, keepdim=False)
xt = torch.tensor([[1.0, 3.0, 3.0, 2.0], [5.0, 5.0, 0.0, 5.0]])
case("argmax_ties", "argmax", [xt], xt.argmax(dim=1).to(torch.int32), dim=1, keepdim=False)

# attention.
def sdpa_case(name, b, h, nq, nk, d, dv, mask=None):
    q, k, v = r(b, h, nq, d), r(b, h, nk, d), r(b, h, nk, dv)
    inputs = [q, k, v] + ([mask] if mask is not None else [])
    out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
    case(name, "sdpa", inputs, out, masked=mask is not None)

sdpa_case("sdpa_self", 2, 3, 17, 17, 16, 16)
sdpa_case("sdpa_cross", 1, 8, 19, 7, 24, 20)
sdpa_case("sdpa_nk1", 2, 8, 12, 1, 32, 32)
sdpa_case("sdpa_vit", 1, 2, 192, 192, 64, 64)
sdpa_case("sdpa_long_keys", 1, 2, 33, 1031, 40, 37)
sdpa_case("sdpa_head_dim_160", 1, 2, 70, 50, 160, 160)
mask = torch.zeros(13, 9)
mask[:, 5:] = float("-inf")
mask[3, :] = -1.5
sdpa_case("sdpa_masked", 2, 2, 13, 9, 8, 8, mask=mask)
mask_many = torch.where(r(70, 33) > 1.0, torch.tensor(float("-inf")), r(70, 33))
mask_many[:, 0] = 0.0
sdpa_case("sdpa_masked_many_rows", 2, 4, 70, 33, 16, 16, mask=mask_many)
mask4 = r(2, 1, 5, 6)
sdpa_case("sdpa_mask_broadcast", 2, 3, 5, 6, 8, 8, mask=mask4)

# nn.MultiheadAttention (batch_first), packed in_proj and separate kdim/vdim projections.
def mha_case(name, e, heads, kdim, vdim, nq, nk, bsz):
    m = torch.nn.MultiheadAttention(e, heads, batch_first=True, kdim=kdim, vdim=vdim)
    with torch.no_grad():
        for p in m.parameters():
            p.normal_(0, 0.2)
    q, k, v = r(bsz, nq, e), r(bsz, nk, kdim), r(bsz, nk, vdim)
    with torch.no_grad():
        out = m(q, k, v, need_weights=False)[0]
    sd = m.state_dict()
    keys = sorted(sd.keys())
    inputs = [q, k, v] + [sd[k_] for k_ in keys]
    case(name, "mha", inputs, out, embed_dim=e, heads=heads, kdim=kdim, vdim=vdim, weights=keys)

mha_case("mha_self", 32, 4, 32, 32, 9, 9, 2)
mha_case("mha_kdim", 64, 8, 24, 40, 11, 1, 2)
mha_case("mha_cross", 48, 8, 48, 48, 10, 16, 1)

# timm-style fused qkv attention block.
from timm.models.vision_transformer import Attention  # noqa: E402

att = Attention(48, num_heads=6, qkv_bias=True)
with torch.no_grad():
    for p in att.parameters():
        p.normal_(0, 0.2)
x = r(2, 11, 48)
with torch.no_grad():
    out = att(x)
sd = att.state_dict()
keys = sorted(sd.keys())
case("timm_attention", "timm_attention", [x] + [sd[k_] for k_ in keys], out, dim=48, heads=6, weights=keys)

# conv2d patch embedding (kernel = stride) and a padded one (ViTPose uses padding 2).
x, w, b = r(2, 3, 32, 48), r(24, 3, 16, 16), r(24)
case("conv2d_patch", "conv2d", [x, w, b], F.conv2d(x, w, b, stride=16), stride=[16, 16], padding=[0, 0])
x, w, b = r(1, 3, 20, 12), r(8, 3, 4, 4), r(8)
case("conv2d_patch_pad", "conv2d", [x, w, b], F.conv2d(x, w, b, stride=4, padding=2), stride=[4, 4], padding=[2, 2])

# The remaining public variants (appended last so the cases above keep their random draws):
# broadcasting maximum, minimum and pow; every unary activation code; sum and min.
a, b = r(2, 3, 5, 7), r(3, 1, 7)
case("maximum_broadcast", "maximum", [a, b], torch.maximum(a, b))
case("minimum_broadcast", "minimum", [a, b], torch.minimum(a, b))
base, ex = r(2, 3, 5, 7).abs() + 0.1, r(3, 1, 7)
case("pow_broadcast", "pow", [base, ex], torch.pow(base, ex))
x = torch.linspace(-12, 12, 1001) + 0.01 * r(1001)
pos = x.abs() + 0.05
case("exp", "unary", [x], torch.exp(x), act="exp")
case("neg", "unary", [x], -x, act="neg")
case("abs", "unary", [x], x.abs(), act="abs")
case("sqrt", "unary", [pos], pos.sqrt(), act="sqrt")
case("rsqrt", "unary", [pos], pos.rsqrt(), act="rsqrt")
case("scale", "unary", [x], x * -0.37, act="scale", c=-0.37)
case("add_scalar", "unary", [x], x + 2.5, act="add_scalar", c=2.5)
x = r(3, 17, 5)
case("sum_mid", "sum", [x], x.sum(dim=1), dim=1, keepdim=False)
case("sum_last_keep", "sum", [x], x.sum(dim=-1, keepdim=True), dim=-1, keepdim=True)
case("min_mid", "min", [x], x.min(dim=1).values, dim=1, keepdim=False)

# Layout policy the engine owns (appended last, same reason): constants written on the device,
# padding (of a plain input, of a concat, of a reshaped concat), weights cut and padded at build
# time (`as_weights` lists the inputs the test passes as graph weights), and linears whose K is
# not a multiple of 4, which the engine pads for the vector kernels.
x = r(2, 3, 5)
case("full_add", "full_add", [x], x + torch.full((3, 5), -1.25), shape=[3, 5], value=-1.25)
x = r(2, 6, 5)
case("pad_mid", "pad", [x], F.pad(x, (0, 0, 1, 2), value=0.5), dim=1, before=1, after=2, value=0.5)
a, b = r(2, 9, 3), r(2, 9, 4)
case("pad_concat", "pad_concat", [a, b], F.pad(torch.cat([a, b], -1), (0, 1)), dim=-1, before=0, after=1, value=0.0)
a, b = r(2, 9, 3), r(2, 9, 6)
cat = torch.cat([a, b], -1).reshape(2, 1, 9, 9)
case("pad_reshaped_concat", "pad_reshaped_concat", [a, b], F.pad(cat, (2, 3)), before=2, after=3, value=0.0)
x, w = r(3, 7), r(3, 9)
case("narrow_weight", "narrow_add", [x, w], x + w[:, 2:9], dim=1, start=2, length=7, as_weights=[1])
x, w, b = r(2, 5, 7), r(19, 7), r(19)
case("linear_k7_weight", "linear", [x, w, b], F.linear(x, w, b), bias=True, act="none", as_weights=[1, 2])
a, c, w, b = r(3, 11, 10), r(3, 11, 207), r(33, 217), r(33)
case("linear_k217_concat", "concat_linear", [a, c, w, b], F.relu(F.linear(torch.cat([a, c], -1), w, b)), as_weights=[2, 3])

# TFLite's fused activations (appended last): RELU6 and a capped ReLU, NaN kept.
x = torch.cat([torch.linspace(-10, 10, 999), torch.tensor([float("nan"), 6.0, 0.0])])
case("relu6", "unary", [x], F.relu6(x), act="clamped_relu", c=6.0)
case("clamped_relu_1", "unary", [x], F.hardtanh(x, 0.0, 1.0), act="clamped_relu", c=1.0)

out_dir = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures")
os.makedirs(out_dir, exist_ok=True)
path = os.path.join(out_dir, "ops.safetensors")
save_file(tensors, path, metadata=meta)
print(f"wrote {len(meta)} cases to {os.path.normpath(path)} ({os.path.getsize(path) / 1e6:.2f} MB)")
