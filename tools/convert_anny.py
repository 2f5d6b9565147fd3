"""Convert the body model shipped in PyPI `anny` (NAVER, Apache-2.0 code, CC0 MakeHuman /
MPFB2 assets) into posefuse's SMPL-style skinning model file (.safetensors).

    pip download --no-deps anny==0.6.2 && unzip anny-0.6.2-py3-none-any.whl -d anny-wheel
    python tools/convert_anny.py anny-wheel/anny assets/anny/anny_simplified.safetensors
    python tools/convert_anny.py anny-wheel/anny anny_full.safetensors --mesh full

SRC is the wheel's `anny` package directory (or the wheel file itself). Only NumPy and
safetensors are needed: the converter reads the MakeHuman assets in the wheel (the base mesh
`data/mpfb2/3dobjs/base.obj`, the macro-detail `.target.gz` blend shapes, the rig
`data/mpfb2/rigs/standard/rig.default.json` and `weights.default.json`, the simplified
topology `data/topology/notoes_collapse10pc.obj`), never anny's torch code or its
`data/cached/anny.pth` (which only caches bone orientations, unused here).

Output keys (see models/src/smpl.rs): v_template (V, 3), shapedirs (V, 3, 6), J_regressor
(J, V) dense, weights (V, J) dense (rows sum to 1), parents (J,) int32 (root -1, parents
before children), faces (F, 3) int32 (quads split along the shorter diagonal, as anny's
`triangulate`). No posedirs: anny has no pose-corrective blend shapes, and a zero
(V, 3, 9 (J - 1)) tensor would be huge. The file's metadata records the anny version, the
options and the bone labels (`bone_labels`, JSON) and shape labels (`shape_labels`).

What it reproduces from anny 0.6.2 (`anny.models.full_model`, `model_data`, `phenotype`,
`retopology`):
- Frame and units: anny's world transform, 0.1 * Rx(90 deg): MakeHuman decimetres, Y up ->
  metres, Z up.
- Rig (`--rig anny`, the default of `anny.Anny()`): MakeHuman's default rig (163 bones) in
  anny's depth-first order from the root, with anny's default removals (tongue, breasts,
  facial-expression and zero-weight bones: `notongue-nobreasts-nofacialexpression-pruned`),
  each removed bone's skinning weight given to its nearest kept ancestor and its children
  re-parented there: 104 joints. `--rig makehuman` keeps all 163 bones.
- Joints: bone heads. A MakeHuman rig places each head at the mean of a vertex set: one
  vertex (`VERTEX`), listed vertices (`MEAN`) or the vertices of a `joint-*` cube group of the
  base mesh (`CUBE`); anny applies that mean to the blend-shaped mesh, so a J_regressor row
  is 1/n on those n vertices. Exact for `--mesh full`. With `--rig anny` the root joint is
  at the pelvis (the mean of the `joint-pelvis` cube, the root bone's tail), as anny's cached
  orientations place it; `--rig makehuman` keeps the root bone's head (a vertex).
- Skinning weights: `weights.default.json`, normalised per vertex.
- Shape: anny's phenotype blend shapes (macro details: universal, race, height, proportions,
  breast targets) weighted by anny's `phenotype_blendshape_weights` (piecewise-linear anchor
  interpolation, products over features, races normalised). The template is anny's default
  body (every phenotype 0.5), not MakeHuman's base mesh.
- `--mesh simplified` (1,229 vertices): anny's `notoes_collapse10pc` topology. Like anny's
  `apply_retopology_from_mesh`, each of its vertices is projected onto the closest point of
  anny's default reference surface (body, eyes and tongue, nudity edits, triangulated) and
  the template, shape directions and skinning weights are interpolated barycentrically
  (weights renormalised).

Approximated relative to anny's own model:
- Shape is linear: 6 directions (gender, age, muscle, weight, height, proportions, anny's
  default phenotypes) are the central differences of anny's non-linear phenotype function
  over +-1/6 around 0.5. That is exact while every other feature is 0.5 and the parameter
  stays within +-1/6 (age, gender, height and proportions are linear there); muscle and
  weight have an anchor at 0.5, where the direction is the mean of the two one-sided slopes.
  A beta of 1 is a phenotype change of +1 (anny's range is [0, 1], so |beta| <= 0.5).
  Products between features (e.g. gender x weight) are dropped.
- Pose: SMPL's parameterisation (smplx lbs): each joint's rotation is relative to its parent
  in world-aligned axes, identity rest orientation. anny instead poses bones in their own
  rest frames (`local-ref`, cached bone orientations); both span the same skinned shapes
  (a rotation in one is a conjugated rotation in the other), but pose vectors differ.
- No pose correctives (anny has none by default either) and no facial actions or local
  changes.
- Simplified mesh joints: anny keeps the full mesh's bone heads on other topologies; a
  regressor on the simplified vertices cannot be exactly that mean, so each row is fitted:
  the closest 32 simplified vertices to the rest head, inverse-distance start weights,
  corrected by least squares so that the row sums to 1 and reproduces the full mesh's head
  on the template and on every shape direction (residual printed, ~1e-7 m).
- The closest-point projection is exact in float64 here (anny uses warp in float32, and
  projects vertices on the symmetry plane onto the surface's midline curve): vertices can
  land on a different but equally close triangle near creases.
"""
import argparse
import gzip
import hashlib
import json
import os
import sys
import zipfile

