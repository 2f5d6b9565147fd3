//! `Graph::project_points` and `Graph::depth_image` against tools/ref/gen_projection.py
//! (NumPy, f64): 3000 points, 200 of them behind the near plane, a rigid extrinsic and a
//! pinhole camera. Projections within 1e-3 px and depths within 1e-5 m (f32 against f64),
//! behind-the-plane points NaN; the depth image equal except where a point's pixel centre
//! distance rounds the other way in f32 (at most 0.5 % of the pixels).

mod common;

use posefuse::engine::{CompiledGraph, Graph};

#[test]
fn projection_and_depth_image_match_numpy() {
    let fx = common::fixture("projection.safetensors");
    let near: f32 = fx.metadata()["near"].parse().unwrap();
    let (ps, points) = fx.f32("points").unwrap();
    let (_, camera) = fx.f32("camera").unwrap();
    let (ds, want_depth) = fx.f32("depth").unwrap();
    let mut g = Graph::new();
    let p = g.input("points", &ps).unwrap();
    let c = g.input("camera", &[20]).unwrap();
    let proj = g.project_points(p, c, near).unwrap();
    let depth = g.depth_image(p, c, [ds[1], ds[2]], near).unwrap();
    g.output("projected", proj).unwrap();
    g.output("depth", depth).unwrap();
    let mut cg = CompiledGraph::compile(&common::gpu(), &g).unwrap();
    cg.set_input("points", &points).unwrap();
    cg.set_input("camera", &camera).unwrap();
    let out = cg.run_and_read(&["projected", "depth"]).unwrap();
    let got = out.f32("projected").unwrap();
    let (_, want) = fx.f32("projected").unwrap();
    let mut behind = 0;
    for (i, (g, w)) in got.chunks(3).zip(want.chunks(3)).enumerate() {
        assert!((g[2] - w[2]).abs() < 1e-5, "point {i}: z {g:?} vs {w:?}");
        if w[0].is_nan() {
            assert!(g[0].is_nan() && g[1].is_nan(), "point {i}: {g:?}");
            behind += 1;
        } else {
            assert!(
                (g[0] - w[0]).abs() < 1e-3 && (g[1] - w[1]).abs() < 1e-3,
                "point {i}: {g:?} vs {w:?}"
            );
        }
    }
    assert!(behind >= 150, "{behind} points behind the near plane");
    let d = out.f32("depth").unwrap();
    let differ = d
        .iter()
        .zip(&want_depth)
        .filter(|(a, b)| (**a - **b).abs() > 1e-5)
        .count();
    let hit = want_depth.iter().filter(|&&v| v > 0.0).count();
    println!("depth image: {differ} of {} pixels differ, {hit} hit", d.len());
    assert!(hit > 500 && differ * 200 <= d.len(), "{differ} pixels differ");
}
