"""Golden fixture for models::dttdnet: DTTDNet's `PoseNet` (augcog/DTTD2 model/posefusion.py,
model/pointae.py, model/model_utils.py, model/pspnet.py, model/resnet.py), rewritten here from
those definitions; the image branch is gen_densefusion.py's `PSPNet` with DTTDNet's widths
(up 512, 256, 256; final -> base_latent), its prefix `cnn.model.` (no DataParallel).

- `ptnet` (PointCloudAE): encoder conv1 3 -> 64, conv2 -> 128 (ReLU), cat with its max-pool
  (256), conv3 -> 1024 (ReLU), max-pool, fc -> 256; the decoder (fc1..3, norm) is in the
  state_dict and never affects the pose (not run here); `ptfeat` Conv1d(512 -> base_latent) on
  cat[x0, emb repeated], no activation.
- `filter_enhance` (FilterLayer): rfft(dim = points, ortho) x complex weight -> irfft(n = N,
  ortho), then the TF-style LayerNorm (eps 1e-12) of filtered + x. Only `pt_emb` is filtered.
- `fusion.layers.0`: modality fusion BaseFormer(base_latent, base_latent, 4 heads, layer_num_m)
  on cat([rgb_emb, pt_emb], sequence axis) -> rearranged `b (k n) d -> b n (k d)`; point fusion
  BaseFormer(4 base_latent, embedding_dim, 8 heads, layer_num_p) on cat[rgb, pt, cross].
  BaseFormer: Conv1d projection -> nn.TransformerEncoder (FFN 512, F.gelu, post-norm,
  batch_first) -> LayerNorm. Dropout inactive (eval).
- `posepred.conv_{r,t,c}.mlp.{0,2,4,6}`: 1024 -> 640 -> 256 -> 128 -> 4 O / 3 O / O, sigmoid
  on c; each row's own object (the original takes batch row 0's for every row).

Weights seeded (tools/ref/seeded.py). Writes tests/fixtures/dttdnet.safetensors with cases
`small.` (B = 2, crop 32 x 40, N = 63: odd, no Nyquist bin; base_latent 64, embedding_dim 128,
layer_num_m 2, layer_num_p 1, O = 3) and `released.` (the released m8p4_filter config: B = 1,
N = 1000, O = 20, base_latent 256, embedding 512, 8 + 4 layers, at a small 40 x 40 crop):
inputs `image_crop` (f16), `points`, `choose` (i32, sorted), `object` (i32); outputs
`quaternions` (B, N, 4), `translations` (B, N, 3), `confidences` (B, N), `rotation`,
`translation`, `confidence`, `index` as for DenseFusion; for `small.` also `pt_emb` (B, N, C)
before and `filtered` after the filter. And `filter.` (B = 2, N = 1000, C = 8): `input`,
`output` of a FilterLayer alone, its weights seeded under `filter.` (`filter.complex_weight`,
`filter.LayerNorm.*`). Metadata `seed`, `{case}.config` (the runner's JSON), `{case}.keys`.

Run: python tools/ref/gen_dttdnet.py
"""
import json
import os
import sys

import torch
import torch.nn.functional as F
from torch import nn

sys.path.insert(0, os.path.dirname(__file__))
from gen_densefusion import PSPNet, save  # noqa: E402
from seeded import seeded_tensor  # noqa: E402

SEED = 43
torch.set_num_threads(2)
CASES = {
    "small": dict(batch=2, crop=(32, 40), num_points=63, num_obj=3, base_latent=64, embedding_dim=128,
                  layer_num_m=2, layer_num_p=1),
    "released": dict(batch=1, crop=(40, 40), num_points=1000, num_obj=20, base_latent=256, embedding_dim=512,
                     layer_num_m=8, layer_num_p=4),
}


class ModifiedResnet(nn.Module):
    def __init__(self, out_dim):
        super().__init__()
        self.model = PSPNet(ups=(512, 256, 256), out_dim=out_dim)

    def forward(self, x):
        return self.model(x)


class PointCloudEncoder(nn.Module):
    def __init__(self, emb_dim):
        super().__init__()
        self.conv1 = nn.Conv1d(3, 64, 1)
        self.conv2 = nn.Conv1d(64, 128, 1)
        self.conv3 = nn.Conv1d(256, 1024, 1)
        self.fc = nn.Linear(1024, emb_dim)

    def forward(self, xyz):
        n = xyz.shape[2]
        x = F.relu(self.conv2(F.relu(self.conv1(xyz))))
        x0 = torch.cat((x, F.adaptive_max_pool1d(x, 1).repeat(1, 1, n)), 1)
        x = F.adaptive_max_pool1d(F.relu(self.conv3(x0)), 1).squeeze(2)
        return self.fc(x), x0


