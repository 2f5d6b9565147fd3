//! PnP against OpenCV 5 and SciPy on the synthetic scenes of tools/ref/gen_pnp.py
//! (tests/fixtures/pnp.safetensors, float64). Host code, no GPU.
//!
//! Bars: reprojection RMS ≤ OpenCV's + 1e-6 px (+ EPNP_RMS_SLACK for EPnP, an algebraic
//! solver whose result depends on the β refinement details), rotation / translation error to
//! the ground truth ≤ OpenCV's + POSE_SLACK (1e-6; + SQPNP_POSE_SLACK against SQPnP, which
//! minimises another cost); RANSAC on the true inliers, finding no outlier; the weighted
//! path reaches SciPy's least_squares(method="lm") minimum within 1e-6 in cost and in every
//! rvec / tvec component. Run with `--nocapture` to see the measured numbers.

use std::collections::HashMap;

use glam::{DVec2, DVec3};
use posefuse_geometry::pnp::{self, Intrinsics, Method, PnpError, Pose, RansacOptions};

const POSE_SLACK: f64 = 1e-6;
/// SQPnP minimises an object-space error, not the reprojection error: our LM minimum may be
/// a little farther from the ground truth than SQPnP's (measured ≤ 7.8e-4 m / rad).
const SQPNP_POSE_SLACK: f64 = 2e-3;
/// EPnP is algebraic; our β handling (Gauss–Newton kept only while it lowers the distance
/// residual, 10 steps) differs from OpenCV's (5 steps always), measured −5e-2 … +4.2e-3 px.
const EPNP_RMS_SLACK: f64 = 1e-2;
/// Our EPnP pose was never farther from the ground truth than OpenCV's in the fixture.
const EPNP_POSE_SLACK: f64 = 0.0;

/// A minimal float64 safetensors reader (the fixture's header is flat JSON).
struct Fixture {
    tensors: HashMap<String, Vec<f64>>,
    cases: Vec<String>,
}

fn parse_header(h: &str) -> (HashMap<String, (usize, usize)>, String) {
    // Scans `"name":{"dtype":"F64","shape":[...],"data_offsets":[a,b]}` entries and the
    // `"cases":"..."` metadata entry.
    let mut offs = HashMap::new();
    let mut cases = String::new();
    let b = h.as_bytes();
    let mut i = 0;
    let read_str = |i: &mut usize| -> String {
        let start = *i + 1;
        let mut j = start;
        while b[j] != b'"' {
            j += 1;
        }
        *i = j + 1;
        h[start..j].to_string()
    };
    while i < b.len() {
        if b[i] == b'"' {
            let key = read_str(&mut i);
            if key == "cases" {
                while b[i] != b'"' {
                    i += 1;
                }
                cases = read_str(&mut i);
            } else if let Some(pos) = h[i..].find("\"data_offsets\":[") {
                // Only tensor entries have an object value beginning right after the key.
                if h[i..].trim_start_matches(':').starts_with('{') && key != "__metadata__" {
                    let s = i + pos + "\"data_offsets\":[".len();
                    let e = s + h[s..].find(']').unwrap();
                    let v: Vec<usize> = h[s..e].split(',').map(|x| x.trim().parse().unwrap()).collect();
                    offs.insert(key, (v[0], v[1]));
                    i = e + 1;
                }
            }
        } else {
            i += 1;
        }
    }
    (offs, cases)
}

impl Fixture {
    fn open() -> Self {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/fixtures/pnp.safetensors");
        let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{path}: {e} (run tools/ref/gen_pnp.py)"));
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        let header = std::str::from_utf8(&bytes[8..8 + n]).unwrap();
        assert!(!header.contains("\"dtype\":\"F32\""), "fixture must be float64");
        let (offs, cases) = parse_header(header);
        let data = &bytes[8 + n..];
        let tensors = offs
            .into_iter()
            .map(|(k, (a, b))| {
                let v = data[a..b]
                    .chunks_exact(8)
                    .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
                    .collect();
                (k, v)
            })
            .collect();
        Self {
            tensors,
            cases: cases.split(',').map(str::to_string).collect(),
        }
    }