import numpy as np
from safetensors.numpy import save_file

ANNY_VERSION = "0.6.2"

# anny's phenotype variations (`anny.models.model_data.PHENOTYPE_VARIATIONS`).
VARIATIONS = {
    "race": ["african", "asian", "caucasian"],
    "gender": ["male", "female"],
    "age": ["newborn", "baby", "child", "young", "old"],
    "muscle": ["minmuscle", "averagemuscle", "maxmuscle"],
    "weight": ["minweight", "averageweight", "maxweight"],
    "height": ["minheight", "maxheight"],
    "proportions": ["idealproportions", "uncommonproportions"],
    "cupsize": ["mincup", "averagecup", "maxcup"],
    "firmness": ["minfirmness", "averagefirmness", "maxfirmness"],
}
# anny's default phenotypes (all but cupsize, firmness and the races): the shape directions.
SHAPE_LABELS = ["gender", "age", "muscle", "weight", "height", "proportions"]
STEP = 1.0 / 6.0

# Bones anny's default rig spec ("anny" = notongue-nobreasts-nofacialexpression-pruned)
# removes (`anny.models.model_data`).
TONGUE = {"tongue00", "tongue01", "tongue02", "tongue03", "tongue04", "tongue05.L", "tongue05.R",
          "tongue06.L", "tongue06.R", "tongue07.L", "tongue07.R"}
BREASTS = {"breast.L", "breast.R"}
FACIAL_EXPRESSION = {
    "jaw", "special04", "oris02", "oris01", "oris06.L", "oris07.L", "oris06.R", "oris07.R", "levator02.L",
    "levator03.L", "levator04.L", "levator05.L", "levator02.R", "levator03.R", "levator04.R", "levator05.R",
    "special01", "oris04.L", "oris03.L", "oris04.R", "oris03.R", "oris06", "oris05", "special03", "levator06.L",
    "levator06.R", "special06.L", "special05.L", "orbicularis03.L", "orbicularis04.L", "special06.R", "special05.R",
    "orbicularis03.R", "orbicularis04.R", "temporalis01.L", "oculi02.L", "oculi01.L", "temporalis01.R", "oculi02.R",
    "oculi01.R", "temporalis02.L", "risorius02.L", "risorius03.L", "temporalis02.R", "risorius02.R", "risorius03.R",
}
ZERO_WEIGHT = {
    "oris02", "oris06.L", "oris06.R", "levator02.L", "levator03.L", "levator04.L", "levator02.R", "levator03.R",
    "levator04.R", "special01", "oris04.L", "oris04.R", "oris06", "special03", "special06.L", "special06.R",
    "temporalis01.L", "oculi02.L", "temporalis01.R", "oculi02.R", "temporalis02.L", "risorius02.L",
    "temporalis02.R", "risorius02.R",
}

# anny's nudity edits (`full_model.get_edited_mesh_faces`): faces touching these vertices go,
# these quads close the holes.
NUDITY_DROP = list(range(1778, 1794)) + list(range(8450, 8466))
NUDITY_CAPS = [
    [8437, 8438, 8439, 8440], [8436, 8437, 8440, 8441], [8435, 8436, 8441, 8442], [8434, 8435, 8442, 8443],
    [8449, 8434, 8443, 8444], [8448, 8449, 8444, 8445], [8447, 8448, 8445, 8446],
    [1762, 1771, 1770, 1763], [1763, 1770, 1769, 1764], [1764, 1769, 1768, 1765], [1765, 1768, 1767, 1766],
    [1762, 1777, 1772, 1771], [1777, 1776, 1773, 1772], [1776, 1775, 1774, 1773],
]

