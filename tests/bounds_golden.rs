//! Kernels past llvmpipe's loop limit (issue 10) against tools/ref/gen_bounds.py: at these
//! sizes one invocation of the old kernels ran more than 65 535 loop iterations, which Mesa
//! 22.3's llvmpipe silently cuts short. Indices must match exactly; values to the stated
//! tolerance. Also: the executor refuses a dispatch over the bound with a named error.

mod common;

use posefuse::engine::bounds::{self, MAX_LOOP_TRIPS};
use posefuse::engine::{
    gaussian_radius, gaussian_taps, weights::seeded_tensor, AttentionKernel, CompiledGraph, ExecError, Graph,
    GraphError, ReduceOp, Weights,
};

const FIXTURE: &str = "bounds.safetensors";
const SEED: u64 = 10;

fn meta(fx: &Weights, case: &str) -> serde_json::Value {
    serde_json::from_str(&fx.metadata()[case]).unwrap()
}

fn dims(v: &serde_json::Value) -> Vec<usize> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|d| d.as_u64().unwrap() as usize)
        .collect()
}

/// The rows of numbers under `key` (`null` read as NaN: JSON has none).
fn rows(m: &serde_json::Value, key: &str) -> Vec<Vec<f64>> {
    m[key]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap_or(f64::NAN))
                .collect()
        })
        .collect()
}

/// gen_bounds.py's `seeded`: the shared seeded tensor times `scale`, in f32.
fn seeded(key: &str, shape: &[usize], scale: f32) -> Vec<f32> {
    seeded_tensor(key, shape, SEED).into_iter().map(|v| v * scale).collect()
}

fn compile(g: &Graph) -> CompiledGraph {
    CompiledGraph::compile(&common::gpu(), g).unwrap()
}

#[test]
fn farthest_point_sampling_past_the_limit() {
    let fx = common::fixture(FIXTURE);
    let m = meta(&fx, "fps");
    let shape = dims(&m["shape"]);
    let npoint = m["npoint"].as_u64().unwrap() as usize;
    let points = seeded(m["key"].as_str().unwrap(), &shape, m["scale"].as_f64().unwrap() as f32);
    let mut g = Graph::new();
    let p = g.input("points", &shape).unwrap();
    let idx = g.farthest_point_sample(p, npoint).unwrap();
    g.output("idx", idx).unwrap();
    let mut c = compile(&g);
    // The single-dispatch kernel could not run this: more than one dispatch.
    assert!(c.report().dispatches > 1, "{}", c.report());
    c.set_input("points", &points).unwrap();
    c.run().unwrap();
    let got = c.read_output_i32("idx").unwrap();
    let (_, want) = fx.i32("fps.indices").unwrap();
    assert_eq!(got.len(), want.len());
    let first_bad = got.iter().zip(&want).position(|(a, b)| a != b);
    assert_eq!(first_bad, None, "first differing sample (batch-major) of {}", got.len());
}

#[test]
fn ball_query_past_the_limit() {
    let fx = common::fixture(FIXTURE);
    let m = meta(&fx, "ball");
    let shape = dims(&m["shape"]);
    let mut points = seeded(m["key"].as_str().unwrap(), &shape, m["scale"].as_f64().unwrap() as f32);
    for p in rows(&m, "plants") {
        let i = p[0] as usize;
        for a in 0..3 {
            points[i * 3 + a] = p[1 + a] as f32;
        }
    }
    let (cs, centroids) = fx.f32("ball.centroids").unwrap();
    let mut g = Graph::new();
    let p = g.input("points", &shape).unwrap();
    let c = g.input("centroids", &cs).unwrap();
    let nsample = m["nsample"].as_u64().unwrap() as usize;
    let idx = g
        .ball_query(p, c, m["radius"].as_f64().unwrap() as f32, nsample)
        .unwrap();
    g.output("idx", idx).unwrap();
    let mut compiled = compile(&g);
    compiled.set_input("points", &points).unwrap();
    compiled.set_input("centroids", &centroids).unwrap();
    compiled.run().unwrap();
    let got = compiled.read_output_i32("idx").unwrap();
    let (_, want) = fx.i32("ball.indices").unwrap();
    for (ball, (g, w)) in got.chunks(nsample).zip(want.chunks(nsample)).enumerate() {
        assert_eq!(g, w, "ball {ball}");
    }
}

