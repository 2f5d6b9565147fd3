"""Golden fixtures for HMR2.0 (ViTPose backbone + SMPLTransformerDecoderHead) in PyTorch.

The modules below are our own, written to HMR2.0's public definitions (4D-Humans
hmr2/models/backbones/vit.py, heads/smpl_head.py, components/pose_transformer.py) so that
their state_dict keys are exactly a Lightning checkpoint's `backbone.*` and `smpl_head.*`:
patch embedding Conv2d(3, D, 16, stride 16, padding 2); pos_embed (1, 1 + N, D) used as
x + pos[:, 1:] + pos[:, :1]; pre-norm blocks (LN 1e-6, qkv bias, exact GELU); last_norm; the
head's zero token through to_token_embedding + pos_embedding, `depth` layers of PreNorm
self-attention (to_qkv, no bias), cross-attention (to_q, to_kv, no bias) and feed-forward
(net.0, GELU, net.3), each with to_out.0; decpose/decshape/deccam on the mean buffers; 6-D
rotations as 4D-Humans' rot6d_to_rotmat; cam_t = [c1, c2, 2*5000 / (256*c0 + 1e-9)].

LIF-Net (section III of the seed) adds tools/ref/gen_pointnet2.py's encoder under
`lidar_encoder.`, `fusion.lidar_proj` / `fusion.lidar_token_proj` and an
nn.MultiheadAttention(batch_first) `fusion.attn`: f = f_img + attn(f_img, l, l), for the
fusion, image-only and LiDAR-only modalities.

Weights come from tools/ref/seeded.py (the engine regenerates them); only the inputs and the
outputs are committed. Writes tests/fixtures/hmr2_<case>.safetensors and lifnet_<case>.safetensors with metadata `config`
(the runner's JSON), `seed` and `keys` (the state_dict's keys and shapes).

Run: python tools/ref/gen_hmr2.py [pose]   (pose: only lifnet_pose.safetensors)
"""
import json
import os
import sys

import torch
import torch.nn as nn
import torch.nn.functional as F
from safetensors.torch import save_file

sys.path.insert(0, os.path.dirname(__file__))
from seeded import seeded_tensor  # noqa: E402
from gen_pointnet2 import Encoder  # noqa: E402