    fn get(&self, case: &str, name: &str) -> &[f64] {
        self.tensors
            .get(&format!("{case}.{name}"))
            .unwrap_or_else(|| panic!("missing {case}.{name}"))
    }

    fn try_get(&self, case: &str, name: &str) -> Option<&[f64]> {
        self.tensors.get(&format!("{case}.{name}")).map(|v| v.as_slice())
    }
}

struct Case {
    k: Intrinsics,
    p3: Vec<DVec3>,
    p2: Vec<DVec2>,
    gt: Pose,
}

fn pose6(v: &[f64]) -> Pose {
    Pose::from_rvec_tvec(DVec3::new(v[0], v[1], v[2]), DVec3::new(v[3], v[4], v[5]))
}

fn load(fx: &Fixture, c: &str) -> Case {
    let k = fx.get(c, "k");
    let p3 = fx
        .get(c, "points3d")
        .chunks(3)
        .map(|v| DVec3::new(v[0], v[1], v[2]))
        .collect();
    let p2 = fx
        .get(c, "points2d")
        .chunks(2)
        .map(|v| DVec2::new(v[0], v[1]))
        .collect();
    let (r, t) = (fx.get(c, "gt_rvec"), fx.get(c, "gt_tvec"));
    Case {
        k: Intrinsics {
            fx: k[0],
            fy: k[1],
            cx: k[2],
            cy: k[3],
        },
        p3,
        p2,
        gt: Pose::from_rvec_tvec(DVec3::new(r[0], r[1], r[2]), DVec3::new(t[0], t[1], t[2])),
    }
}

fn rms(pose: &Pose, c: &Case, mask: Option<&[f64]>) -> f64 {
    let e = pnp::reprojection_errors(pose, &c.p3, &c.p2, &c.k);
    let (mut s, mut n) = (0.0, 0.0);
    for (i, v) in e.iter().enumerate() {
        if mask.is_none_or(|m| m[i] > 0.5) {
            s += v * v;
            n += 1.0;
        }
    }
    (s / n).sqrt()
}

/// (rotation error in radians, translation error) to the ground truth.
fn pose_err(p: &Pose, gt: &Pose) -> (f64, f64) {
    let d = p.rotation * gt.rotation.transpose();
    (
        pnp::angle_axis_from_rotation(d).length(),
        (p.translation - gt.translation).length(),
    )
}

fn compare(what: &str, c: &Case, ours: &Pose, cv: &Pose, mask: Option<&[f64]>, rms_slack: f64, pose_slack: f64) {
    let (ro, rc) = (rms(ours, c, mask), rms(cv, c, mask));
    let (eo, ec) = (pose_err(ours, &c.gt), pose_err(cv, &c.gt));
    println!(
        "{what:24} rms {ro:.9} vs cv {rc:.9} ({:+.2e}) | rot {:.3e} vs {:.3e} rad | trans {:.3e} vs {:.3e}",
        ro - rc,
        eo.0,
        ec.0,
        eo.1,
        ec.1
    );
    assert!(ro <= rc + 1e-6 + rms_slack, "{what}: RMS {ro} > OpenCV {rc}");
    assert!(
        eo.0 <= ec.0 + POSE_SLACK + pose_slack,
        "{what}: rotation error {} > OpenCV {}",
        eo.0,
        ec.0
    );
    assert!(
        eo.1 <= ec.1 + POSE_SLACK + pose_slack,
        "{what}: translation error {} > OpenCV {}",
        eo.1,
        ec.1
    );
}