class PointCloudDecoder(nn.Module):
    """In the state_dict; its output (a reconstruction for the training loss) is unused."""

    def __init__(self, emb_dim, n_pts):
        super().__init__()
        self.fc1 = nn.Linear(emb_dim, 512)
        self.fc2 = nn.Linear(512, 1024)
        self.fc3 = nn.Linear(1024, 3 * n_pts)
        self.norm = nn.LayerNorm(3 * n_pts)


class PointCloudAE(nn.Module):
    def __init__(self, emb_dim, n_pts, latent_dim):
        super().__init__()
        self.num_points = n_pts
        self.encoder = PointCloudEncoder(emb_dim)
        self.decoder = PointCloudDecoder(emb_dim, n_pts)
        self.ptfeat = nn.Conv1d(256 + emb_dim, latent_dim, 1)

    def forward(self, in_pc):
        emb, feat = self.encoder(in_pc.permute(0, 2, 1))
        return self.ptfeat(torch.cat([feat, emb[:, :, None].repeat(1, 1, self.num_points)], 1))


class TFLayerNorm(nn.Module):
    def __init__(self, hidden, eps=1e-12):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(hidden))
        self.bias = nn.Parameter(torch.zeros(hidden))
        self.eps = eps

    def forward(self, x):
        u = x.mean(-1, keepdim=True)
        s = (x - u).pow(2).mean(-1, keepdim=True)
        return self.weight * ((x - u) / torch.sqrt(s + self.eps)) + self.bias