class VitBlock(nn.Module):
    def __init__(self, d, heads, mlp):
        super().__init__()
        self.heads = heads
        self.norm1 = nn.LayerNorm(d, eps=1e-6)
        self.attn = nn.Module()
        self.attn.qkv = nn.Linear(d, 3 * d, bias=True)
        self.attn.proj = nn.Linear(d, d)
        self.norm2 = nn.LayerNorm(d, eps=1e-6)
        self.mlp = nn.Module()
        self.mlp.fc1 = nn.Linear(d, mlp)
        self.mlp.fc2 = nn.Linear(mlp, d)

    def forward(self, x):
        b, n, c = x.shape
        qkv = self.attn.qkv(self.norm1(x)).reshape(b, n, 3, self.heads, c // self.heads).permute(2, 0, 3, 1, 4)
        o = F.scaled_dot_product_attention(qkv[0], qkv[1], qkv[2]).transpose(1, 2).reshape(b, n, c)
        x = x + self.attn.proj(o)
        return x + self.mlp.fc2(F.gelu(self.mlp.fc1(self.norm2(x))))


class VitPose(nn.Module):
    def __init__(self, d, depth, heads, mlp_ratio=4.0, img=(256, 192)):
        super().__init__()
        self.patch_embed = nn.Module()
        self.patch_embed.proj = nn.Conv2d(3, d, 16, stride=16, padding=2)
        self.pos_embed = nn.Parameter(torch.zeros(1, (img[0] // 16) * (img[1] // 16) + 1, d))
        self.blocks = nn.ModuleList([VitBlock(d, heads, int(d * mlp_ratio)) for _ in range(depth)])
        self.last_norm = nn.LayerNorm(d, eps=1e-6)

    def forward(self, x):
        x = self.patch_embed.proj(x).flatten(2).transpose(1, 2)
        x = x + self.pos_embed[:, 1:] + self.pos_embed[:, :1]
        for blk in self.blocks:
            x = blk(x)
        return self.last_norm(x)  # (B, N, D); HMR2 permutes to (B, D, h, w) and back


class PreNorm(nn.Module):
    def __init__(self, dim, fn):
        super().__init__()
        self.norm = nn.LayerNorm(dim)
        self.fn = fn


class SelfAttention(nn.Module):
    def __init__(self, dim, heads, dim_head):
        super().__init__()
        self.heads = heads
        self.to_qkv = nn.Linear(dim, 3 * heads * dim_head, bias=False)
        self.to_out = nn.Sequential(nn.Linear(heads * dim_head, dim), nn.Dropout(0.0))

    def forward(self, x):
        q, k, v = (split(t, self.heads) for t in self.to_qkv(x).chunk(3, dim=-1))
        return self.to_out(merge(F.scaled_dot_product_attention(q, k, v)))


class CrossAttention(nn.Module):
    def __init__(self, dim, context_dim, heads, dim_head):
        super().__init__()
        self.heads = heads
        self.to_kv = nn.Linear(context_dim, 2 * heads * dim_head, bias=False)
        self.to_q = nn.Linear(dim, heads * dim_head, bias=False)
        self.to_out = nn.Sequential(nn.Linear(heads * dim_head, dim), nn.Dropout(0.0))

    def forward(self, x, context):
        k, v = self.to_kv(context).chunk(2, dim=-1)
        q, k, v = split(self.to_q(x), self.heads), split(k, self.heads), split(v, self.heads)
        return self.to_out(merge(F.scaled_dot_product_attention(q, k, v)))


class FeedForward(nn.Module):
    def __init__(self, dim, hidden):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Dropout(0.0), nn.Linear(hidden, dim), nn.Dropout(0.0))

    def forward(self, x):
        return self.net(x)


def split(t, h):
    b, n, e = t.shape
    return t.reshape(b, n, h, e // h).transpose(1, 2)


def merge(t):
    b, h, n, d = t.shape
    return t.transpose(1, 2).reshape(b, n, h * d)


class Decoder(nn.Module):
    def __init__(self, dim, depth, heads, dim_head, mlp_dim, context_dim):
        super().__init__()
        self.to_token_embedding = nn.Linear(1, dim)
        self.pos_embedding = nn.Parameter(torch.zeros(1, 1, dim))
        self.transformer = nn.Module()
        self.transformer.layers = nn.ModuleList([
            nn.ModuleList([PreNorm(dim, SelfAttention(dim, heads, dim_head)),
                           PreNorm(dim, CrossAttention(dim, context_dim, heads, dim_head)),
                           PreNorm(dim, FeedForward(dim, mlp_dim))])
            for _ in range(depth)])

    def forward(self, token, context):
        x = self.to_token_embedding(token) + self.pos_embedding
        for sa, ca, ff in self.transformer.layers:
            x = sa.fn(sa.norm(x)) + x
            x = ca.fn(ca.norm(x), context) + x
            x = ff.fn(ff.norm(x)) + x
        return x


def rot6d_to_rotmat(x):
    x = x.reshape(-1, 2, 3).permute(0, 2, 1)
    a1, a2 = x[:, :, 0], x[:, :, 1]
    b1 = F.normalize(a1)
    b2 = F.normalize(a2 - torch.einsum("bi,bi->b", b1, a2).unsqueeze(-1) * b1)
    return torch.stack((b1, b2, torch.cross(b1, b2, dim=1)), dim=-1)


class SmplHead(nn.Module):
    def __init__(self, context_dim, dim=1024, depth=6, heads=8, dim_head=64, mlp_dim=1024, joints=24):
        super().__init__()
        self.joints = joints
        self.transformer = Decoder(dim, depth, heads, dim_head, mlp_dim, context_dim)
        self.decpose = nn.Linear(dim, 6 * joints)
        self.decshape = nn.Linear(dim, 10)
        self.deccam = nn.Linear(dim, 3)
        self.register_buffer("init_body_pose", torch.zeros(1, 6 * joints))
        self.register_buffer("init_betas", torch.zeros(1, 10))
        self.register_buffer("init_cam", torch.zeros(1, 3))

    def forward(self, context):
        b = context.shape[0]
        token = torch.zeros(b, 1, 1)
        t = self.transformer(token, context).squeeze(1)
        pose = self.decpose(t) + self.init_body_pose
        betas = self.decshape(t) + self.init_betas
        cam = self.deccam(t) + self.init_cam
        rot = rot6d_to_rotmat(pose).view(b, self.joints, 3, 3)
        cam_t = torch.stack([cam[:, 1], cam[:, 2], 2 * 5000.0 / (256.0 * cam[:, 0] + 1e-9)], dim=-1)
        return pose, rot, betas, cam, cam_t


class Hmr2(nn.Module):
    def __init__(self, d, depth, heads, head_cfg):
        super().__init__()
        self.backbone = VitPose(d, depth, heads)
        self.smpl_head = SmplHead(d, **head_cfg)

    def forward(self, image):
        tokens = self.backbone(image)
        return (tokens, *self.smpl_head(tokens))


class Fusion(nn.Module):
    def __init__(self, d, lidar_dim, heads, tokens_dim=None):
        super().__init__()
        if tokens_dim is None:
            self.lidar_proj = nn.Linear(lidar_dim, d)
        else:
            self.lidar_token_proj = nn.Linear(tokens_dim, d)
        self.attn = nn.MultiheadAttention(d, heads, batch_first=True)


class LifNet(nn.Module):
    """LIF-Net, section III: ViTPose image tokens, PointNet++ LiDAR feature, Eq. 1 fusion
    f = f_img + MHA(f_img, l, l), HMR2's head. modality: fusion | image | lidar."""

    def __init__(self, d, depth, heads, head_cfg, pn_cfg, modality, lidar_tokens, fusion_heads=8):
        super().__init__()
        self.modality, self.lidar_tokens = modality, lidar_tokens
        if modality != "lidar":  # the LiDAR-only ablation never looks at the image
            self.backbone = VitPose(d, depth, heads)
        if modality != "image":
            self.lidar_encoder = Encoder(pn_cfg)
            last = pn_cfg["sa"][-1]["mlp"][-1]
            sa2 = pn_cfg["sa"][1]["mlp"][-1]
            self.fusion = Fusion(d, last, fusion_heads, sa2 if lidar_tokens == "sa2" else None)
            if modality == "lidar":
                del self.fusion.attn
        self.smpl_head = SmplHead(d, **head_cfg)

    def forward(self, image, points):
        f_img = self.backbone(image) if self.modality != "lidar" else None
        if self.modality == "image":
            context = f_img
        else:
            levels = self.lidar_encoder(points, None)
            if self.lidar_tokens == "global":
                tokens = self.fusion.lidar_proj(levels[-1][1].max(1, keepdim=True)[0])
            else:
                tokens = self.fusion.lidar_token_proj(levels[1][1])
            if self.modality == "fusion":
                context = f_img + self.fusion.attn(f_img, tokens, tokens, need_weights=False)[0]
            else:
                context = tokens
        return self.smpl_head(context)


PN_REDUCED = {"sa": [{"npoint": 64, "radius": 0.3, "nsample": 16, "mlp": [16, 32]},
                     {"npoint": 16, "radius": 0.6, "nsample": 16, "mlp": [32, 48]},
                     {"group_all": True, "mlp": [48, 64]}]}
LIFNET_CASES = {
    "fusion_global_b3": dict(modality="fusion", lidar_tokens="global", batch=3),
    "fusion_sa2_b1": dict(modality="fusion", lidar_tokens="sa2", batch=1),
    "image_b1": dict(modality="image", lidar_tokens="global", batch=1),
    "lidar_b3": dict(modality="lidar", lidar_tokens="global", batch=3),
}


def smpl_case(out_dir):
    """HMR2 + SMPL: the predicted rotations and betas through smplx.lbs (pose2rot=False) on a
    synthetic 6890-vertex SMPL-format model, smplx's 45 joints, COCO-17, and the 2-D keypoints
    HMR2 computes: (J + cam_t) projected with focal 5000 / 256 and centre 0."""
    import numpy as np
    from seeded import synthetic_smpl
    from smplx.lbs import lbs
    from smplx.vertex_ids import vertex_ids
    from smplx.vertex_joint_selector import VertexJointSelector

    c = CASES["reduced_b1"]
    model = Hmr2(c["d"], c["depth"], c["heads"], c["head"]).eval()
    sd = model.state_dict()
    seeded = {k: torch.from_numpy(seeded_tensor(k, v.shape, SEED)) for k, v in sd.items()}
    seeded["smpl_head.init_cam"] = seeded["smpl_head.init_cam"] + torch.tensor([[0.9, 0.0, 0.0]])
    model.load_state_dict(seeded)
    b, smpl_seed = 2, 41
    image = torch.from_numpy(seeded_tensor("image", (b, 3, 256, 192), SEED + 3) * 2.0).half().float()
    m, parents = synthetic_smpl(6890, smpl_seed)
    t = {k: torch.from_numpy(v) for k, v in m.items()}
    with torch.no_grad():
        tokens, pose, rot, betas, cam, cam_t = model(image)
        posedirs = t["posedirs"].reshape(6890 * 3, 207).T.contiguous()
        verts, joints = lbs(betas, rot, t["v_template"], t["shapedirs"], posedirs, t["J_regressor"],
                            torch.from_numpy(parents).long(), t["weights"], pose2rot=False)
        joints = VertexJointSelector(vertex_ids["smplh"])(verts, joints)
        moved = joints + cam_t.unsqueeze(1)
        keypoints2d = moved[..., :2] / moved[..., 2:] * (5000.0 / 256.0)
    head = dict(c["head"], context_dim=c["d"])
    config = {"vit": {"img_size": [256, 192], "patch_size": 16, "embed_dim": c["d"], "depth": c["depth"],
                      "num_heads": c["heads"], "mlp_ratio": 4.0}, "head": head}
    coco = [24, 26, 25, 28, 27, 16, 17, 18, 19, 20, 21, 1, 2, 4, 5, 7, 8]
    tensors = {"image": image.half(), "pred_cam_t": cam_t, "betas": betas, "vertices": verts, "joints": joints,
               "keypoints_coco17": joints[:, coco], "keypoints2d": keypoints2d}
    path = os.path.join(out_dir, "hmr2_smpl_b2.safetensors")
    save_file({k: v.contiguous() for k, v in tensors.items()}, path,
              metadata={"config": json.dumps(config), "seed": str(SEED), "smpl_seed": str(smpl_seed),
                        "init_cam_offset": json.dumps([0.9, 0.0, 0.0])})
    print(f"hmr2 + smpl: vertices {tuple(verts.shape)}, keypoints2d {tuple(keypoints2d.shape)}, "
          f"{os.path.getsize(path) / 1e6:.2f} MB")


LIFNET_REDUCED = dict(d=64, depth=1, heads=2, head=dict(dim=64, depth=2, heads=4, dim_head=16, mlp_dim=64))


def seeded_lifnet(modality, lidar_tokens):
    r = LIFNET_REDUCED
    model = LifNet(r["d"], r["depth"], r["heads"], r["head"], PN_REDUCED, modality, lidar_tokens).eval()
    sd = {k: v for k, v in model.state_dict().items() if not k.endswith("num_batches_tracked")}
    seeded = {}
    for k, v in sd.items():
        t = torch.from_numpy(seeded_tensor(k, v.shape, SEED))
        if k.endswith("init_cam"):
            t = t + torch.tensor([[0.9, 0.0, 0.0]])
        seeded[k] = t
    model.load_state_dict(seeded, strict=False)
    return model, sd


def smpl_body(rot, betas, smpl_seed):
    """smplx.lbs on the synthetic 6890-vertex model + the smplh vertex joints."""
    from seeded import synthetic_smpl
    from smplx.lbs import lbs
    from smplx.vertex_ids import vertex_ids
    from smplx.vertex_joint_selector import VertexJointSelector

    m, parents = synthetic_smpl(6890, smpl_seed)
    t = {k: torch.from_numpy(v) for k, v in m.items()}
    posedirs = t["posedirs"].reshape(6890 * 3, 207).T.contiguous()
    verts, joints = lbs(betas, rot, t["v_template"], t["shapedirs"], posedirs, t["J_regressor"],
                        torch.from_numpy(parents).long(), t["weights"], pose2rot=False)
    return verts, VertexJointSelector(vertex_ids["smplh"])(verts, joints)


def pose_case(out_dir):
    """`posefuse pose` end to end: the synthetic frame cropped as ViTDetDataset does
    (hmr2_crop.py), 512 LiDAR points through an extrinsic and centred on their centroid, the
    reduced fusion model, SMPL, and cam_crop_to_full into the frame's camera (focal
    5000 / 256 * max(W, H)); joints projected into the frame at its centre."""
    import numpy as np
    from hmr2_crop import cam_crop_to_full, hmr2_crop, synthetic_frame

    frame_hw, bbox, smpl_seed = (240, 320), (100.0, 30.0, 190.0, 220.0), 41
    model, sd = seeded_lifnet("fusion", "global")
    crop, info = hmr2_crop(synthetic_frame(*frame_hw), bbox)
    rng = np.random.default_rng(12)
    raw = (rng.normal(size=(512, 3)) * [0.3, 0.6, 0.2] + [1.0, -2.0, 8.0]).astype(np.float32)
    a = 0.3
    ext = np.array([[np.cos(a), 0, np.sin(a), 0.1], [0, 1, 0, -0.2], [-np.sin(a), 0, np.cos(a), 0.5], [0, 0, 0, 1]],
                   dtype=np.float32)
    cam_pts = raw.astype(np.float64) @ ext[:3, :3].T.astype(np.float64) + ext[:3, 3]
    root = cam_pts.mean(0)
    points = torch.from_numpy((cam_pts - root).astype(np.float32))[None]
    with torch.no_grad():
        pose, rot, betas, cam, cam_t = model(torch.from_numpy(crop)[None], points)
        verts, joints = smpl_body(rot, betas, smpl_seed)
    h, w = frame_hw
    focal = 5000.0 / 256.0 * max(w, h)
    t_full = cam_crop_to_full(cam.double().numpy(), info["center"][0], info["center"][1], info["size"], w, h, focal)
    t_full = torch.from_numpy(t_full)
    joints_cam = joints.double() + t_full[:, None]
    joints2d = joints_cam[..., :2] / joints_cam[..., 2:] * focal + torch.tensor([w / 2.0, h / 2.0], dtype=torch.float64)
    r = LIFNET_REDUCED
    config = {"vit": {"img_size": [256, 192], "patch_size": 16, "embed_dim": r["d"], "depth": r["depth"],
                      "num_heads": r["heads"], "mlp_ratio": 4.0},
              "head": r["head"], "pointnet2": PN_REDUCED, "fusion": {"modality": "fusion", "lidar_tokens": "global"}}
    tensors = {"raw_points": torch.from_numpy(raw), "betas": betas, "pred_cam": cam, "global_orient": rot[:, :1],
               "body_pose": rot[:, 1:], "camera_translation": t_full.float(),
               "vertices_camera": (verts.double() + t_full[:, None]).float(), "joints_camera": joints_cam.float(),
               "joints2d": joints2d.float()}
    path = os.path.join(out_dir, "lifnet_pose.safetensors")
    save_file({k: v.contiguous() for k, v in tensors.items()}, path,
              metadata={"config": json.dumps(config), "seed": str(SEED), "smpl_seed": str(smpl_seed),
                        "init_cam_offset": json.dumps([0.9, 0.0, 0.0]), "bbox": json.dumps(bbox),
                        "frame": json.dumps(frame_hw), "extrinsic": json.dumps(ext.tolist()),
                        "root": json.dumps(root.tolist())})
    print(f"lifnet pose: cam_t_full {t_full[0].tolist()}, {os.path.getsize(path) / 1e6:.2f} MB")


def lifnet_cases(out_dir):
    r = LIFNET_REDUCED
    d, depth, heads, head = r["d"], r["depth"], r["heads"], r["head"]
    for name, c in LIFNET_CASES.items():
        model, sd = seeded_lifnet(c["modality"], c["lidar_tokens"])
        b = c["batch"]
        image = torch.from_numpy(seeded_tensor("image", (b, 3, 256, 192), SEED + 2) * 2.0).half().float()
        points = torch.randn(b, 256, 3, generator=torch.Generator().manual_seed(5)) * torch.tensor([0.25, 0.5, 0.15])
        with torch.no_grad():
            pose, rot, betas, cam, cam_t = model(image, points)
        config = {"vit": {"img_size": [256, 192], "patch_size": 16, "embed_dim": d, "depth": depth, "num_heads": heads,
                          "mlp_ratio": 4.0},
                  "head": head, "pointnet2": PN_REDUCED,
                  "fusion": {"modality": c["modality"], "lidar_tokens": c["lidar_tokens"], "heads": 8}}
        tensors = {"image": image, "points": points, "pred_pose_6d": pose, "global_orient": rot[:, :1],
                   "body_pose": rot[:, 1:], "betas": betas, "pred_cam": cam, "pred_cam_t": cam_t}
        keys = json.dumps([[k, list(v.shape)] for k, v in sd.items()])
        path = os.path.join(out_dir, f"lifnet_{name}.safetensors")
        tensors["image"] = image.half()
        if c["modality"] == "lidar":
            del tensors["image"]
        if c["modality"] == "image":
            del tensors["points"]
        save_file({k: v.contiguous() for k, v in tensors.items()}, path,
                  metadata={"config": json.dumps(config), "seed": str(SEED), "keys": keys,
                            "init_cam_offset": json.dumps([0.9, 0.0, 0.0])})
        print(f"lifnet {name}: {len(sd)} keys, {os.path.getsize(path) / 1e6:.2f} MB")


CASES = {
    # Reduced widths and depths at the real 256x192 input, batch 1 and 3.
    "reduced_b3": dict(d=96, depth=2, heads=3, head=dict(dim=64, depth=2, heads=4, dim_head=16, mlp_dim=96), batch=3),
    "reduced_b1": dict(d=64, depth=1, heads=2, head=dict(dim=128, depth=3, heads=8, dim_head=8, mlp_dim=64), batch=1),
}
SEED = 17


def main():
    out_dir = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures")
    if sys.argv[1:] == ["pose"]:
        pose_case(out_dir)
        return
    for name, c in CASES.items():
        model = Hmr2(c["d"], c["depth"], c["heads"], c["head"]).eval()
        sd = model.state_dict()
        seeded = {}
        for k, v in sd.items():
            t = torch.from_numpy(seeded_tensor(k, v.shape, SEED))
            if k.endswith("init_cam"):
                t = t + torch.tensor([[0.9, 0.0, 0.0]])  # a plausible scale keeps 2f/(S c0) finite
            seeded[k] = t
        model.load_state_dict(seeded)
        # Stored as f16 (the engine reads it back as f32): the reference runs on the rounded values.
        image = torch.from_numpy(seeded_tensor("image", (c["batch"], 3, 256, 192), SEED + 1) * 2.0).half().float()
        with torch.no_grad():
            tokens, pose, rot, betas, cam, cam_t = model(image)
        head = dict(c["head"], context_dim=c["d"])
        config = {"vit": {"img_size": [256, 192], "patch_size": 16, "embed_dim": c["d"], "depth": c["depth"],
                          "num_heads": c["heads"], "mlp_ratio": 4.0}, "head": head}
        tensors = {"image": image, "tokens": tokens, "pred_pose_6d": pose, "global_orient": rot[:, :1],
                   "body_pose": rot[:, 1:], "betas": betas, "pred_cam": cam, "pred_cam_t": cam_t}
        keys = json.dumps([[k, list(v.shape)] for k, v in sd.items()])
        path = os.path.join(out_dir, f"hmr2_{name}.safetensors")
        tensors["image"] = image.half()
        save_file({k: v.contiguous() for k, v in tensors.items()}, path,
                  metadata={"config": json.dumps(config), "seed": str(SEED), "keys": keys,
                            "init_cam_offset": json.dumps([0.9, 0.0, 0.0])})
        print(f"{name}: {len(sd)} keys, cam_t {cam_t[0].tolist()}, {os.path.getsize(path) / 1e6:.2f} MB")
    lifnet_cases(out_dir)
    smpl_case(out_dir)
    pose_case(out_dir)


if __name__ == "__main__":
    main()
