"""PyTorch CPU reference timings for the PointNet++ and SMPL configs of benches/engine.rs.

- `pointnet2/ssg_b{B}_n{N}`: the pure-PyTorch SSG encoder of tools/ref/gen_pointnet2.py
  (LIF-Net sizes: 512 / 128 centroids, group-all 1024) on a person-sized cloud, eval, no_grad,
  with farthest point sampling batched as in yanx27 (one argmax per step for all clouds).
- `smpl/b{B}`: `smplx.lbs.lbs` (the function SMPL.forward calls) plus VertexJointSelector on
  a synthetic 6890-vertex model (tools/ref/seeded.py), axis-angle poses.

Prints `name: median X ms` with the Rust bench's names. Two threads.

Run: /work/venv/bin/python tools/bench/torch_pointnet2.py [FILTER]
"""
import argparse
import os
import re
import sys
import time

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "ref"))
import gen_pointnet2  # noqa: E402
from gen_pointnet2 import Encoder, human_cloud, sqdist  # noqa: E402


def farthest_point_sample_batched(xyz, npoint):
    # The reference loops over clouds for its exact tie rule; timing uses yanx27's batched
    # loop (one argmax per step for the whole batch), the fast PyTorch formulation.
    bsz, n, _ = xyz.shape
    out = torch.zeros(bsz, npoint, dtype=torch.long)
    dist = torch.full((bsz, n), float("inf"))
    last = torch.zeros(bsz, dtype=torch.long)
    rows = torch.arange(bsz)
    for j in range(1, npoint):
        d = sqdist(xyz[rows, last].unsqueeze(1), xyz)[:, 0]
        dist = torch.minimum(dist, d)
        last = dist.argmax(-1)
        out[:, j] = last
    return out.to(torch.int32)


gen_pointnet2.farthest_point_sample = farthest_point_sample_batched
from seeded import synthetic_smpl  # noqa: E402


def time_median(fn, runs, warmup=2):
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    times.sort()
    return times[len(times) // 2]


LIFNET = {"sa": [{"npoint": 512, "radius": 0.2, "nsample": 32, "mlp": [64, 64, 128]},
                 {"npoint": 128, "radius": 0.4, "nsample": 64, "mlp": [128, 128, 256]},
                 {"group_all": True, "mlp": [256, 512, 1024]}]}


def bench_pointnet2(name, batch, n):
    model = Encoder(LIFNET).eval()
    xyz = human_cloud(batch, n, 11)
    with torch.no_grad():
        t = time_median(lambda: model(xyz, None), runs=5 if batch > 1 or n > 512 else 10, warmup=1)
    print(f"{name}: median {t * 1e3:.2f} ms", flush=True)


def bench_smpl(name, batch):
    from smplx.lbs import lbs
    from smplx.vertex_ids import vertex_ids
    from smplx.vertex_joint_selector import VertexJointSelector

    m, parents = synthetic_smpl(6890, 3)
    t = {k: torch.from_numpy(v) for k, v in m.items()}
    posedirs = t["posedirs"].reshape(6890 * 3, 207).T.contiguous()
    parents = torch.from_numpy(parents).long()
    select = VertexJointSelector(vertex_ids["smplh"])
    betas = torch.randn(batch, 10)
    pose = torch.randn(batch, 72) * 0.6
    transl = torch.randn(batch, 3)

    def forward():
        v, j = lbs(betas, pose, t["v_template"], t["shapedirs"], posedirs, t["J_regressor"], parents, t["weights"])
        j = select(v, j)
        return v + transl.unsqueeze(1), j + transl.unsqueeze(1)

    with torch.no_grad():
        s = time_median(forward, runs=5 if batch >= 1024 else 20)
    print(f"{name}: median {s * 1e3:.2f} ms", flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("filter", nargs="?", default="")
    args = ap.parse_args()
    torch.set_num_threads(2)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    cases = [("pointnet2/ssg_b1_n512", lambda n: bench_pointnet2(n, 1, 512)),
             ("pointnet2/ssg_b32_n512", lambda n: bench_pointnet2(n, 32, 512)),
             ("pointnet2/ssg_b1_n16384", lambda n: bench_pointnet2(n, 1, 16384))]
    cases += [(f"smpl/b{b}", lambda n, b=b: bench_smpl(n, b)) for b in (1, 64, 1024)]
    for name, fn in cases:
        if re.search(args.filter, name):
            fn(name)


if __name__ == "__main__":
    main()
