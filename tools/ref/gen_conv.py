"""Golden fixtures for the convolution family (Graph::convolution, conv_transpose,
max_pool, avg_pool, global_avg_pool, squeeze_excitation, upsample_bilinear, batch_norm)
against torch.nn.functional at odd sizes: strides, per-axis padding, dilation, groups
(depthwise included), output padding, tail channel blocks, ReLU fused.

Writes tests/fixtures/conv.safetensors: `<case>.<input>` and `<case>.out`, with each case's
op and parameters as JSON metadata under its name.

Run: python tools/ref/gen_conv.py
"""
import json
import os

import torch
import torch.nn.functional as F
from safetensors.torch import save_file

g = torch.Generator().manual_seed(23)


def randn(*shape, scale=1.0):
    return torch.randn(*shape, generator=g) * scale


tensors, meta = {}, {}


def case(name, op, params, inputs, out):
    for k, v in inputs.items():
        tensors[f"{name}.{k}"] = v.clone().contiguous()
    tensors[f"{name}.out"] = out.contiguous()
    meta[name] = json.dumps(dict(params, op=op))


def conv(name, x_shape, w_shape, stride=1, padding=0, dilation=1, groups=1, bias=True, relu=False, dims=2):
    x = randn(*x_shape)
    w = randn(*w_shape, scale=(w_shape[1] * torch.tensor(w_shape[2:]).prod().item()) ** -0.5)
    b = randn(w_shape[0], scale=0.1) if bias else None
    f = F.conv2d if dims == 2 else F.conv3d
    y = f(x, w, b, stride=stride, padding=padding, dilation=dilation, groups=groups)
    if relu:
        y = F.relu(y)
    ins = {"x": x, "weight": w}
    if bias:
        ins["bias"] = b
    case(name, "conv", dict(stride=stride, padding=padding, dilation=dilation, groups=groups, relu=relu), ins, y)


def conv_t(name, x_shape, w_shape, stride, padding, output_padding=0, groups=1, dims=2):
    x = randn(*x_shape)
    w = randn(*w_shape, scale=(w_shape[0] / groups) ** -0.5 * 0.5)
    b = randn(w_shape[1] * groups, scale=0.1)
    f = F.conv_transpose2d if dims == 2 else F.conv_transpose3d
    y = f(x, w, b, stride=stride, padding=padding, output_padding=output_padding, groups=groups)
    case(name, "conv_transpose", dict(stride=stride, padding=padding, output_padding=output_padding, groups=groups),
         {"x": x, "weight": w, "bias": b}, y)


