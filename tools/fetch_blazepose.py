"""Fetch MediaPipe BlazePose's .tflite models from the npm package `@mediapipe/pose`.

    python tools/fetch_blazepose.py                      # npm pack @mediapipe/pose@0.5 -> target/blazepose/
    python tools/fetch_blazepose.py --tarball pose.tgz   # offline: use a tarball you already have
    python tools/fetch_blazepose.py --registry URL       # no npm client: download with urllib

Why npm: the package is the one public source of the BlazePose GHUM models reachable from
the project's machines (Apache-2.0, see package.json). It holds three landmark models
(`pose_landmark_{lite,full,heavy}.tflite`) as plain files, while the person detector
(`pose_detection.tflite`) lives inside `pose_solution_packed_assets.data`, an emscripten
file package: its loader `pose_solution_packed_assets_loader.js` ends with
`loadPackage({"files": [{"filename": ..., "start": ..., "end": ...}], ...})`, the byte
ranges of each packed file. This script reads that list and cuts the files out.

Writes into --out (default target/blazepose, which git ignores):
  pose_landmark_lite.tflite, pose_landmark_full.tflite, pose_landmark_heavy.tflite,
  pose_detection.tflite (and any other file the data package lists, under its base name),
  package.json, README.md (the package's own), and manifest.json: the package name and exact
  version, the tarball's sha256 (and the registry's sha1/integrity when known), and the
  sha256 and size of every extracted file.

Standard library only. The default path needs the `npm` client; --registry and --tarball do not.
"""
import argparse
import base64
import hashlib
import io
import json
import os
import re
import shutil
import subprocess
import sys
import tarfile
import tempfile
import urllib.error
import urllib.parse
import urllib.request

PACKAGE = "@mediapipe/pose"
LANDMARK_MODELS = ["pose_landmark_lite.tflite", "pose_landmark_full.tflite", "pose_landmark_heavy.tflite"]
DATA_FILE = "pose_solution_packed_assets.data"
LOADER_FILE = "pose_solution_packed_assets_loader.js"
DETECTOR = "pose_detection.tflite"
REPO_ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))


def fail(msg):
    print(f"fetch_blazepose: error: {msg}", file=sys.stderr)
    sys.exit(1)


def sha256(data):
    return hashlib.sha256(data).hexdigest()


def npm_pack(spec, workdir):
    """`npm pack SPEC` into workdir; returns the tarball path (npm resolves the version range)."""
    if shutil.which("npm") is None:
        fail("npm is not installed; pass --tarball PATH (a downloaded package tarball) or --registry URL")
    try:
        r = subprocess.run(["npm", "pack", spec, "--json"], cwd=workdir, capture_output=True, text=True, timeout=600)
    except subprocess.TimeoutExpired:
        fail(f"`npm pack {spec}` timed out (offline or registry unreachable?)")
    if r.returncode != 0:
        fail(f"`npm pack {spec}` failed (offline or registry unreachable?):\n{r.stderr.strip()[-2000:]}")
    try:
        name = json.loads(r.stdout)[0]["filename"]
    except (ValueError, KeyError, IndexError):
        tgz = [f for f in os.listdir(workdir) if f.endswith(".tgz")]
        if len(tgz) != 1:
            fail(f"could not find the tarball written by `npm pack`; output was:\n{r.stdout}")
        name = tgz[0]
    # npm < 9 names scoped tarballs "mediapipe-pose-X.tgz"; some versions report "@mediapipe/pose-X.tgz".
    path = os.path.join(workdir, name)
    if not os.path.exists(path):
        path = os.path.join(workdir, name.lstrip("@").replace("/", "-"))
    if not os.path.exists(path):
        fail(f"`npm pack` reported {name} but no such file is in {workdir}")
    return path


def _version_key(v):
    return [int(p) if p.isdigit() else -1 for p in re.split(r"[.+-]", v)]


def registry_download(registry, spec_version, workdir):
    """Resolve SPEC_VERSION (an exact version or a prefix like '0.5') against the registry's
    package document and download the tarball with urllib; checks the registry's integrity."""
    base = registry.rstrip("/") + "/"
    url = base + urllib.parse.quote(PACKAGE, safe="@")
    try:
        with urllib.request.urlopen(url, timeout=60) as f:
            doc = json.load(f)
    except (urllib.error.URLError, OSError, ValueError) as e:
        fail(f"cannot read the package document {url} (offline?): {e}")
    versions = sorted((v for v in doc.get("versions", {}) if v == spec_version or v.startswith(spec_version + ".")),
                      key=_version_key)
    if not versions:
        fail(f"no version of {PACKAGE} matches {spec_version!r}; known: {sorted(doc.get('versions', {}))}")
    ver = versions[-1]
    dist = doc["versions"][ver]["dist"]
    try:
        with urllib.request.urlopen(dist["tarball"], timeout=600) as f:
            data = f.read()
    except (urllib.error.URLError, OSError) as e:
        fail(f"cannot download {dist['tarball']} (offline?): {e}")
    if "integrity" in dist and dist["integrity"].startswith("sha512-"):
        want = base64.b64decode(dist["integrity"][7:])
        if hashlib.sha512(data).digest() != want:
            fail(f"tarball integrity mismatch for {PACKAGE}@{ver}")
    elif "shasum" in dist and hashlib.sha1(data).hexdigest() != dist["shasum"]:
        fail(f"tarball sha1 mismatch for {PACKAGE}@{ver}")
    path = os.path.join(workdir, f"mediapipe-pose-{ver}.tgz")
    with open(path, "wb") as f:
        f.write(data)
    return path