SIMPLIFIED_TOPOLOGY = "data/topology/notoes_collapse10pc.obj"
REGRESSOR_SUPPORT = 32


def rot_x(degrees):
    a = np.deg2rad(degrees)
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


WORLD = 0.1 * rot_x(90.0)  # anny's world transformation: decimetres, Y up -> metres, Z up


class Source:
    """The wheel's `anny` package, as a directory or inside the .whl; records what it reads."""

    def __init__(self, path):
        self.read_files = {}
        if os.path.isfile(path) and path.endswith(".whl"):
            self.zip = zipfile.ZipFile(path)
            self.root = "anny/"
        else:
            self.zip = None
            self.root = path
            if not os.path.isdir(os.path.join(path, "data", "mpfb2")):
                raise SystemExit(f"{path}: not anny's package directory (no data/mpfb2); pass the wheel's anny/")

    def read(self, rel):
        try:
            if self.zip:
                data = self.zip.read(self.root + rel)
            else:
                with open(os.path.join(self.root, rel), "rb") as f:
                    data = f.read()
        except (KeyError, FileNotFoundError) as e:
            raise SystemExit(f"{rel}: missing from the anny package ({e})")
        self.read_files[rel] = hashlib.sha256(data).hexdigest()
        return data

    def exists(self, rel):
        if self.zip:
            return (self.root + rel) in self.zip.namelist()
        return os.path.exists(os.path.join(self.root, rel))


def load_obj(text):
    """Vertices (N, 3) and faces per group (lists of index lists), as anny's obj parser."""
    vertices, groups, name = [], {}, "noname"
    for line in text.splitlines():
        p = line.split()
        if not p or p[0].startswith("#"):
            continue
        if p[0] == "o" and vertices:
            break
        if p[0] == "v":
            vertices.append([float(x) for x in p[1:4]])
        elif p[0] == "g":
            name = p[1]
        elif p[0] == "f":
            groups.setdefault(name, []).append([int(x.split("/")[0]) - 1 for x in p[1:]])
    return np.array(vertices, dtype=np.float64), groups


def triangulate(vertices, faces):
    """Quads split along the shorter diagonal (anny's `_split_quad`)."""
    out = []
    for f in faces:
        if len(f) == 3:
            out.append(f)
        elif len(f) == 4:
            a, b, c, d = f
            if np.linalg.norm(vertices[a] - vertices[c]) < np.linalg.norm(vertices[b] - vertices[d]):
                out += [[a, b, c], [c, d, a]]
            else:
                out += [[a, b, d], [d, b, c]]
        else:
            raise SystemExit(f"a face with {len(f)} vertices")
    return np.array(out, dtype=np.int64)


def load_target(src, rel, count):
    """A MakeHuman .target.gz (lines `index dx dy dz`, decimetres) as (count, 3) offsets."""
    out = np.zeros((count, 3))
    text = gzip.decompress(src.read(rel)).decode()
    rows = [line.split() for line in text.splitlines() if line.strip() and not line.startswith("#")]
    if rows:
        a = np.array(rows, dtype=np.float64)
        out[a[:, 0].astype(np.int64)] = a[:, 1:4]
    return out @ WORLD.T


def blend_shape_keys(src):
    """anny's stacked phenotype blend shapes: (variation labels, file) in anny's order."""
    v, keys = VARIATIONS, []
    md = "data/mpfb2/targets/macrodetails/"
    for g in v["gender"]:
        for a in v["age"]:
            for m in v["muscle"]:
                for w in v["weight"]:
                    keys.append(((g, a, m, w), f"{md}universal-{g}-{a}-{m}-{w}.target.gz"))
    for r in v["race"]:
        for g in v["gender"]:
            for a in v["age"]:
                keys.append(((r, g, a), f"{md}{r}-{g}-{a}.target.gz"))
    for g in v["gender"]:
        for a in v["age"]:
            for m in v["muscle"]:
                for w in v["weight"]:
                    for h in v["height"]:
                        keys.append(((g, a, m, w, h), f"{md}height/{g}-{a}-{m}-{w}-{h}.target.gz"))
    for g in v["gender"]:
        for a in v["age"]:
            if a in ("newborn", "baby"):
                continue
            for m in v["muscle"]:
                for w in v["weight"]:
                    for p in v["proportions"]:
                        keys.append(((g, a, m, w, p), f"{md}proportions/{g}-{a}-{m}-{w}-{p}.target.gz"))
    for a in v["age"]:
        for m in v["muscle"]:
            for w in v["weight"]:
                for c in v["cupsize"]:
                    for f in v["firmness"]:
                        rel = f"data/mpfb2/targets/breast/female-{a}-{m}-{w}-{c}-{f}.target.gz"
                        if src.exists(rel):
                            keys.append((("female", a, m, w, c, f), rel))
    return keys


