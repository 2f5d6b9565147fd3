"""Runs the released `mediapipe` wheel (legacy `mp.solutions.pose`) on a set of images and dumps
what it produces, including internal streams the Python API hides. Run by blazepose_ref.py /
gen_blazepose.py in a subprocess, in the mediapipe venv (mediapipe 0.10.21, numpy 1.26):

    python tools/ref/mp_wheel_capture.py IN_DIR OUT_DIR

IN_DIR holds `{case}.npy` (H x W x 3 uint8 RGB) and, optionally, `crops.json`: a list of
{"name", "image", "size", "range": [lo, hi], "border": "zero"|"replicate", "rect": null |
[x_center, y_center, width, height, rotation]} asking for the float tensor that the wheel's own
ImageToTensorCalculator makes (tensors go out through TensorsToFloatsCalculator, the only way to
read a Tensor from Python).

For each case OUT_DIR gets `{case}.json` (detections before and after NMS / letterbox removal,
ROI, raw and refined ROI landmarks, presence score, projected landmarks, world landmarks, i.e.
every stream below that had a packet) plus `{case}.roi_mask.npy` and `{case}.mask.npy`; for each
crop `{name}.crop.npy` (float32, size x size x 3).

How the hidden streams are reached: `Pose()` builds its graph from the expanded (canonical)
config, whose stream names carry their subgraph prefixes; CalculatorGraph is wrapped so that the
extra streams are observed before the run starts. Everything else is the stock solution, with
`static_image_mode=True, model_complexity=0, enable_segmentation=True`.

The wheel ships no pose_landmark_lite.tflite (it downloads it on first use); the caller points
PYTHONPATH at a copy of the package that has it (see blazepose_ref.wheel_env).
"""
import json
import os
import sys

import numpy as np
import mediapipe as mp
from mediapipe.framework import calculator_pb2
from mediapipe.framework.formats import landmark_pb2, rect_pb2
from mediapipe.python import packet_creator, packet_getter, solution_base
from mediapipe.python._framework_bindings import calculator_graph as _cg
from mediapipe.python._framework_bindings import image_frame

P = "poselandmarkbyroicpu__"
T = P + "tensorstoposelandmarksandsegmentation__"
EXTRA = {
    # name in the dump: (stream, kind)
    "unfiltered_detections": ("posedetectioncpu__unfiltered_detections", "detections"),
    "nms_detections": ("posedetectioncpu__filtered_detections", "detections"),
    "detections": ("pose_detections", "detections"),
    "roi": ("pose_rect_from_detection", "rect"),
    "raw_landmarks": (T + "raw_landmarks", "nlm"),
    "refined_landmarks": (T + "all_landmarks", "nlm"),
    "presence_score": (T + "pose_presence_score", "float"),
    "roi_world_landmarks_39": (T + "all_world_landmarks", "lm"),
    "landmarks_33": ("unfiltered_pose_landmarks", "nlm"),
    "aux_landmarks": ("unfiltered_auxiliary_landmarks", "nlm"),
    "world_landmarks_33": ("unfiltered_world_landmarks", "lm"),
    "roi_mask": (P + "roi_segmentation_mask", "image"),
}


def det_to_dict(d):
    bb = d.location_data.relative_bounding_box
    return {"score": list(d.score), "box": [bb.xmin, bb.ymin, bb.width, bb.height],
            "keypoints": [[k.x, k.y] for k in d.location_data.relative_keypoints]}


def nlm_to_list(lst):
    return [[l.x, l.y, l.z, l.visibility, l.presence, l.HasField("visibility"), l.HasField("presence")]
            for l in lst.landmark]


def decode(kind, pkt):
    if kind == "detections":
        return [det_to_dict(d) for d in packet_getter.get_proto_list(pkt)]
    if kind == "rect":
        r = packet_getter.get_proto(pkt)
        return [r.x_center, r.y_center, r.width, r.height, r.rotation]
    if kind in ("nlm", "lm"):
        return nlm_to_list(packet_getter.get_proto(pkt))
    if kind == "float":
        return packet_getter.get_float(pkt)
    if kind == "image":
        return np.array(packet_getter.get_image(pkt).numpy_view(), dtype=np.float32)
    raise ValueError(kind)


class _GraphShim:
    """Stands in for the bindings module inside solution_base: same CalculatorGraph, plus observers."""

    def __init__(self, sink):
        self.sink = sink

    def CalculatorGraph(self, **kw):  # noqa: N802 (mirrors the binding's name)
        g = _cg.CalculatorGraph(**kw)
        for name, (stream, kind) in EXTRA.items():
            def cb(_s, pkt, name=name, kind=kind):
                if not pkt.is_empty():
                    self.sink[name] = decode(kind, pkt)
            g.observe_output_stream(stream, cb, True)
        return g