#[test]
fn epnp_iterative_ransac_match_opencv() {
    let fx = Fixture::open();
    for name in fx.cases.iter().filter(|c| !c.starts_with("weighted")) {
        let c = load(&fx, name);
        if let Some(mask) = fx.try_get(name, "gt_inlier") {
            let th = fx.get(name, "ransac_threshold")[0];
            let opts = RansacOptions {
                threshold_px: th,
                seed: 5,
                ..RansacOptions::default()
            };
            let ours = pnp::solve(&c.p3, &c.p2, &c.k, Method::Ransac(opts), None).unwrap();
            let again = pnp::solve(&c.p3, &c.p2, &c.k, Method::Ransac(opts), None).unwrap();
            assert_eq!(ours, again, "{name}: RANSAC must be deterministic for a seed");
            let inl = ours.inliers.as_ref().unwrap();
            let true_inl: Vec<usize> = (0..mask.len()).filter(|&i| mask[i] > 0.5).collect();
            let wrong = inl.iter().filter(|&&i| mask[i] < 0.5).count();
            println!(
                "{name}: {} inliers found ({wrong} outliers among them), {} true",
                inl.len(),
                true_inl.len()
            );
            assert!(wrong == 0 && inl.len() + 2 >= true_inl.len(), "{name}: inliers {inl:?}");
            compare(
                &format!("{name}/ransac"),
                &c,
                &ours.pose,
                &pose6(fx.get(name, "ransac")),
                Some(mask),
                0.0,
                0.0,
            );
        } else {
            let ours = pnp::solve(&c.p3, &c.p2, &c.k, Method::Epnp, None).unwrap();
            compare(
                &format!("{name}/epnp"),
                &c,
                &ours.pose,
                &pose6(fx.get(name, "epnp")),
                None,
                EPNP_RMS_SLACK,
                EPNP_POSE_SLACK,
            );
            let ours = pnp::solve(&c.p3, &c.p2, &c.k, Method::Iterative, None).unwrap();
            compare(
                &format!("{name}/iterative"),
                &c,
                &ours.pose,
                &pose6(fx.get(name, "iterative")),
                None,
                0.0,
                0.0,
            );
            compare(
                &format!("{name}/iterative~sqpnp"),
                &c,
                &ours.pose,
                &pose6(fx.get(name, "sqpnp")),
                None,
                0.0,
                SQPNP_POSE_SLACK,
            );
        }
    }
}

#[test]
fn uncertainty_pnp_reaches_scipy_minimum() {
    let fx = Fixture::open();
    for name in fx.cases.iter().filter(|c| c.starts_with("weighted")) {
        let c = load(&fx, name);
        let cov: Vec<[[f64; 2]; 2]> = fx
            .get(name, "cov")
            .chunks(4)
            .map(|v| [[v[0], v[1]], [v[2], v[3]]])
            .collect();
        // Our weights equal clean-pvnet's (NumPy: inv(sqrtm(cov)), zeros for skipped points).
        for (i, (cv, w)) in cov.iter().zip(fx.get(name, "w").chunks(4)).enumerate() {
            let ours = pnp::covariance_weight(cv, i).unwrap();
            for (a, b) in ours.iter().flatten().zip(w) {
                assert!((a - b).abs() < 1e-12, "{name}: W[{i}] {ours:?} vs {w:?}");
            }
        }
        let (pose, cost) = pnp::uncertainty_pnp(&c.p3, &c.p2, &c.k, &cov).unwrap();
        let via_solve = pnp::solve(&c.p3, &c.p2, &c.k, Method::Uncertainty, Some(&cov)).unwrap();
        assert_eq!(via_solve.pose, pose);
        let want = fx.get(name, "scipy");
        let want_cost = fx.get(name, "scipy_cost")[0];
        let (r, t) = (pose.rvec(), pose.translation);
        let got = [r.x, r.y, r.z, t.x, t.y, t.z];
        let dmax = got.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        println!(
            "{name}: cost {cost:.12} vs SciPy {want_cost:.12} ({:+.2e}); max |Δ pose| {dmax:.2e}",
            cost - want_cost
        );
        assert!((cost - want_cost).abs() <= 1e-6, "{name}: cost {cost} vs {want_cost}");
        assert!(dmax <= 1e-6, "{name}: pose {got:?} vs {want:?}");
    }
}