def interpolation(value, anchors):
    """anny's `linear_interpolation_coefficients` without extrapolation (clamped)."""
    anchors = np.asarray(anchors, dtype=np.float64)
    value = min(max(value, anchors[0]), anchors[-1])
    i = int(np.clip(np.searchsorted(anchors, value, side="left"), 1, len(anchors) - 1))
    alpha = (value - anchors[i - 1]) / (anchors[i] - anchors[i - 1])
    out = np.zeros(len(anchors))
    out[i - 1], out[i] = 1.0 - alpha, alpha
    return out


def variation_weights(phenotype):
    """Each variation label's weight for a phenotype dict (every feature defaults to 0.5)."""
    w = {}
    for feature, labels in VARIATIONS.items():
        if feature == "race":
            continue
        anchors = np.linspace(-1.0 / 3.0, 1.0, 5) if feature == "age" else np.linspace(0.0, 1.0, len(labels))
        w.update(zip(labels, interpolation(phenotype.get(feature, 0.5), anchors)))
    race = np.array([phenotype.get(r, 0.5) for r in VARIATIONS["race"]])
    w.update(zip(VARIATIONS["race"], race / race.sum()))
    return w


def phenotype_offsets(src, keys, count, phenotypes, cache):
    """anny's rest offsets (count, 3) for each phenotype dict: sum of weight x blend shape."""
    out = [np.zeros((count, 3)) for _ in phenotypes]
    for labels, rel in keys:
        ws = [float(np.prod([variation_weights(p)[x] for x in labels])) for p in phenotypes]
        if not any(ws):
            continue
        # The newborn shapes are scaled baby shapes in anny; none is reached around 0.5.
        assert "newborn" not in labels, rel
        if rel not in cache:
            cache[rel] = load_target(src, rel, count)
        for o, w in zip(out, ws):
            o += w * cache[rel]
    return out


def rig_order(rig):
    """Bone labels depth-first from the root, children in file order (anny's load_rig)."""
    roots = [b for b, d in rig.items() if not d.get("parent")]
    if len(roots) != 1:
        raise SystemExit(f"the rig has {len(roots)} roots")
    labels, parents = [], []

    def visit(label, parent):
        me = len(labels)
        labels.append(label)
        parents.append(parent)
        for b, d in rig.items():
            if b not in labels and d.get("parent") == label:
                visit(b, me)

    visit(roots[0], -1)
    return labels, parents


def head_vertices(groups, spec):
    """The vertex indices whose mean is a bone head (anny's `_get_coordinates_regressor`)."""
    if spec["strategy"] == "VERTEX":
        return [spec["vertex_index"]]
    if spec["strategy"] == "CUBE":
        return sorted({i for f in groups[spec["cube_name"]] for i in f})
    if spec["strategy"] == "MEAN":
        return list(spec["vertex_indices"])
    raise SystemExit(f"unknown joint strategy {spec['strategy']}")


