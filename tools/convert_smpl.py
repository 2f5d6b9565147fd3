"""Convert an official SMPL model file (.pkl or .npz) into posefuse's .safetensors layout.

    python tools/convert_smpl.py SMPL_NEUTRAL.pkl smpl_neutral.safetensors
    python tools/convert_smpl.py basicmodel_m_lbs_10_207_0_v1.1.0.pkl smpl_male.safetensors \
        --extra-regressor J_regressor_h36m.npy

Output keys: v_template (V, 3), shapedirs (V, 3, B), posedirs (V, 3, 207), J_regressor (J, V)
dense, weights (V, J), parents (J,) int32 with root -1, faces (F, 3) int32, and with
--extra-regressor J_regressor_extra (J', V) (e.g. SPIN's 17 x 6890 H36M regressor).

SMPL's pickles hold chumpy arrays and a scipy.sparse regressor. Neither package is needed:
those classes are unpickled into plain stand-ins and densified here, so only numpy and
safetensors are required. SMPL may not be redistributed: download the files yourself from
https://smpl.is.tue.mpg.de (registration required) and keep the converted file private.
"""
import argparse
import pickle
import sys

import numpy as np
from safetensors.numpy import save_file


class _Stub:
    """Whatever chumpy / scipy.sparse object was pickled: keeps its state for _dense()."""

    def __init__(self, *args, **kwargs):
        self._args = args

    def __setstate__(self, state):
        if isinstance(state, tuple) and len(state) == 2 and isinstance(state[1], dict):
            state = state[1]
        if isinstance(state, dict):
            self.__dict__.update(state)
        else:
            self._state = state


class _Unpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if module.startswith("chumpy") or module.startswith("scipy"):
            return type(name, (_Stub,), {"_module": module})
        return super().find_class(module, name)


def _dense(value, key):
    if isinstance(value, np.ndarray):
        return value
    if isinstance(value, _Stub):
        d = value.__dict__
        if {"data", "indices", "indptr"} <= d.keys():  # scipy csc/csr
            shape = d.get("_shape") or d.get("shape")
            rows, cols = shape
            out = np.zeros(shape, dtype=np.float64)
            csc = "csc" in type(value).__name__.lower() or "csc" in getattr(value, "_module", "")
            indptr, indices, data = (np.asarray(d[k]) for k in ("indptr", "indices", "data"))
            for major in range(len(indptr) - 1):
                for p in range(indptr[major], indptr[major + 1]):
                    if csc:
                        out[indices[p], major] = data[p]
                    else:
                        out[major, indices[p]] = data[p]
            return out
        for attr in ("x", "_x", "r"):  # chumpy Ch keeps its value in x
            if attr in d:
                return np.asarray(d[attr])
    try:
        return np.asarray(value)
    except Exception as e:  # noqa: BLE001
        raise SystemExit(f"{key}: cannot turn a {type(value).__name__} into an array ({e})")


def load(path):
    if path.endswith(".npz"):
        z = np.load(path, allow_pickle=True)
        return {k: z[k] for k in z.files}
    with open(path, "rb") as f:
        return _Unpickler(f, encoding="latin1").load()


def convert(src, extra_regressor=None):
    m = load(src)
    need = ["v_template", "shapedirs", "posedirs", "J_regressor", "weights", "kintree_table", "f"]
    missing = [k for k in need if k not in m]
    if missing:
        raise SystemExit(f"{src}: not an SMPL model file: missing {', '.join(missing)} (has {', '.join(sorted(m))})")
    out = {k: _dense(m[k], k).astype(np.float32) for k in ["v_template", "shapedirs", "posedirs", "J_regressor", "weights"]}
    v = out["v_template"].shape[0]
    j = out["J_regressor"].shape[0]
    if out["posedirs"].shape != (v, 3, 9 * (j - 1)) or out["weights"].shape != (v, j) or out["shapedirs"].shape[:2] != (v, 3):
        raise SystemExit(f"{src}: inconsistent shapes: " + ", ".join(f"{k} {tuple(a.shape)}" for k, a in out.items()))
    kintree = _dense(m["kintree_table"], "kintree_table").astype(np.int64)
    parents = kintree[0].copy()
    parents[0] = -1  # the root's entry is 4294967295 in the official files
    out["parents"] = parents.astype(np.int32)
    out["faces"] = _dense(m["f"], "f").astype(np.int32)
    if extra_regressor:
        extra = np.load(extra_regressor).astype(np.float32)
        if extra.ndim != 2 or extra.shape[1] != v:
            raise SystemExit(f"{extra_regressor}: expected (J', {v}), found {extra.shape}")
        out["J_regressor_extra"] = extra
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("src", help="SMPL .pkl or .npz")
    ap.add_argument("dst", help="output .safetensors")
    ap.add_argument("--extra-regressor", help=".npy (J', V) regressor, e.g. J_regressor_h36m.npy")
    args = ap.parse_args()
    out = convert(args.src, args.extra_regressor)
    save_file({k: np.ascontiguousarray(a) for k, a in out.items()}, args.dst, metadata={"source": args.src.split("/")[-1]})
    print(f"{args.dst}: " + ", ".join(f"{k} {tuple(a.shape)}" for k, a in out.items()), file=sys.stderr)


if __name__ == "__main__":
    main()