def parse_loader(js):
    """The emscripten file-package list: [{'filename', 'start', 'end'}, ...] from the loader JS."""
    m = re.search(r"loadPackage\((\{.*?\})\);?\s*$", js, re.S | re.M)
    if not m:
        m = re.search(r"loadPackage\((\{\s*\"files\".*?\})\)", js, re.S)
    if not m:
        fail(f"{LOADER_FILE}: no `loadPackage({{\"files\": [...]}})` call found; the loader format changed")
    try:
        meta = json.loads(m.group(1))
        files = meta["files"]
        for e in files:
            int(e["start"]), int(e["end"]), str(e["filename"])
    except (ValueError, KeyError, TypeError) as e:
        fail(f"{LOADER_FILE}: cannot parse the file list: {e}")
    return meta


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", default="0.5", help="package version or version prefix (default 0.5, i.e. the newest 0.5.x)")
    ap.add_argument("--out", default=os.path.join(REPO_ROOT, "target", "blazepose"), help="output folder (default target/blazepose)")
    ap.add_argument("--tarball", help="use this package tarball (.tgz) instead of fetching one")
    ap.add_argument("--registry", help="download with urllib from this npm registry URL instead of running `npm pack`")
    ap.add_argument("--keep-tarball", action="store_true", help="also copy the package tarball into --out")
    args = ap.parse_args()

    os.makedirs(args.out, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        if args.tarball:
            tgz = args.tarball
            if not os.path.exists(tgz):
                fail(f"no such tarball: {tgz}")
        elif args.registry:
            tgz = registry_download(args.registry, args.version, tmp)
        else:
            print(f"npm pack {PACKAGE}@{args.version} ...")
            tgz = npm_pack(f"{PACKAGE}@{args.version}", tmp)
        with open(tgz, "rb") as f:
            tar_bytes = f.read()
        if args.keep_tarball:
            shutil.copy(tgz, os.path.join(args.out, os.path.basename(tgz)))

    try:
        tar = tarfile.open(fileobj=io.BytesIO(tar_bytes), mode="r:gz")
        members = {m.name.split("/", 1)[-1]: m for m in tar.getmembers() if m.isfile()}
    except (tarfile.TarError, OSError) as e:
        fail(f"not a readable .tgz package: {e}")

    def read(name):
        if name not in members:
            fail(f"the package has no {name} (it has: {sorted(members)})")
        return tar.extractfile(members[name]).read()

    pkg = json.loads(read("package.json"))
    if pkg.get("name") != PACKAGE:
        fail(f"tarball is {pkg.get('name')!r}, not {PACKAGE}")
    print(f"{PACKAGE}@{pkg['version']} (licence field: {pkg.get('license')})")

    files = {}

    def write(name, data, source):
        with open(os.path.join(args.out, name), "wb") as f:
            f.write(data)
        files[name] = {"sha256": sha256(data), "bytes": len(data), "source": source}
        print(f"  {name:32s} {len(data):>10d} B  sha256 {files[name]['sha256']}")

    for name in LANDMARK_MODELS:
        write(name, read(name), f"package/{name}")
    for name in ("package.json", "README.md", "LICENSE", "LICENSE.md", "LICENSE.txt"):
        if name in members:
            write(name, read(name), f"package/{name}")

    data = read(DATA_FILE)
    meta = parse_loader(read(LOADER_FILE).decode("utf-8", "replace"))
    if "remote_package_size" in meta and int(meta["remote_package_size"]) != len(data):
        fail(f"{DATA_FILE} is {len(data)} bytes, the loader expects {meta['remote_package_size']}")
    for e in meta["files"]:
        start, end, packed = int(e["start"]), int(e["end"]), e["filename"]
        if not 0 <= start <= end <= len(data):
            fail(f"{packed}: range {start}..{end} is outside {DATA_FILE} ({len(data)} bytes)")
        write(os.path.basename(packed), data[start:end], f"package/{DATA_FILE}[{start}:{end}] ({packed})")
    if DETECTOR not in files:
        fail(f"{DATA_FILE} lists no {DETECTOR} (it lists {[e['filename'] for e in meta['files']]})")
    for name in list(files):
        if name.endswith(".tflite") and read_magic(os.path.join(args.out, name)) != b"TFL3":
            fail(f"{name} is not a TFLite flatbuffer (no TFL3 identifier)")

    manifest = {
        "package": PACKAGE,
        "version": pkg["version"],
        "license": pkg.get("license"),
        "tarball_sha256": sha256(tar_bytes),
        "tarball_bytes": len(tar_bytes),
        "files": files,
    }
    with open(os.path.join(args.out, "manifest.json"), "w") as f:
        json.dump(manifest, f, indent=2)
        f.write("\n")
    print(f"wrote {len(files)} files and manifest.json to {args.out}")


def read_magic(path):
    with open(path, "rb") as f:
        return f.read(8)[4:8]


if __name__ == "__main__":
    main()