#[test]
fn bad_inputs_are_typed_errors() {
    let k = Intrinsics {
        fx: 800.0,
        fy: 800.0,
        cx: 320.0,
        cy: 240.0,
    };
    let p3 = vec![
        DVec3::new(0.0, 0.0, 5.0),
        DVec3::new(1.0, 0.0, 5.0),
        DVec3::new(0.0, 1.0, 5.0),
        DVec3::new(0.3, 0.2, 6.0),
        DVec3::new(-0.5, 0.4, 5.5),
    ];
    let p2: Vec<DVec2> = p3.iter().map(|p| pnp::project(&k, *p)).collect();
    let all = [
        Method::Epnp,
        Method::Iterative,
        Method::Uncertainty,
        Method::Ransac(RansacOptions::default()),
    ];
    let cov = vec![[[1.0, 0.0], [0.0, 1.0]]; 5];
    for m in all {
        let e = pnp::solve(&p3[..3], &p2[..3], &k, m, Some(&cov[..3])).unwrap_err();
        assert!(
            matches!(
                e,
                PnpError::TooFewPoints {
                    needed: 4,
                    found: 3,
                    ..
                }
            ),
            "{m:?}: {e:?}"
        );
        let e = pnp::solve(&p3, &p2[..4], &k, m, Some(&cov)).unwrap_err();
        assert_eq!(
            e,
            PnpError::CountMismatch {
                what: "points2d",
                expected: 5,
                found: 4
            }
        );
        let mut bad = p3.clone();
        bad[2].y = f64::NAN;
        let e = pnp::solve(&bad, &p2, &k, m, Some(&cov)).unwrap_err();
        assert_eq!(
            e,
            PnpError::NonFinite {
                what: "points3d",
                index: 2
            }
        );
        let mut bad2 = p2.clone();
        bad2[4].x = f64::INFINITY;
        let e = pnp::solve(&p3, &bad2, &k, m, Some(&cov)).unwrap_err();
        assert_eq!(
            e,
            PnpError::NonFinite {
                what: "points2d",
                index: 4
            }
        );
        let e = pnp::solve(&p3, &p2, &Intrinsics { fx: 0.0, ..k }, m, Some(&cov)).unwrap_err();
        assert_eq!(e, PnpError::Intrinsics { what: "fx", found: 0.0 });
        let e = pnp::solve(&p3, &p2, &Intrinsics { cy: f64::NAN, ..k }, m, Some(&cov)).unwrap_err();
        assert!(matches!(e, PnpError::Intrinsics { what: "cy", .. }));
    }
    let e = pnp::solve(&p3, &p2, &k, Method::Uncertainty, None).unwrap_err();
    assert_eq!(
        e,
        PnpError::CountMismatch {
            what: "covariance",
            expected: 5,
            found: 0
        }
    );
    let e = pnp::solve(&p3, &p2, &k, Method::Uncertainty, Some(&[[[0.0; 2]; 2]; 5])).unwrap_err();
    assert!(matches!(e, PnpError::Degenerate { .. }));
    let e = pnp::solve(
        &p3,
        &p2,
        &k,
        Method::Ransac(RansacOptions {
            threshold_px: -1.0,
            ..Default::default()
        }),
        None,
    )
    .unwrap_err();
    assert!(matches!(
        e,
        PnpError::Options {
            what: "threshold_px",
            ..
        }
    ));
    // Coincident points: degenerate, not a panic.
    let same = vec![DVec3::new(0.0, 0.0, 5.0); 6];
    let px = vec![DVec2::new(320.0, 240.0); 6];
    for m in [
        Method::Epnp,
        Method::Iterative,
        Method::Ransac(RansacOptions::default()),
    ] {
        assert!(
            matches!(pnp::solve(&same, &px, &k, m, None), Err(PnpError::Degenerate { .. })),
            "{m:?}"
        );
    }
    assert!(matches!(
        pnp::p3p(&same[..3], &px[..3], &k),
        Err(PnpError::Degenerate { .. })
    ));
    // Errors display their fields.
    assert_eq!(
        PnpError::TooFewPoints {
            method: "epnp",
            needed: 4,
            found: 3
        }
        .to_string(),
        "epnp: needs at least 4 points, found 3"
    );
}
