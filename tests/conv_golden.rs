//! The convolution family against torch.nn.functional (tools/ref/gen_conv.py): conv2d and
//! conv3d (strides, per-axis padding, dilation, groups, depthwise, fused ReLU, tail channel
//! blocks), transposed convolutions (k4 s2 p1, k2f s f p f/2 for f = 4, 8, groups with output
//! padding), max/avg pooling, global average pooling, squeeze-excitation, bilinear upsampling
//! (both corner conventions) and batch norm, each through the subgroup kernels (8-lane
//! devices) and the portable ones. Tolerance: relative L2 below 1e-4 on each.

mod common;

use posefuse::engine::{CompileOptions, CompiledGraph, ConvOptions, Graph, GraphError, UnaryOp, Value, Weights};

fn axes(v: &serde_json::Value, rank: usize, fill: usize) -> [usize; 3] {
    let list: Vec<usize> = match v {
        serde_json::Value::Array(a) => a.iter().map(|x| x.as_u64().unwrap() as usize).collect(),
        n => vec![n.as_u64().unwrap() as usize; rank],
    };
    if rank == 2 {
        [fill, list[0], list[1]]
    } else {
        [list[0], list[1], list[2]]
    }
}

fn list(v: &serde_json::Value) -> Vec<usize> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as usize)
        .collect()
}

fn run_case(fx: &Weights, case: &str, p: &serde_json::Value) {
    let names: Vec<String> = fx
        .keys()
        .filter_map(|k| k.strip_prefix(&format!("{case}.")).map(str::to_string))
        .filter(|k| k != "out")
        .collect();
    let mut g = Graph::new();
    let mut data = Vec::new();
    let mut v = std::collections::HashMap::<String, Value>::new();
    for n in &names {
        let (shape, d) = fx.f32(&format!("{case}.{n}")).unwrap();
        v.insert(n.clone(), g.input(n, &shape).unwrap());
        data.push((n.clone(), d));
    }
    let x = v["x"];
    let rank = g.shape(x).len() - 2;
    let op = p["op"].as_str().unwrap();
    let y = match op {
        "conv" | "conv_transpose" => {
            let options = ConvOptions {
                stride: axes(&p["stride"], rank, 1),
                padding: axes(&p["padding"], rank, 0),
                dilation: axes(p.get("dilation").unwrap_or(&serde_json::json!(1)), rank, 1),
                groups: p["groups"].as_u64().unwrap() as usize,
                output_padding: axes(p.get("output_padding").unwrap_or(&serde_json::json!(0)), rank, 0),
                padding_end: axes(p.get("padding_end").unwrap_or(&serde_json::json!(0)), rank, 0),
            };
            let act = if p["relu"].as_bool().unwrap_or(false) {
                UnaryOp::Relu
            } else {
                UnaryOp::None
            };
            let bias = v.get("bias").copied();
            if op == "conv" {
                g.convolution(x, v["weight"], bias, &options, act).unwrap()
            } else {
                g.conv_transpose(x, v["weight"], bias, &options, act).unwrap()
            }
        }
        "max_pool" => g
            .max_pool(x, &list(&p["kernel"]), &list(&p["stride"]), &list(&p["padding"]))
            .unwrap(),
        "max_pool_padded" => g
            .max_pool_padded(
                x,
                &list(&p["kernel"]),
                &list(&p["stride"]),
                &list(&p["before"]),
                &list(&p["after"]),
            )
            .unwrap(),
        "avg_pool" => g
            .avg_pool(x, &list(&p["kernel"]), &list(&p["stride"]), &list(&p["padding"]))
            .unwrap(),
        "global_avg_pool" => g.global_avg_pool(x).unwrap(),
        "squeeze_excitation" => g
            .squeeze_excitation(x, v["fc1_weight"], v["fc1_bias"], v["fc2_weight"], v["fc2_bias"])
            .unwrap(),
        "upsample_bilinear" => {
            let s = list(&p["size"]);
            g.upsample_bilinear(x, [s[0], s[1]], p["align_corners"].as_bool().unwrap())
                .unwrap()
        }
        "batch_norm" => g
            .batch_norm(
                x,
                v["mean"],
                v["var"],
                v["weight"],
                v["bias"],
                p["eps"].as_f64().unwrap() as f32,
            )
            .unwrap(),
        other => panic!("unknown op {other}"),
    };
    let (want_shape, want) = fx.f32(&format!("{case}.out")).unwrap();
    assert_eq!(g.shape(y), want_shape.as_slice(), "{case}: shape");
    g.output("y", y).unwrap();
    // The subgroup kernels (on 8-lane devices) and the portable ones.
    for portable_kernels in [false, true] {
        let options = CompileOptions {
            portable_kernels,
            ..Default::default()
        };
        let mut c = CompiledGraph::compile_with(&common::gpu(), &g, options).unwrap();
        for (n, d) in &data {
            c.set_input(n, d).unwrap();
        }
        c.run().unwrap();
        let got = c.read_output("y").unwrap();
        let (max_abs, rel) = common::errors(&got, &want);
        let kind = if portable_kernels { "portable" } else { "default" };
        println!("{case} ({kind}): max abs {max_abs:.3e}, rel L2 {rel:.3e}");
        common::assert_close(&format!("{case} ({kind})"), &got, &want, common::REL_L2_TOL);
    }
}