class FilterLayer(nn.Module):
    def __init__(self, n, hidden):
        super().__init__()
        self.complex_weight = nn.Parameter(torch.randn(1, n // 2 + 1, hidden, 2) * 0.02)
        self.LayerNorm = TFLayerNorm(hidden)

    def forward(self, x):
        """x (B, C, N) -> (B, C, N), as the original (it transposes to (B, N, C) inside)."""
        x = x.transpose(2, 1)
        y = torch.fft.rfft(x, dim=1, norm="ortho") * torch.view_as_complex(self.complex_weight)
        y = torch.fft.irfft(y, n=x.shape[1], dim=1, norm="ortho")
        return self.LayerNorm(y + x).transpose(2, 1)


class Transformer(nn.Module):
    def __init__(self, dim, heads, layers):
        super().__init__()
        self.transformer = nn.TransformerEncoder(
            nn.TransformerEncoderLayer(d_model=dim, nhead=heads, dim_feedforward=512, activation=F.gelu,
                                       batch_first=True, dropout=0.1), num_layers=layers)

    def forward(self, x):
        return self.transformer(x)


class BaseFormer(nn.Module):
    def __init__(self, feat_dim, dim, heads, layers):
        super().__init__()
        self.transformer = Transformer(dim, heads, layers)
        self.linear_projection = nn.Conv1d(feat_dim, dim, 1)
        self.norm = nn.LayerNorm(dim)

    def forward(self, feat):
        return self.norm(self.transformer(self.linear_projection(feat).transpose(2, 1)))


class FusionBlock(nn.Module):
    def __init__(self, base, embed, n1, n2):
        super().__init__()
        self.modality_fusion = BaseFormer(base, base, 4, n1)
        self.point_fusion = BaseFormer(4 * base, embed, 8, n2)

    def forward(self, rgb, pt):
        feat = self.modality_fusion(torch.cat([rgb, pt], 2))
        b, kn, d = feat.shape
        # rearrange 'b (k n) d -> b n (k d)', k = 2
        cross = feat.view(b, 2, kn // 2, d).permute(0, 2, 1, 3).reshape(b, kn // 2, 2 * d).transpose(2, 1)
        glob = self.point_fusion(torch.cat([rgb, pt, cross], 1)).transpose(2, 1)
        return cross, glob


class PoseFusion(nn.Module):
    def __init__(self, base, embed, n1, n2):
        super().__init__()
        self.layers = nn.Sequential(FusionBlock(base, embed, n1, n2))

    def forward(self, rgb, pt):
        cross, glob = self.layers[0](rgb, pt)
        return torch.cat([cross, glob], 1)


class MLPs(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.mlp = nn.Sequential(nn.Conv1d(cin, 640, 1), nn.ReLU(), nn.Conv1d(640, 256, 1), nn.ReLU(),
                                 nn.Conv1d(256, 128, 1), nn.ReLU(), nn.Conv1d(128, cout, 1))

    def forward(self, x):
        return self.mlp(x)


class PosePredictor(nn.Module):
    def __init__(self, feat_dim, num_points, num_obj):
        super().__init__()
        self.num_points, self.num_obj = num_points, num_obj
        self.conv_r = MLPs(feat_dim, num_obj * 4)
        self.conv_t = MLPs(feat_dim, num_obj * 3)
        self.conv_c = MLPs(feat_dim, num_obj)

    def forward(self, x, obj):
        bs = x.shape[0]
        out = []
        for head, k in ((self.conv_r, 4), (self.conv_t, 3), (self.conv_c, 1)):
            h = head(x)
            if k == 1:
                h = torch.sigmoid(h)
            h = h.view(bs, self.num_obj, k, self.num_points)
            out.append(torch.stack([h[b, obj[b].long()] for b in range(bs)]).transpose(2, 1))
        return out


class PoseNet(nn.Module):
    def __init__(self, num_points, num_obj, base_latent, embedding_dim, layer_num_m, layer_num_p):
        super().__init__()
        self.cnn = ModifiedResnet(base_latent)
        self.ptnet = PointCloudAE(256, num_points, base_latent)
        self.filter_enhance = FilterLayer(num_points, base_latent)
        self.fusion = PoseFusion(base_latent, embedding_dim, layer_num_m, layer_num_p)
        self.posepred = PosePredictor(base_latent * 4, num_points, num_obj)

    def forward(self, img, x, choose, obj, taps=None):
        out = self.cnn(img)
        bs, di = out.shape[:2]
        rgb = torch.gather(out.view(bs, di, -1), 2, choose.long().view(bs, 1, -1).repeat(1, di, 1))
        pt = self.ptnet(x)
        if taps is not None:
            taps["pt_emb"] = pt.transpose(2, 1)
        pt = self.filter_enhance(pt)
        if taps is not None:
            taps["filtered"] = pt.transpose(2, 1)
        return self.posepred(self.fusion(rgb, pt), obj)


def seeded(model, seed, prefix=""):
    sd = model.state_dict()
    model.load_state_dict({k: torch.from_numpy(seeded_tensor(prefix + k, v.shape, seed)) for k, v in sd.items()})
    return [[prefix + k, list(v.shape)] for k, v in sd.items()]


def run_case(name, batch, crop, num_points, num_obj, tensors, meta, **cfg):
    net = PoseNet(num_points, num_obj, **cfg).eval()
    keys = seeded(net, SEED)
    g = torch.Generator().manual_seed(num_points)
    h, w = crop
    img = torch.randn(batch, 3, h, w, generator=g).half().float()
    points = torch.randn(batch, num_points, 3, generator=g) * 0.05 + torch.tensor([0.0, 0.0, 0.7])
    choose = torch.sort(torch.randint(0, h * w, (batch, num_points), generator=g), dim=1)[0].to(torch.int32)
    obj = torch.randint(0, num_obj, (batch,), generator=g, dtype=torch.int32)
    taps = {}
    with torch.no_grad():
        pred_r, pred_t, pred_c = net(img, points, choose, obj, taps)
    pred_c = pred_c.reshape(batch, num_points)
    which = pred_c.argmax(1)
    b = torch.arange(batch)
    top = torch.sort(pred_c, dim=1, descending=True)[0]
    out = {
        "image_crop": img.half(), "points": points, "choose": choose, "object": obj,
        "quaternions": pred_r, "translations": pred_t, "confidences": pred_c,
        "rotation": pred_r[b, which] / torch.norm(pred_r[b, which], dim=1, keepdim=True),
        "translation": points[b, which] + pred_t[b, which], "confidence": pred_c[b, which],
        "index": which.to(torch.int32),
    }
    if name == "small":
        out.update(taps)
    for k, v in out.items():
        tensors[f"{name}.{k}"] = v.contiguous()
    config = dict(num_points=num_points, num_obj=num_obj, **cfg)
    meta[f"{name}.config"] = json.dumps(config)
    meta[f"{name}.keys"] = json.dumps(keys)
    print(name, len(keys), "entries,", sum(v.numel() for v in net.state_dict().values()), "parameters;",
          "top-2 confidence gap", (top[:, 0] - top[:, 1]).tolist())


def filter_case(tensors, meta, batch=2, n=1000, c=8):
    layer = FilterLayer(n, c).eval()
    keys = seeded(layer, SEED, "filter.")
    x = torch.randn(batch, n, c, generator=torch.Generator().manual_seed(7))
    with torch.no_grad():
        y = layer(x.transpose(2, 1)).transpose(2, 1)
    tensors["filter.input"] = x.contiguous()
    tensors["filter.output"] = y.contiguous()
    meta["filter.keys"] = json.dumps(keys)


def main():
    tensors, meta = {}, {"seed": str(SEED)}
    for name, c in CASES.items():
        run_case(name, tensors=tensors, meta=meta, **c)
    filter_case(tensors, meta)
    path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "dttdnet.safetensors")
    save(tensors, path, meta)
    print(path, f"{os.path.getsize(path) / 1e3:.0f} KB")


if __name__ == "__main__":
    main()
