//! `posefuse::object_model` against tools/ref/gen_object_model.py: clean-pvnet's
//! farthest-point keypoints (started from the bounding-box centre), the centre, the box
//! corners and the exact diameter of seeded meshes (a binary LINEMOD-layout PLY and an
//! ASCII integer grid whose distances tie exactly), index for index.

mod common;

use posefuse::glam::Vec3;
use posefuse::object_model::{self, ObjectModel, ObjectModelOptions};

const FIXTURE: &str = "object_model.safetensors";

fn rows(v: &[f32]) -> Vec<Vec3> {
    v.chunks_exact(3).map(Vec3::from_slice).collect()
}

fn assert_within(what: &str, got: &[Vec3], want: &[Vec3]) {
    assert_eq!(got.len(), want.len(), "{what}: count");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!((*g - *w).abs().max_element() <= 1e-6, "{what}[{i}]: {g} vs {w}");
    }
}

fn check(case: &str) {
    let fx = common::fixture(FIXTURE);
    let meta: serde_json::Value = serde_json::from_str(&fx.metadata()[case]).unwrap();
    let mesh = common::fixture_path(meta["mesh"].as_str().unwrap());
    let options = ObjectModelOptions {
        num_keypoints: meta["num_keypoints"].as_u64().unwrap() as usize,
        scale: meta["scale"].as_f64().unwrap(),
        diameter: None,
        name: Some(case.into()),
    };
    let gpu = common::gpu();
    let points = object_model::read_mesh_points(&mesh).unwrap();
    let got_idx = object_model::farthest_point_indices(&gpu, &points, &options).unwrap();
    let want_idx: Vec<usize> = fx
        .i32(&format!("{case}.indices"))
        .unwrap()
        .1
        .iter()
        .map(|&i| i as usize)
        .collect();
    assert_eq!(got_idx, want_idx, "{case}: sampled vertices differ");

    let m = ObjectModel::from_mesh_file(&gpu, &mesh, &options).unwrap();
    let f = |k: &str| fx.f32(&format!("{case}.{k}")).unwrap().1;
    assert_within(&format!("{case} keypoints3d"), &m.keypoints3d, &rows(&f("keypoints3d")));
    assert_within(&format!("{case} corners3d"), &m.corners3d, &rows(&f("corners3d")));
    let want_d = f("diameter")[0];
    assert!(
        (m.diameter - want_d).abs() <= 1e-6 * want_d.max(1.0),
        "{case}: diameter {} vs {want_d}",
        m.diameter
    );
    assert_eq!(m.keypoints3d.len(), options.num_keypoints + 1);
    assert_eq!(m.center(), *m.keypoints3d.last().unwrap());

    // The file round-trips exactly.
    let dir = common::test_dir("object-model", case);
    let path = dir.join("obj.json");
    m.write_json_file(&path).unwrap();
    assert_eq!(ObjectModel::from_json_file(&path).unwrap(), m);
}

#[test]
fn ellipsoid_mesh_matches_clean_pvnet_procedure() {
    check("ellipsoid");
}

#[test]
fn twelve_keypoints_in_millimetres_match() {
    check("ellipsoid_k12");
}

#[test]
fn exact_ties_go_to_the_lowest_vertex_as_in_clean_pvnet() {
    check("grid");
}

#[test]
fn a_given_diameter_is_kept_and_degenerate_meshes_are_refused() {
    let gpu = common::gpu();
    let mesh = common::fixture_path("object_model_grid.ply");
    let options = ObjectModelOptions {
        diameter: Some(0.25),
        ..Default::default()
    };
    let m = ObjectModel::from_mesh_file(&gpu, &mesh, &options).unwrap();
    assert_eq!(m.diameter, 0.25);
    // 20 vertices but only 4 distinct ones: 8 keypoints cannot be distinct.
    let mut few = Vec::new();
    for _ in 0..5 {
        few.extend([Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Z]);
    }
    let e = ObjectModel::from_points(&gpu, &few, &ObjectModelOptions::default()).unwrap_err();
    assert!(e.to_string().contains("distinct vertices"), "{e}");
    // 8 vertices for 8 keypoints.
    let e = ObjectModel::from_points(&gpu, &few[..8], &ObjectModelOptions::default()).unwrap_err();
    assert!(e.to_string().contains("found 8 vertices"), "{e}");
}