def run_pose(images, out_dir):
    sink = {}
    solution_base.calculator_graph = _GraphShim(sink)
    try:
        pose = mp.solutions.pose.Pose(static_image_mode=True, model_complexity=0,
                                      enable_segmentation=True)
    finally:
        solution_base.calculator_graph = _cg
    for case, img in images.items():
        sink.clear()
        res = pose.process(img)
        out = {k: v for k, v in sink.items() if not isinstance(v, np.ndarray)}
        out["pose_landmarks"] = None if res.pose_landmarks is None else nlm_to_list(res.pose_landmarks)
        out["pose_world_landmarks"] = (None if res.pose_world_landmarks is None
                                       else nlm_to_list(res.pose_world_landmarks))
        if res.segmentation_mask is not None:
            np.save(os.path.join(out_dir, f"{case}.mask.npy"), np.asarray(res.segmentation_mask, np.float32))
        if "roi_mask" in sink:
            np.save(os.path.join(out_dir, f"{case}.roi_mask.npy"), sink["roi_mask"])
        with open(os.path.join(out_dir, f"{case}.json"), "w") as f:
            json.dump(out, f)
    pose.close()


def run_crops(images, crops, out_dir):
    """One ImageToTensorCalculator per request, its tensor read back through TensorsToFloats."""
    for c in crops:
        has_rect = c["rect"] is not None
        cfg = calculator_pb2.CalculatorGraphConfig()
        cfg.input_stream.append("image")
        if has_rect:
            cfg.input_stream.append("roi")
        node = cfg.node.add()
        node.calculator = "ImageToTensorCalculator"
        node.input_stream.append("IMAGE:image")
        if has_rect:
            node.input_stream.append("NORM_RECT:roi")
        node.output_stream.append("TENSORS:tensors")
        from mediapipe.calculators.tensor import image_to_tensor_calculator_pb2 as itt
        opt = itt.ImageToTensorCalculatorOptions()
        opt.output_tensor_width = c["size"]
        opt.output_tensor_height = c["size"]
        opt.keep_aspect_ratio = True
        opt.output_tensor_float_range.min = c["range"][0]
        opt.output_tensor_float_range.max = c["range"][1]
        if c["border"] == "zero":
            opt.border_mode = itt.ImageToTensorCalculatorOptions.BORDER_ZERO
        node.options.Extensions[itt.ImageToTensorCalculatorOptions.ext].CopyFrom(opt)
        n2 = cfg.node.add()
        n2.calculator = "TensorsToFloatsCalculator"
        n2.input_stream.append("TENSORS:tensors")
        n2.output_stream.append("FLOATS:floats")
        cfg.output_stream.append("floats")
        g = _cg.CalculatorGraph(graph_config=cfg)
        got = {}
        g.observe_output_stream("floats", lambda s, p: got.__setitem__("v", packet_getter.get_float_list(p)))
        g.start_run()
        img = images[c["image"]]
        g.add_packet_to_input_stream(
            "image", packet_creator.create_image_frame(image_format=image_frame.ImageFormat.SRGB,
                                                      data=img).at(0))
        if has_rect:
            r = rect_pb2.NormalizedRect(x_center=c["rect"][0], y_center=c["rect"][1], width=c["rect"][2],
                                        height=c["rect"][3], rotation=c["rect"][4])
            g.add_packet_to_input_stream("roi", packet_creator.create_proto(r).at(0))
        g.close()
        arr = np.asarray(got["v"], np.float32).reshape(c["size"], c["size"], 3)
        np.save(os.path.join(out_dir, f"{c['name']}.crop.npy"), arr)


def main():
    in_dir, out_dir = sys.argv[1], sys.argv[2]
    os.makedirs(out_dir, exist_ok=True)
    images = {f[:-4]: np.load(os.path.join(in_dir, f)) for f in sorted(os.listdir(in_dir)) if f.endswith(".npy")}
    run_pose(images, out_dir)
    crops_path = os.path.join(in_dir, "crops.json")
    if os.path.exists(crops_path):
        with open(crops_path) as f:
            run_crops(images, json.load(f), out_dir)
    with open(os.path.join(out_dir, "versions.json"), "w") as f:
        json.dump({"mediapipe": mp.__version__, "numpy": np.__version__}, f)


if __name__ == "__main__":
    main()
