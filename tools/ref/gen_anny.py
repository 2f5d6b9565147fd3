"""Golden fixture for the `smpl` model on the committed anny body (assets/anny/
anny_simplified.safetensors, written by tools/convert_anny.py: 1,229 vertices, 104 joints,
6 shape directions, no posedirs), against a NumPy linear blend skinning written here from
the math with smplx's `lbs` conventions (PyPI smplx 0.1.28, smplx/lbs.py):

- v_shaped = v_template + einsum('bl,mkl->bmk', betas, shapedirs); no pose blend shapes
  (the file has no posedirs, so v_posed = v_shaped);
- J = einsum('bik,ji->bjk', v_shaped, J_regressor), from the shaped mesh;
- Rodrigues as batch_rodrigues: angle = |r + 1e-8| (the epsilon added to each component),
  K the cross-product matrix of r / angle, R = I + sin K + (1 - cos) K^2;
- batch_rigid_transform: rel_J[i] = J[i] - J[parent[i]] (root absolute), G_i = G_parent @
  [R_i | rel_J_i] in index order, posed joints = G[:, :3, 3], A_i = G_i with translation
  t_i - R_i J_i;
- skinning: T = W @ A (per vertex 4x4), v = T @ [v_posed; 1]; transl added to vertices and
  joints afterwards.

Everything is float64 here; the fixture stores float32.

Inputs: batch 3 with seeded betas in [-0.5, 0.5] (anny's phenotype range around 0.5) and
axis-angle poses: element 0 small (0.2 rad scale), element 1 moderate (0.5 rad scale), element
2 with large rotations (a 2.8 rad global orientation, 3.0 rad at the left upper arm and
2.5 rad at the right knee, on top of a moderate pose); transl for every element.

Writes tests/fixtures/anny_lbs.safetensors: betas (3, 6), global_orient (3, 3), body_pose
(3, 309), transl (3, 3), vertices (3, 1229, 3), joints (3, 104, 3); metadata: the config,
the model file's sha256 and each of its float tensors' |sum| (the test checks that it runs
the model the reference used).

Run: python tools/ref/gen_anny.py   (NumPy and safetensors only)
"""
import hashlib
import json
import os

import numpy as np
from safetensors.numpy import load_file, save_file

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")
MODEL = os.path.join(ROOT, "assets", "anny", "anny_simplified.safetensors")
OUT = os.path.join(ROOT, "tests", "fixtures", "anny_lbs.safetensors")


def rodrigues(r):
    """(N, 3) axis-angle -> (N, 3, 3), smplx's batch_rodrigues."""
    angle = np.linalg.norm(r + 1e-8, axis=1, keepdims=True)
    d = r / angle
    c, s = np.cos(angle)[:, :, None], np.sin(angle)[:, :, None]
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    zero = np.zeros_like(x)
    k = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], 1).reshape(-1, 3, 3)
    return np.eye(3)[None] + s * k + (1 - c) * (k @ k)


def lbs(betas, pose, m):
    """betas (B, Bs), pose (B, J, 3) axis-angle -> vertices (B, V, 3), joints (B, J, 3)."""
    b, j = pose.shape[0], pose.shape[1]
    parents = m["parents"]
    v_shaped = m["v_template"][None] + np.einsum("bl,mkl->bmk", betas, m["shapedirs"])
    joints = np.einsum("bik,ji->bjk", v_shaped, m["J_regressor"])
    rot = rodrigues(pose.reshape(-1, 3)).reshape(b, j, 3, 3)
    rel = joints.copy()
    rel[:, 1:] -= joints[:, parents[1:]]
    local = np.zeros((b, j, 4, 4))
    local[:, :, :3, :3] = rot
    local[:, :, :3, 3] = rel
    local[:, :, 3, 3] = 1.0
    chain = [local[:, 0]]
    for i in range(1, j):
        chain.append(chain[parents[i]] @ local[:, i])
    g = np.stack(chain, 1)
    posed_joints = g[:, :, :3, 3]
    a = g.copy()
    a[:, :, :3, 3] -= np.einsum("bjkl,bjl->bjk", g[:, :, :3, :3], joints)
    t = np.einsum("vj,bjkl->bvkl", m["weights"], a)
    homo = np.concatenate([v_shaped, np.ones((b, v_shaped.shape[1], 1))], 2)
    verts = np.einsum("bvkl,bvl->bvk", t, homo)[:, :, :3]
    return verts, posed_joints


def main():
    raw = load_file(MODEL)
    if "posedirs" in raw:
        raise SystemExit(f"{MODEL}: expected a model without posedirs")
    m = {k: (v.astype(np.float64) if v.dtype == np.float32 else v.astype(np.int64)) for k, v in raw.items()}
    j, bs = m["J_regressor"].shape[0], m["shapedirs"].shape[2]
    rng = np.random.default_rng(2024)
    batch = 3
    betas = rng.uniform(-0.5, 0.5, (batch, bs))
    pose = rng.normal(size=(batch, j, 3)) * np.array([0.2, 0.5, 0.5])[:, None, None]
    labels = json.loads(__import__("safetensors").safe_open(MODEL, "np").metadata()["bone_labels"])
    axis = lambda v: np.asarray(v, dtype=np.float64) / np.linalg.norm(v)  # noqa: E731
    pose[2, 0] = 2.8 * axis([0.3, -1.0, 0.5])
    pose[2, labels.index("upperarm01.L")] = 3.0 * axis([0.0, 0.6, 1.0])
    pose[2, labels.index("lowerleg01.R")] = 2.5 * axis([1.0, 0.0, 0.2])
    transl = rng.normal(size=(batch, 3)) * 0.3
    verts, joints = lbs(betas, pose, m)
    verts += transl[:, None]
    joints += transl[:, None]
    # Non-trivial: the posed bodies are far from the rest template.
    rest = m["v_template"][None]
    moved = np.linalg.norm(verts - rest) / np.linalg.norm(rest * np.ones((batch, 1, 1)))
    assert moved > 0.3, moved
    f32 = lambda x: np.ascontiguousarray(x, dtype=np.float32)  # noqa: E731
    tensors = {
        "betas": f32(betas),
        "global_orient": f32(pose[:, 0]),
        "body_pose": f32(pose[:, 1:].reshape(batch, -1)),
        "transl": f32(transl),
        "vertices": f32(verts),
        "joints": f32(joints),
    }
    with open(MODEL, "rb") as f:
        digest = hashlib.sha256(f.read()).hexdigest()
    meta = {
        "config": json.dumps({"num_betas": bs, "pose_format": "axis_angle", "vertex_joints": "none"}),
        "model": "assets/anny/anny_simplified.safetensors",
        "model_sha256": digest,
        "model_abs_sums": json.dumps({k: float(np.abs(v.astype(np.float64)).sum()) for k, v in raw.items() if v.dtype == np.float32}),
        "moved_rel": f"{moved:.4f}",
    }
    save_file(tensors, OUT, metadata=meta)
    print(f"{OUT}: {os.path.getsize(OUT) / 1e3:.1f} kB; vertices {verts.shape}, joints {joints.shape}; "
          f"posed vs rest rel {moved:.3f}")


if __name__ == "__main__":
    main()