with torch.no_grad():
    conv("conv2d_basic", (2, 5, 13, 11), (7, 5, 3, 3), padding=1)
    conv("conv2d_stride_dilation_groups", (1, 6, 17, 15), (8, 3, 3, 3), stride=[2, 1], padding=[2, 1],
         dilation=[2, 1], groups=2)
    conv("conv2d_depthwise_relu", (2, 8, 12, 12), (8, 1, 3, 3), stride=2, padding=1, groups=8, relu=True)
    conv("conv2d_1x1_tail_block", (1, 20, 9, 7), (33, 20, 1, 1), bias=False)
    conv("conv2d_stem", (1, 3, 64, 48), (16, 3, 7, 7), stride=2, padding=3, bias=False)
    conv_t("conv_transpose2d_k4s2p1", (2, 6, 7, 9), (6, 4, 4, 4), stride=2, padding=1)
    conv_t("conv_transpose2d_groups_output_padding", (1, 4, 5, 6), (4, 3, 3, 3), stride=2, padding=1,
           output_padding=1, groups=2)
    conv("conv3d_basic_relu", (2, 4, 9, 10, 11), (6, 4, 3, 3, 3), padding=1, relu=True, dims=3)
    conv("conv3d_strided", (1, 3, 8, 9, 7), (5, 3, 3, 2, 3), stride=[2, 1, 2], padding=[1, 0, 1], dims=3)
    conv("conv3d_1x1", (1, 16, 6, 6, 6), (18, 16, 1, 1, 1), dims=3)
    conv_t("conv_transpose3d_k4s2p1", (1, 8, 5, 6, 7), (8, 6, 4, 4, 4), stride=2, padding=1, dims=3)
    conv_t("conv_transpose3d_k16s8p4", (1, 3, 2, 3, 2), (3, 3, 16, 16, 16), stride=8, padding=4, dims=3)
    conv_t("conv_transpose3d_k8s4p2", (1, 4, 3, 3, 4), (4, 4, 8, 8, 8), stride=4, padding=2, dims=3)

    # TensorFlow's SAME padding: the odd row and column after (padding_end), the reference pads
    # explicitly first.
    def conv_same(name, x_shape, w_shape, stride, groups=1):
        x = randn(*x_shape)
        w = randn(*w_shape, scale=(w_shape[1] * w_shape[2] * w_shape[3]) ** -0.5)
        b = randn(w_shape[0], scale=0.1)
        pads = []
        for size, k in zip(x_shape[2:], w_shape[2:]):
            out = -(-size // stride)
            total = max((out - 1) * stride + k - size, 0)
            pads.append((total // 2, total - total // 2))
        y = F.conv2d(F.pad(x, (pads[1][0], pads[1][1], pads[0][0], pads[0][1])), w, b, stride=stride, groups=groups)
        before = [p[0] for p in pads]
        end = [p[1] - p[0] for p in pads]
        case(name, "conv", dict(stride=stride, padding=before, padding_end=end, groups=groups, relu=False),
             {"x": x, "weight": w, "bias": b}, y)

    conv_same("conv2d_same_stride2", (1, 3, 16, 15), (8, 3, 3, 3), stride=2)
    conv_same("conv2d_same_depthwise_k5s2", (1, 12, 16, 16), (12, 1, 5, 5), stride=2, groups=12)
    conv_same("conv2d_same_depthwise_k5s1", (1, 40, 9, 8), (40, 1, 5, 5), stride=1, groups=40)
    x = randn(1, 5, 15, 16)
    case("max_pool2d_same", "max_pool_padded", dict(kernel=[2, 2], stride=[2, 2], before=[0, 0], after=[1, 0]),
         {"x": x}, F.max_pool2d(F.pad(x, (0, 0, 0, 1), value=float("-inf")), 2, 2))

    x = randn(2, 3, 13, 11)
    case("max_pool2d", "max_pool", dict(kernel=[3, 3], stride=[2, 2], padding=[1, 1]), {"x": x},
         F.max_pool2d(x, 3, 2, 1))
    case("avg_pool2d", "avg_pool", dict(kernel=[3, 3], stride=[2, 2], padding=[1, 1]), {"x": x},
         F.avg_pool2d(x, 3, 2, 1))
    x = randn(2, 3, 8, 9, 10)
    case("max_pool3d", "max_pool", dict(kernel=[2, 2, 2], stride=[2, 2, 2], padding=[0, 0, 0]), {"x": x},
         F.max_pool3d(x, 2))
    x = randn(2, 5, 7, 9)
    case("adaptive_avg_pool2d", "global_avg_pool", {}, {"x": x}, F.adaptive_avg_pool2d(x, 1).flatten(1))
    x = randn(2, 7, 5, 6, 4)
    case("global_avg_pool3d", "global_avg_pool", {}, {"x": x}, x.mean((2, 3, 4)))
    x = randn(2, 12, 5, 6, 7)
    w1, b1, w2, b2 = randn(3, 12, scale=0.3), randn(3, scale=0.1), randn(12, 3, scale=0.5), randn(12, scale=0.1)
    gate = torch.sigmoid(F.linear(F.relu(F.linear(x.mean((2, 3, 4)), w1, b1)), w2, b2))
    case("squeeze_excitation3d", "squeeze_excitation", {},
         {"x": x, "fc1_weight": w1, "fc1_bias": b1, "fc2_weight": w2, "fc2_bias": b2}, x * gate[:, :, None, None, None])
    x = randn(2, 3, 5, 7)
    for size, ac in [([11, 16], True), ([10, 14], False), ([4, 5], False), ([9, 13], True)]:
        case(f"upsample_{size[0]}x{size[1]}_{'aligned' if ac else 'centres'}", "upsample_bilinear",
             dict(size=size, align_corners=ac), {"x": x}, F.interpolate(x, size=size, mode="bilinear", align_corners=ac))
    x = randn(2, 6, 5, 7)
    mean, var, w, b = randn(6, scale=0.5), torch.rand(6, generator=g) + 0.5, randn(6), randn(6)
    case("batch_norm", "batch_norm", dict(eps=1e-5), {"x": x, "mean": mean, "var": var, "weight": w, "bias": b},
         F.batch_norm(x, mean, var, w, b, training=False, eps=1e-5))

path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "conv.safetensors")
save_file(tensors, path, metadata=meta)
print(len(meta), "cases,", os.path.getsize(path) / 1e6, "MB")