#[test]
fn reductions_past_the_limit() {
    let fx = common::fixture(FIXTURE);
    let m = meta(&fx, "reduce");
    let shape = dims(&m["shape"]);
    let mut x = seeded(m["key"].as_str().unwrap(), &shape, 1.0);
    for p in rows(&m, "plants") {
        let (b, n, c) = (p[0] as usize, p[1] as usize, p[2] as usize);
        x[(b * shape[1] + n) * shape[2] + c] = p[3] as f32;
    }
    let mut g = Graph::new();
    let xv = g.input("x", &shape).unwrap();
    for (name, op) in [
        ("sum", ReduceOp::Sum),
        ("mean", ReduceOp::Mean),
        ("max", ReduceOp::Max),
        ("min", ReduceOp::Min),
    ] {
        let r = g.reduce(op, xv, 1, false).unwrap();
        g.output(name, r).unwrap();
    }
    let am = g.argmax(xv, 1, false).unwrap();
    g.output("argmax", am).unwrap();
    let mut c = compile(&g);
    c.set_input("x", &x).unwrap();
    c.run().unwrap();
    for (name, tol) in [("sum", 1e-5), ("mean", 1e-5), ("max", 0.0), ("min", 0.0)] {
        let got = c.read_output(name).unwrap();
        let (_, want) = fx.f32(&format!("reduce.{name}")).unwrap();
        if tol == 0.0 {
            for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                assert!(g == w || (g.is_nan() && w.is_nan()), "{name}[{i}]: {g} against {w}");
            }
        } else {
            // The NaN planted in batch 1 makes its sums NaN in both: compare batch 0.
            let (got, want) = (&got[..shape[2]], &want[..shape[2]]);
            common::assert_close(name, got, want, tol);
        }
    }
    let got = c.read_output_i32("argmax").unwrap();
    let (_, want) = fx.i32("reduce.argmax").unwrap();
    assert_eq!(got, want, "argmax (a tie across chunks at 20000/60000, a NaN at 50000)");
}

#[test]
fn softmax_long_rows() {
    let fx = common::fixture(FIXTURE);
    let m = meta(&fx, "softmax");
    let scale = m["scale"].as_f64().unwrap() as f32;
    for (case, step_rows, step_cols) in [
        ("long", 1, m["long_step"].as_u64().unwrap() as usize),
        (
            "rows",
            m["row_step"].as_u64().unwrap() as usize,
            m["col_step"].as_u64().unwrap() as usize,
        ),
    ] {
        let shape = dims(&m[case]);
        let x = seeded(&format!("bounds.softmax.{case}"), &shape, scale);
        let mut g = Graph::new();
        let xv = g.input("x", &shape).unwrap();
        let y = g.softmax(xv).unwrap();
        g.output("y", y).unwrap();
        let mut c = compile(&g);
        c.set_input("x", &x).unwrap();
        c.run().unwrap();
        let full = c.read_output("y").unwrap();
        let got: Vec<f32> = (0..shape[0])
            .step_by(step_rows)
            .flat_map(|r| (0..shape[1]).step_by(step_cols).map(move |j| (r, j)))
            .map(|(r, j)| full[r * shape[1] + j])
            .collect();
        let (_, want) = fx.f32(&format!("softmax.{case}")).unwrap();
        common::assert_close(&format!("softmax {case}"), &got, &want, 1e-5);
    }
}

#[test]
fn copy_with_long_runs() {
    let fx = common::fixture(FIXTURE);
    let m = meta(&fx, "copy");
    let (sa, sb) = (dims(&m["a"]), dims(&m["b"]));
    let (a, b) = (seeded("bounds.copy.a", &sa, 1.0), seeded("bounds.copy.b", &sb, 1.0));
    let mut g = Graph::new();
    let av = g.input("a", &sa).unwrap();
    let bv = g.input("b", &sb).unwrap();
    let y = g.concat(&[av, bv], 1).unwrap();
    g.output("y", y).unwrap();
    let mut c = compile(&g);
    c.set_input("a", &a).unwrap();
    c.set_input("b", &b).unwrap();
    c.run().unwrap();
    let full = c.read_output("y").unwrap();
    let width = sa[1] + sb[1];
    let step = m["step"].as_u64().unwrap() as usize;
    let sample: Vec<f32> = (0..2)
        .flat_map(|r| (0..width).step_by(step).map(move |j| (r, j)))
        .map(|(r, j)| full[r * width + j])
        .collect();
    let tail: Vec<f32> = (0..2)
        .flat_map(|r| (width - 10..width).map(move |j| (r, j)))
        .map(|(r, j)| full[r * width + j])
        .collect();
    assert_eq!(sample, fx.f32("copy.sample").unwrap().1);
    assert_eq!(tail, fx.f32("copy.tail").unwrap().1);
}

#[test]
fn attention_past_the_limit_both_kernels() {
    let fx = common::fixture(FIXTURE);
    let m = meta(&fx, "attention");
    let shape = dims(&m["shape"]);
    let step = m["row_step"].as_u64().unwrap() as usize;
    let (n, d) = (shape[2], shape[3]);
    let inputs: Vec<Vec<f32>> = ["q", "k", "v"]
        .iter()
        .map(|t| seeded(&format!("bounds.attention.{t}"), &shape, 1.0))
        .collect();
    let (_, want) = fx.f32("attention.rows").unwrap();
    for kernel in [AttentionKernel::Flash, AttentionKernel::TwoPass] {
        let mut g = Graph::new();
        g.set_attention_kernel(kernel);
        let q = g.input("q", &shape).unwrap();
        let k = g.input("k", &shape).unwrap();
        let v = g.input("v", &shape).unwrap();
        let y = g.scaled_dot_product_attention(q, k, v, None, None).unwrap();
        g.output("y", y).unwrap();
        let mut c = compile(&g);
        for (name, data) in ["q", "k", "v"].iter().zip(&inputs) {
            c.set_input(name, data).unwrap();
        }
        c.run().unwrap();
        let full = c.read_output("y").unwrap();
        let got: Vec<f32> = (0..n)
            .step_by(step)
            .flat_map(|r| full[r * d..(r + 1) * d].to_vec())
            .collect();
        common::assert_close(&format!("attention {kernel:?}"), &got, &want, 1e-5);
        // Every row, not only the norm: the old fused kernel got every row wrong.
        for (row, (g, w)) in got.chunks(d).zip(want.chunks(d)).enumerate() {
            let (_, rel) = common::errors(g, w);
            assert!(
                rel < 1e-4,
                "attention {kernel:?}: sampled row {row}: relative error {rel:.2e}"
            );
        }
    }
}

