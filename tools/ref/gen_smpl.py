"""Golden fixtures for SMPL skinning against smplx itself (PyPI smplx 0.1.28: smplx.lbs.lbs
and VertexJointSelector), on synthetic models in the SMPL file format (tools/ref/seeded.py's
synthetic_smpl, rebuilt bit for bit by posefuse_models::smpl::synthetic_model, so no model is
committed). SMPL data itself is never used or committed.

Pose formats: axis-angle (lbs with pose2rot=True), rotation matrices (pose2rot=False) and
6-D rotations converted by our transcription of 4D-Humans' rot6d_to_rotmat
(reshape(-1, 2, 3).permute(0, 2, 1), Gram-Schmidt), or SPIN's layout (reshape(-1, 3, 2)).

Writes tests/fixtures/smpl.safetensors: per case `<case>.{betas,global_orient,body_pose,
transl,vertices,joints[,keypoints_coco17,joints_extra]}`, metadata `<case>` = {"config",
"vertices", "seed", "extra_joints", "model_abs_sums", "vertex_stride"}; a case with more than
100 000 vertices in all (batch 32 at 6890) stores `vertices_sub`, every 7th vertex, instead.

Run: python tools/ref/gen_smpl.py
"""
import json
import os
import sys

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import save_file
from smplx.lbs import lbs
from smplx.vertex_ids import vertex_ids
from smplx.vertex_joint_selector import VertexJointSelector

sys.path.insert(0, os.path.dirname(__file__))
from seeded import synthetic_smpl  # noqa: E402

VERTEX_STRIDE = 7
COCO17 = [24, 26, 25, 28, 27, 16, 17, 18, 19, 20, 21, 1, 2, 4, 5, 7, 8]
tensors = {}
meta = {}
torch.manual_seed(5)


def rot6d_to_rotmat(x, layout):
    if layout == "hmr2":
        x = x.reshape(-1, 2, 3).permute(0, 2, 1)
    else:
        x = x.reshape(-1, 3, 2)
    a1, a2 = x[:, :, 0], x[:, :, 1]
    b1 = F.normalize(a1)
    b2 = F.normalize(a2 - torch.einsum("bi,bi->b", b1, a2).unsqueeze(-1) * b1)
    return torch.stack((b1, b2, torch.cross(b1, b2, dim=1)), dim=-1)


def case(name, vertices, batch, pose_format, seed, layout="hmr2", extra_joints=0, transl=True):
    m, parents = synthetic_smpl(vertices, seed, 10, extra_joints)
    t = {k: torch.from_numpy(v) for k, v in m.items()}
    j = len(parents)
    posedirs = t["posedirs"].reshape(vertices * 3, 9 * (j - 1)).T.contiguous()  # smplx's layout
    betas = torch.randn(batch, 10) * 0.8
    axis_angle = torch.randn(batch, j, 3) * 0.6
    if pose_format == "axis_angle":
        glob, body = axis_angle[:, 0], axis_angle[:, 1:].reshape(batch, -1)
        full, pose2rot = axis_angle.reshape(batch, -1), True
    else:
        r6 = torch.randn(batch, j, 6)
        if pose_format == "rot6d":
            glob, body = r6[:, 0], r6[:, 1:].reshape(batch, -1)
            full = rot6d_to_rotmat(r6.reshape(-1, 6), layout).reshape(batch, j, 3, 3)
        else:
            full = rot6d_to_rotmat(r6.reshape(-1, 6), "hmr2").reshape(batch, j, 3, 3)
            glob, body = full[:, :1], full[:, 1:]
        pose2rot = False
    with torch.no_grad():
        verts, joints = lbs(betas, full, t["v_template"], t["shapedirs"], posedirs, t["J_regressor"],
                            torch.from_numpy(parents).long(), t["weights"], pose2rot=pose2rot)
        if vertices == 6890:
            joints = VertexJointSelector(vertex_ids["smplh"])(verts, joints)
        tr = torch.randn(batch, 3) if transl else torch.zeros(batch, 3)
        verts = verts + tr.unsqueeze(1)
        joints = joints + tr.unsqueeze(1)
    out = {"betas": betas, "global_orient": glob, "body_pose": body, "vertices": verts, "joints": joints}
    if transl:
        out["transl"] = tr
    if vertices == 6890:
        out["keypoints_coco17"] = joints[:, COCO17]
    if extra_joints:
        out["joints_extra"] = torch.einsum("jv,bvk->bjk", t["J_regressor_extra"], verts)
    stride = VERTEX_STRIDE if batch * vertices > 100_000 else 1
    if stride > 1:
        # Large cases keep every `stride`-th vertex (the joints, regressed from all of them,
        # stay whole): the fixture budget.
        out["vertices_sub"] = out.pop("vertices")[:, ::stride]
    for k, v in out.items():
        tensors[f"{name}.{k}"] = v.contiguous().clone()
    config = {"num_betas": 10, "pose_format": pose_format}
    if pose_format == "rot6d":
        config["rot6d_layout"] = layout
    # Lets the test check that the engine rebuilt the same synthetic model.
    sums = {k: float(np.abs(v.astype(np.float64)).sum()) for k, v in m.items()}
    meta[name] = json.dumps({"config": config, "vertices": vertices, "seed": seed, "extra_joints": extra_joints,
                             "model_abs_sums": sums, "vertex_stride": stride})
    print(f"{name}: vertices {tuple(verts.shape)}, joints {tuple(joints.shape)}")


def main():
    # Reduced models (300 vertices), batch 32, every format.
    case("reduced_axis_angle_b32", 300, 32, "axis_angle", 21, extra_joints=17)
    case("reduced_rotmat_b32", 300, 32, "rotmat", 22)
    case("reduced_rot6d_b32", 300, 32, "rot6d", 23)
    case("reduced_rot6d_spin_b1", 300, 1, "rot6d", 24, layout="spin", transl=False)
    # Full size (6890 vertices: 45 joints and COCO-17 as smplx.SMPL.forward), batch 1, every
    # format, and batch 32 axis-angle.
    case("full_axis_angle_b1", 6890, 1, "axis_angle", 31)
    case("full_rotmat_b1", 6890, 1, "rotmat", 32)
    case("full_rot6d_b1", 6890, 1, "rot6d", 33)
    case("full_axis_angle_b32", 6890, 32, "axis_angle", 34)
    path = os.path.join(os.path.dirname(__file__), "..", "..", "tests", "fixtures", "smpl.safetensors")
    save_file(tensors, path, metadata=meta)
    print(f"{path}: {len(meta)} cases, {os.path.getsize(path) / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
