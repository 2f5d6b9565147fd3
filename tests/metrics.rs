//! MPJPE and PA-MPJPE against NumPy (float64 SVD, SPIN's similarity alignment) from
//! tools/ref/gen_metrics.py: relative error below 1e-5, or absolute below 1e-6 for errors
//! near zero. Host code, no GPU.

mod common;

use posefuse::metrics;

fn poses(data: &[f32], shape: &[usize]) -> Vec<Vec<[f32; 3]>> {
    let j = shape[1];
    data.chunks(j * 3)
        .map(|p| p.chunks(3).map(|c| [c[0], c[1], c[2]]).collect())
        .collect()
}

#[test]
fn mpjpe_and_pa_mpjpe_match_numpy() {
    let fx = common::fixture("metrics.safetensors");
    for case in [
        "noisy_similarity",
        "mirror",
        "exact_similarity",
        "collinear",
        "all_equal",
    ] {
        let (ps, pd) = fx.f32(&format!("{case}.pred")).unwrap();
        let (gs, gd) = fx.f32(&format!("{case}.gt")).unwrap();
        let (_, want) = fx.f32(&format!("{case}.errors")).unwrap();
        let (pred, gt) = (poses(&pd, &ps), poses(&gd, &gs));
        for (i, (p, g)) in pred.iter().zip(&gt).enumerate() {
            let got = [metrics::mpjpe(p, g).unwrap(), metrics::pa_mpjpe(p, g).unwrap()];
            for (k, name) in ["MPJPE", "PA-MPJPE"].iter().enumerate() {
                let w = want[i * 2 + k] as f64;
                let ok = (got[k] - w).abs() <= 1e-5 * w.abs() || (got[k] - w).abs() <= 1e-6;
                assert!(ok, "{case}[{i}] {name}: {} vs numpy {w}", got[k]);
            }
        }
    }
}

#[test]
fn alignment_properties() {
    let fx = common::fixture("metrics.safetensors");
    let (gs, gd) = fx.f32("mirror.gt").unwrap();
    let (ps, pd) = fx.f32("mirror.pred").unwrap();
    let (pred, gt) = (poses(&pd, &ps), poses(&gd, &gs));
    // A mirror image cannot be aligned away: no reflection is allowed.
    assert!(metrics::pa_mpjpe(&pred[0], &gt[0]).unwrap() > 0.05);
    // PA-MPJPE never exceeds MPJPE.
    let (m, pa) = metrics::evaluate(&pred, &gt).unwrap();
    assert!(pa <= m, "{pa} > {m}");
    assert!(matches!(
        metrics::mpjpe(&pred[0], &gt[0][..5]),
        Err(metrics::MetricsError::Shape { .. })
    ));
    assert!(matches!(
        metrics::evaluate(&[], &[]),
        Err(metrics::MetricsError::Shape { .. })
    ));
}

/// The per-joint errors (`eval --per-joint`) average to MPJPE and PA-MPJPE, and each is the
/// joint's own distance.
#[test]
fn per_joint_errors_average_to_the_metrics() {
    let fx = common::fixture("metrics.safetensors");
    let (ps, pd) = fx.f32("noisy_similarity.pred").unwrap();
    let (gs, gd) = fx.f32("noisy_similarity.gt").unwrap();
    let (pred, gt) = (poses(&pd, &ps), poses(&gd, &gs));
    for (p, g) in pred.iter().zip(&gt) {
        let e = metrics::joint_errors(p, g).unwrap();
        let pa = metrics::pa_joint_errors(p, g).unwrap();
        assert_eq!(e.len(), p.len());
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        assert!((mean(&e) - metrics::mpjpe(p, g).unwrap()).abs() < 1e-12);
        assert!((mean(&pa) - metrics::pa_mpjpe(p, g).unwrap()).abs() < 1e-12);
        let d0 = (0..3)
            .map(|k| (p[0][k] as f64 - g[0][k] as f64).powi(2))
            .sum::<f64>()
            .sqrt();
        assert_eq!(e[0], d0);
    }
    assert!(matches!(
        metrics::joint_errors(&pred[0], &gt[0][..3]),
        Err(metrics::MetricsError::Shape { .. })
    ));
}