#[test]
fn convolution_family_matches_torch_functional() {
    let fx = common::fixture("conv.safetensors");
    let mut cases: Vec<(String, serde_json::Value)> = fx
        .metadata()
        .iter()
        .map(|(k, v)| (k.clone(), serde_json::from_str(v).unwrap()))
        .collect();
    cases.sort_by(|a, b| a.0.cmp(&b.0));
    assert_eq!(cases.len(), 28);
    for (case, p) in &cases {
        run_case(&fx, case, p);
    }
}

#[test]
fn bad_convolutions_are_shape_errors() {
    let mut g = Graph::new();
    let x = g.input("x", &[1, 4, 8, 8]).unwrap();
    let w = g.input("w", &[6, 3, 3, 3]).unwrap();
    let err = g
        .convolution(x, w, None, &ConvOptions::conv2d([1, 1], [1, 1]), UnaryOp::None)
        .unwrap_err();
    assert!(
        matches!(&err, GraphError::Shape { what, expected, found, .. }
            if what == "weight" && expected.starts_with("(O, C/groups = 4, ..)") && found == "[6, 3, 3, 3]"),
        "{err:?}"
    );
    let w = g.input("w2", &[6, 4, 9, 9]).unwrap();
    let err = g
        .convolution(x, w, None, &ConvOptions::default(), UnaryOp::None)
        .unwrap_err();
    assert!(
        matches!(&err, GraphError::Shape { what, found, .. } if what == "padded input" && found == "8 with padding 0"),
        "kernel larger than the input: {err:?}"
    );
    let w = g.input("w3", &[4, 2, 4, 4]).unwrap();
    let bad = ConvOptions::conv2d([2, 2], [1, 1]).output_padding2d([2, 0]);
    let err = g.conv_transpose(x, w, None, &bad, UnaryOp::None).unwrap_err();
    assert!(
        matches!(&err, GraphError::Shape { what, found, .. } if what == "output_padding" && found == "[0, 2, 0]"),
        "{err:?}"
    );
    let err = g.max_pool(x, &[2, 2, 2], &[2, 2, 2], &[0, 0, 0]).unwrap_err();
    assert!(
        matches!(&err, GraphError::Shape { what, .. } if what == "kernel, stride, padding"),
        "a 3-D window on a 2-D input: {err:?}"
    );
    let err = g.max_pool(x, &[3, 3], &[1, 1], &[2, 2]).unwrap_err();
    assert!(
        matches!(&err, GraphError::Shape { what, found, .. }
            if what == "kernel" && found == "kernel [1, 3, 3], stride [1, 1, 1], padding [0, 2, 2] on [1, 8, 8]"),
        "padding above half the kernel: {err:?}"
    );
}