def closest_points(points, tri):
    """For each point, the closest point on triangles tri (T, 3, 3): (triangle, barycentric
    coordinates (3,), distance). Ericson's region tests, vectorised over triangles."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    ab, ac = b - a, c - a
    best_t = np.zeros(len(points), dtype=np.int64)
    best_bc = np.zeros((len(points), 3))
    best_d = np.full(len(points), np.inf)
    for i, p in enumerate(points):
        ap, bp, cp = p - a, p - b, p - c
        d1, d2 = (ab * ap).sum(1), (ac * ap).sum(1)
        d3, d4 = (ab * bp).sum(1), (ac * bp).sum(1)
        d5, d6 = (ab * cp).sum(1), (ac * cp).sum(1)
        va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
        with np.errstate(divide="ignore", invalid="ignore"):
            denom = 1.0 / (va + vb + vc)
            v, w = vb * denom, vc * denom
            bc = np.stack([1 - v - w, v, w], 1)  # interior
            e_ab = d1 / (d1 - d3)
            e_ac = d2 / (d2 - d6)
            e_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        regions = [
            ((d1 <= 0) & (d2 <= 0), lambda: [1, 0, 0]),
            ((d3 >= 0) & (d4 <= d3), lambda: [0, 1, 0]),
            ((d6 >= 0) & (d5 <= d6), lambda: [0, 0, 1]),
        ]
        done = np.zeros(len(tri), dtype=bool)
        for mask, val in regions:
            m = mask & ~done
            bc[m] = val()
            done |= m
        m = (vc <= 0) & (d1 >= 0) & (d3 <= 0) & ~done
        bc[m] = np.stack([1 - e_ab[m], e_ab[m], np.zeros(m.sum())], 1)
        done |= m
        m = (vb <= 0) & (d2 >= 0) & (d6 <= 0) & ~done
        bc[m] = np.stack([1 - e_ac[m], np.zeros(m.sum()), e_ac[m]], 1)
        done |= m
        m = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0) & ~done
        bc[m] = np.stack([np.zeros(m.sum()), 1 - e_bc[m], e_bc[m]], 1)
        q = bc[:, :1] * a + bc[:, 1:2] * b + bc[:, 2:] * c
        d = np.linalg.norm(q - p, axis=1)
        t = int(np.argmin(d))
        best_t[i], best_bc[i], best_d[i] = t, bc[t], d[t]
    return best_t, best_bc, best_d


def fit_regressor(heads, head_dirs, template, dirs):
    """Rows (J, V) on a mesh whose every row sums to 1 and maps template -> heads and each
    direction dirs[..., k] -> head_dirs[..., k]: the closest REGRESSOR_SUPPORT vertices,
    inverse-distance start weights, least-squares corrected. Returns (rows, max residual)."""
    j, v = len(heads), len(template)
    out = np.zeros((j, v))
    worst = 0.0
    for ji in range(j):
        dist = np.linalg.norm(template - heads[ji], axis=1)
        idx = np.argsort(dist)[:REGRESSOR_SUPPORT]
        w0 = 1.0 / (dist[idx] + 1e-3)
        w0 /= w0.sum()
        rows = [template[idx].T] + [dirs[idx, :, k].T for k in range(dirs.shape[2])] + [np.ones((1, len(idx)))]
        a = np.concatenate(rows, 0)
        b = np.concatenate([heads[ji]] + [head_dirs[ji, :, k] for k in range(dirs.shape[2])] + [[1.0]])
        delta, *_ = np.linalg.lstsq(a, b - a @ w0, rcond=1e-12)
        w = w0 + delta
        worst = max(worst, float(np.abs(a @ w - b).max()))
        out[ji, idx] = w
    return out, worst


def convert(src_path, mesh="simplified", rig_name="anny"):
    src = Source(src_path)
    base_v, groups = load_obj(src.read("data/mpfb2/3dobjs/base.obj").decode())
    base_v = base_v @ WORLD.T
    n = len(base_v)

    # The rest body: anny's default phenotype, and its linearisation.
    keys = blend_shape_keys(src)
    points = [{}]
    for label in SHAPE_LABELS:
        points += [{label: 0.5 + STEP}, {label: 0.5 - STEP}]
    offsets = phenotype_offsets(src, keys, n, points, cache={})
    template = base_v + offsets[0]
    shapedirs = np.stack([(offsets[1 + 2 * k] - offsets[2 + 2 * k]) / (2 * STEP) for k in range(len(SHAPE_LABELS))], 2)

    # Rig: order, removals, weights, heads.
    rig = json.loads(src.read("data/mpfb2/rigs/standard/rig.default.json"))
    rig = rig.get("bones", rig)
    labels, parents = rig_order(rig)
    weight_data = json.loads(src.read("data/mpfb2/rigs/standard/weights.default.json"))["weights"]
    dense = np.zeros((n, len(labels)))
    for bi, label in enumerate(labels):
        for vi, w in weight_data.get(label, []):
            dense[vi, bi] += w
    if (dense.sum(1) <= 0).any():
        raise SystemExit(f"{int((dense.sum(1) <= 0).sum())} vertices have no skinning weight")
    dense /= dense.sum(1, keepdims=True)
    regressor = np.zeros((len(labels), n))
    for bi, label in enumerate(labels):
        # anny's cached bone orientations realign the root with the pelvis: its head is then
        # its tail (the joint-pelvis cube, spine05's head).
        spec = rig[label]["tail"] if bi == 0 and rig_name == "anny" else rig[label]["head"]
        idx = head_vertices(groups, spec)
        regressor[bi, idx] += 1.0 / len(idx)
    removed = set() if rig_name == "makehuman" else TONGUE | BREASTS | FACIAL_EXPRESSION | ZERO_WEIGHT
    kept = [i for i, label in enumerate(labels) if label not in removed]
    if labels[0] in removed:
        raise SystemExit("the root cannot be removed")

    def kept_ancestor(i):
        while i not in kept:
            i = parents[i]
        return i

    new_index = {old: new for new, old in enumerate(kept)}
    weights = np.zeros((n, len(kept)))
    for old in range(len(labels)):
        weights[:, new_index[kept_ancestor(old)]] += dense[:, old]
    new_parents = [-1] + [new_index[kept_ancestor(parents[old])] for old in kept[1:]]
    labels = [labels[i] for i in kept]
    regressor = regressor[kept]

    # Faces: anny's default topology (body, eyes, tongue, nudity edits), triangulated.
    faces = groups["body"] + groups["helper-l-eye"] + groups["helper-r-eye"] + groups["helper-tongue"]
    drop = set(NUDITY_DROP)
    faces = [f for f in faces if not drop.intersection(f)] + NUDITY_CAPS
    faces = triangulate(base_v, faces)

    heads = regressor @ template
    head_dirs = np.einsum("jv,vkl->jkl", regressor, shapedirs)
    residual = 0.0
    if mesh == "simplified":
        sv, sgroups = load_obj(src.read(SIMPLIFIED_TOPOLOGY).decode())
        sv = sv @ rot_x(90.0).T
        sfaces = triangulate(sv, [f for g in sgroups.values() for f in g])
        tri_index, bary, dist = closest_points(sv, base_v[faces])
        if dist.max() > 1.5e-2:
            raise SystemExit(f"a simplified vertex is {dist.max():.3g} m from anny's surface")
        ref = faces[tri_index]  # (Vs, 3) reference vertices
        interp = lambda x: np.einsum("vk,vk...->v...", bary, x[ref])  # noqa: E731
        template, shapedirs, weights = interp(template), interp(shapedirs), interp(weights)
        weights /= weights.sum(1, keepdims=True)
        regressor, residual = fit_regressor(heads, head_dirs, template, shapedirs)
        faces = sfaces
        print(f"projection: max distance {dist.max():.3g} m; regressor residual {residual:.3g} m", file=sys.stderr)

    out = {
        "v_template": template.astype(np.float32),
        "shapedirs": shapedirs.astype(np.float32),
        "J_regressor": regressor.astype(np.float32),
        "weights": weights.astype(np.float32),
        "parents": np.array(new_parents, dtype=np.int32),
        "faces": faces.astype(np.int32),
    }
    meta = {
        "source": f"anny {ANNY_VERSION} (PyPI), MakeHuman/MPFB2 assets CC0 1.0, code Apache-2.0",
        "converter": "tools/convert_anny.py",
        "mesh": mesh,
        "rig": rig_name,
        "bone_labels": json.dumps(labels),
        "shape_labels": json.dumps(SHAPE_LABELS),
        "shape_linearisation": f"central differences over +-{STEP:.6f} around 0.5",
        "regressor_residual_m": f"{residual:.3g}",
        "files_sha256": json.dumps({k: v for k, v in sorted(src.read_files.items()) if not k.endswith(".target.gz")}),
        "targets_sha256": hashlib.sha256("".join(
            f"{k}:{v}\n" for k, v in sorted(src.read_files.items()) if k.endswith(".target.gz")).encode()).hexdigest(),
    }
    return out, meta


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("src", help="the anny wheel (.whl) or its unpacked anny/ package directory")
    ap.add_argument("dst", help="output .safetensors")
    ap.add_argument("--mesh", choices=["full", "simplified"], default="simplified",
                    help="full: MakeHuman's 19,158-vertex base mesh; simplified: anny's 1,229-vertex topology")
    ap.add_argument("--rig", choices=["anny", "makehuman"], default="anny",
                    help="anny: anny's default 104 bones; makehuman: all 163 bones of the default rig")
    args = ap.parse_args()
    out, meta = convert(args.src, args.mesh, args.rig)
    save_file({k: np.ascontiguousarray(a) for k, a in out.items()}, args.dst, metadata=meta)
    size = os.path.getsize(args.dst)
    print(f"{args.dst}: {size / 1e6:.2f} MB, " + ", ".join(f"{k} {tuple(a.shape)}" for k, a in out.items()),
          file=sys.stderr)


if __name__ == "__main__":
    main()