#[test]
fn root_search_with_a_large_radius() {
    let fx = common::fixture(FIXTURE);
    let m = meta(&fx, "root");
    let [h, w] = dims(&m["size"])[..] else { panic!() };
    let mut depth = vec![0f32; h * w];
    for p in rows(&m, "depth_plants") {
        depth[p[0] as usize * w + p[1] as usize] = p[2] as f32;
    }
    let (ks, keypoints) = fx.f32("root.keypoints").unwrap();
    let (_, intrinsics) = fx.f32("root.intrinsics").unwrap();
    let joints: Vec<usize> = dims(&m["root_joints"]);
    let mut g = Graph::new();
    let dv = g.input("depth", &[h, w]).unwrap();
    let kv = g.input("keypoints", &ks).unwrap();
    let iv = g.input("intrinsics", &[4]).unwrap();
    let radius = m["radius"].as_u64().unwrap() as usize;
    let threshold = m["threshold"].as_f64().unwrap() as f32;
    let roots = g.root_depth(dv, kv, iv, &joints, threshold, radius).unwrap();
    g.output("roots", roots).unwrap();
    let mut c = compile(&g);
    c.set_input("depth", &depth).unwrap();
    c.set_input("keypoints", &keypoints).unwrap();
    c.set_input("intrinsics", &intrinsics).unwrap();
    c.run().unwrap();
    let got = c.read_output("roots").unwrap();
    let (_, want) = fx.f32("root.roots").unwrap();
    for (p, (g, w)) in got.chunks(5).zip(want.chunks(5)).enumerate() {
        assert_eq!(g, w, "person {p}");
    }
    // The radius whose square no longer fits is refused by the builder.
    let err = g
        .root_depth(
            dv,
            kv,
            iv,
            &joints,
            threshold,
            posefuse::engine::ROOT_SEARCH_MAX_RADIUS + 1,
        )
        .unwrap_err();
    assert!(
        matches!(&err, GraphError::Shape { what, found, .. }
            if what == "radius" && *found == (posefuse::engine::ROOT_SEARCH_MAX_RADIUS + 1).to_string()),
        "{err}"
    );
}

#[test]
fn blur_radius_past_the_image_is_folded() {
    let fx = common::fixture(FIXTURE);
    let sigma = meta(&fx, "blur")["sigma"].as_f64().unwrap();
    let (shape, image) = fx.f32("blur.image").unwrap();
    let (_, want) = fx.f32("blur.blurred").unwrap();
    // scipy's radius (240) is far past the image; the graph needs only its longer side − 1.
    let radius = shape[0].max(shape[1]) - 1;
    assert!(gaussian_radius(sigma) > radius);
    let mut g = Graph::new();
    let x = g.input("image", &shape).unwrap();
    let t = g.input("taps", &[2 * radius + 1]).unwrap();
    let y = g.gaussian_blur(x, t).unwrap();
    g.output("y", y).unwrap();
    let mut c = compile(&g);
    c.set_input("image", &image).unwrap();
    c.set_input("taps", &gaussian_taps(sigma, radius)).unwrap();
    c.run().unwrap();
    common::assert_close("blur", &c.read_output("y").unwrap(), &want, 1e-6);
}

#[test]
fn dispatches_over_the_bound_are_refused_by_name() {
    // A softmax row no workgroup can cover (3 passes of len / 64 iterations each).
    let len = (MAX_LOOP_TRIPS as usize / 3 + 1) * 64;
    let mut g = Graph::new();
    let x = g.input("x", &[1, len]).unwrap();
    g.push_scope("too_long");
    let y = g.softmax(x).unwrap();
    g.pop_scope();
    g.output("y", y).unwrap();
    match CompiledGraph::compile(&common::gpu(), &g) {
        Err(ExecError::LoopBound {
            node,
            kernel,
            trips,
            limit,
        }) => {
            assert!(node.starts_with("too_long"), "{node}");
            assert_eq!(kernel, "softmax");
            assert!(trips > limit && limit == MAX_LOOP_TRIPS);
        }
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("a softmax over {len} must be refused"),
    }
    // Every split size keeps its dispatches within the bound.
    assert!(bounds::fps_steps_per_dispatch(70_001) >= 1);
    assert!(bounds::flash_keys_per_dispatch(64, 64) >= 4);
}
