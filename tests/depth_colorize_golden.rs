//! mm-PVNet's depth colourisation (`Graph::colorize_depth`) against
//! tools/ref/gen_depth_colorize.py (NumPy in float32 in the definition's order, OpenCV's
//! `applyColorMap(u, COLORMAP_JET)` for the colours): `jet_colormap` equals cv2's table on all
//! 256 levels; every pixel's colour equals the reference exactly (as u8 = round(255 v)); d_ref
//! within 1e-6 relative and `found` equal, on a blob with tied distances, zero-depth holes,
//! NaN / Inf / negative depths and a mask at exactly the threshold, an empty mask, a mask
//! without valid depth and one with only 7 valid depths. Large images (480 × 640, 1080 × 1920,
//! several tiles and merge levels) against a host implementation of the same definition;
//! every bad input a typed error.

mod common;

use posefuse::engine::{
    jet_colormap, ColorizeOptions, CompiledGraph, DType, Graph, GraphError, COLORIZE_MAX_NEIGHBOURS,
};

/// Runs the op: (image (B, 3, H, W), reference (B, 2)).
fn run(mask: &[f32], depth: &[f32], dims: [usize; 3], options: ColorizeOptions) -> (Vec<f32>, Vec<f32>) {
    let mut g = Graph::new();
    let m = g.input("mask", &dims).unwrap();
    let d = g.input("depth", &dims).unwrap();
    let out = g.colorize_depth(m, d, options).unwrap();
    g.output("image", out.image).unwrap();
    g.output("reference", out.reference).unwrap();
    let mut c = CompiledGraph::compile(&common::gpu(), &g).unwrap();
    c.set_input("mask", mask).unwrap();
    c.set_input("depth", depth).unwrap();
    let r = c.run_and_read(&["image", "reference"]).unwrap();
    assert_eq!(
        c.output("image").unwrap().shape().dims(),
        &[dims[0], 3, dims[1], dims[2]]
    );
    assert_eq!(c.output("reference").unwrap().shape().dims(), &[dims[0], 2]);
    (r.f32("image").unwrap(), r.f32("reference").unwrap())
}

/// The GPU's channel values as the u8 levels they hold (value · 255, which must be whole).
fn as_u8(image: &[f32]) -> Vec<u8> {
    image
        .iter()
        .map(|&v| {
            let u = (v * 255.0).round();
            assert!(
                (v * 255.0 - u).abs() < 1e-3 && (0.0..=255.0).contains(&u),
                "{v} is no u8 / 255"
            );
            u as u8
        })
        .collect()
}

/// The definition on the host (the rustdoc of `Graph::colorize_depth`), for one image:
/// (RGB image (3, H, W) as u8, [d_ref, found]).
fn host(mask: &[f32], depth: &[f32], h: usize, w: usize, o: ColorizeOptions) -> (Vec<u8>, [f32; 2]) {
    let valid = |d: f32| d.is_finite() && d > 0.0;
    let (mut n, mut sx, mut sy) = (0u64, 0u64, 0u64);
    for (p, &m) in mask.iter().enumerate() {
        if m > o.mask_threshold {
            n += 1;
            sx += (p % w) as u64;
            sy += (p / w) as u64;
        }
    }
    assert!(sx <= u32::MAX as u64 && sy <= u32::MAX as u64);
    let (cx, cy) = if n > 0 {
        (sx as f32 / n as f32, sy as f32 / n as f32)
    } else {
        (0.0, 0.0)
    };
    let mut keys: Vec<(u32, usize)> = (0..h * w)
        .filter(|&p| mask[p] > o.mask_threshold && valid(depth[p]))
        .map(|p| {
            let dx = (p % w) as f32 - cx;
            let dy = (p / w) as f32 - cy;
            let (sx, sy) = (dx * dx, dy * dy);
            ((sx + sy).to_bits(), p)
        })
        .collect();
    keys.sort_unstable();
    keys.truncate(o.neighbours);
    let mut sum = 0f32;
    for &(_, p) in &keys {
        sum += depth[p];
    }
    let d_ref = if keys.is_empty() { 0.0 } else { sum / keys.len() as f32 };
    let found = if keys.is_empty() { 0.0 } else { 1.0 };
    let half = o.diameter / 2.0;
    let scale = 255f32 / (1.5f32 * o.diameter);
    let jet = jet_colormap();
    let mut image = vec![0u8; 3 * h * w];
    for (p, &raw) in depth.iter().enumerate() {
        let d = if valid(raw) { raw } else { 0.0 };
        let rel = (d - d_ref).clamp(-half, o.diameter);
        let u = ((rel + half) * scale).round_ties_even().clamp(0.0, 255.0) as usize;
        for (c, &v) in jet[u].iter().enumerate() {
            image[c * h * w + p] = v;
        }
    }
    (image, [d_ref, found])
}

#[test]
fn the_jet_table_is_opencvs() {
    let fx = common::fixture("depth_colorize.safetensors");
    let (shape, want) = fx.i32("jet").unwrap();
    assert_eq!(shape, [256, 3]);
    let got: Vec<i32> = jet_colormap().iter().flatten().map(|&c| c as i32).collect();
    let differ: Vec<usize> = (0..256)
        .filter(|&u| got[3 * u..3 * u + 3] != want[3 * u..3 * u + 3])
        .collect();
    assert!(differ.is_empty(), "levels {differ:?} differ from cv2's COLORMAP_JET");
    // The ends and the middle, as OpenCV draws them (RGB).
    assert_eq!(jet_colormap()[0], [0, 0, 128]);
    assert_eq!(jet_colormap()[255], [128, 0, 0]);
}

#[test]
fn colorize_depth_matches_the_numpy_reference() {
    let fx = common::fixture("depth_colorize.safetensors");
    let opts: serde_json::Value = serde_json::from_str(&fx.metadata()["options"]).unwrap();
    let options = ColorizeOptions {
        diameter: opts["diameter"].as_f64().unwrap() as f32,
        mask_threshold: opts["mask_threshold"].as_f64().unwrap() as f32,
        neighbours: opts["neighbours"].as_u64().unwrap() as usize,
    };
    let (ms, mask) = fx.f32("mask").unwrap();
    let (_, depth) = fx.f32("depth").unwrap();
    let (_, want_image) = fx.i32("image").unwrap();
    let (_, want_ref) = fx.f32("reference").unwrap();
    let dims = [ms[0], ms[1], ms[2]];
    let (image, reference) = run(&mask, &depth, dims, options);
    let got = as_u8(&image);
    let hw = dims[1] * dims[2];
    let mut wrong = Vec::new();
    for (i, (&g, &w)) in got.iter().zip(&want_image).enumerate() {
        if g as i32 != w {
            let (b, c, p) = (i / (3 * hw), (i / hw) % 3, i % hw);
            wrong.push(format!(
                "image {b} channel {c} pixel ({}, {}): {g} vs {w}",
                p % dims[2],
                p / dims[2]
            ));
        }
    }
    assert!(
        wrong.is_empty(),
        "{} of {} values differ:\n{}",
        wrong.len(),
        got.len(),
        wrong[..wrong.len().min(20)].join("\n")
    );
    for b in 0..dims[0] {
        let (g, w) = (&reference[2 * b..2 * b + 2], &want_ref[2 * b..2 * b + 2]);
        println!("image {b}: d_ref {} (reference {}), found {}", g[0], w[0], g[1]);
        assert_eq!(g[1], w[1], "image {b}: found");
        assert!(
            (g[0] - w[0]).abs() <= 1e-6 * w[0].abs(),
            "image {b}: d_ref {} vs {}",
            g[0],
            w[0]
        );
        // The host definition agrees too.
        let at = b * hw..(b + 1) * hw;
        let (host_image, host_ref) = host(&mask[at.clone()], &depth[at], dims[1], dims[2], options);
        assert_eq!(host_ref[0].to_bits(), g[0].to_bits(), "image {b}: host d_ref");
        assert_eq!(
            host_image[..],
            got[3 * b * hw..3 * (b + 1) * hw],
            "image {b}: host image"
        );
    }
    assert_eq!(
        [reference[1], reference[3], reference[5], reference[7]],
        [1.0, 0.0, 0.0, 1.0]
    );
}

/// A disk of `radius` around (cx, cy) over a tilted plane with an object bump, dropouts inside
/// and out.
fn scene(h: usize, w: usize, cx: f64, cy: f64, radius: f64, seed: u64) -> (Vec<f32>, Vec<f32>) {
    let mut mask = vec![0f32; h * w];
    let mut depth = vec![0f32; h * w];
    let mut state = seed;
    let mut next = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 40) as f64 / (1u64 << 24) as f64
    };
    for y in 0..h {
        for x in 0..w {
            let p = y * w + x;
            let r = ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)).sqrt() / radius;
            let noise = 0.004 * (next() - 0.5);
            let d = if r <= 1.0 {
                mask[p] = 1.0;
                0.9 - 0.05 * (1.0 - r * r).sqrt()
            } else {
                1.3 + 0.0005 * y as f64
            };
            depth[p] = if next() < 0.05 { 0.0 } else { (d + noise) as f32 };
        }
    }
    (mask, depth)
}

fn check_large(h: usize, w: usize, batch: &[(f64, f64, f64)], options: ColorizeOptions) {
    let (mut mask, mut depth) = (Vec::new(), Vec::new());
    for (i, &(cx, cy, r)) in batch.iter().enumerate() {
        let (m, d) = scene(h, w, cx, cy, r, 7 + i as u64);
        mask.extend(m);
        depth.extend(d);
    }
    let started = std::time::Instant::now();
    let (image, reference) = run(&mask, &depth, [batch.len(), h, w], options);
    println!(
        "{} × {h} × {w}, K = {}: {:.2?}",
        batch.len(),
        options.neighbours,
        started.elapsed()
    );
    let got = as_u8(&image);
    let hw = h * w;
    for b in 0..batch.len() {
        let at = b * hw..(b + 1) * hw;
        let (want, want_ref) = host(&mask[at.clone()], &depth[at], h, w, options);
        assert_eq!(reference[2 * b + 1], want_ref[1], "{h} × {w} image {b}: found");
        assert_eq!(
            reference[2 * b].to_bits(),
            want_ref[0].to_bits(),
            "{h} × {w} image {b}: d_ref {} vs {}",
            reference[2 * b],
            want_ref[0]
        );
        let differ = got[3 * b * hw..3 * (b + 1) * hw]
            .iter()
            .zip(&want)
            .filter(|(g, w)| g != w)
            .count();
        assert_eq!(differ, 0, "{h} × {w} image {b}: {differ} values differ");
    }
}

#[test]
fn large_images_match_the_host_definition() {
    let options = ColorizeOptions {
        diameter: 0.2,
        ..Default::default()
    };
    // 75 tiles per image: one merge level (K = 10), two with K = 64; an empty image.
    let batch = [(320.0, 240.0, 90.0), (101.3, 377.9, 60.0), (-500.0, -500.0, 1.0)];
    check_large(480, 640, &batch, options);
    check_large(
        480,
        640,
        &batch[..2],
        ColorizeOptions {
            neighbours: COLORIZE_MAX_NEIGHBOURS,
            ..options
        },
    );
    // 1080 × 1920: 507 tiles, Σx near 2³¹.
    check_large(1080, 1920, &[(960.0, 540.0, 500.0)], options);
}

#[test]
fn bad_inputs_are_typed_errors() {
    let mut g = Graph::new();
    let m = g.input("mask", &[2, 8, 8]).unwrap();
    let d = g.input("depth", &[2, 8, 8]).unwrap();
    let other = g.input("other", &[2, 8, 9]).unwrap();
    let flat = g.input("flat", &[8, 8]).unwrap();
    let ints = g.input_i32("ints", &[2, 8, 8]).unwrap();
    let ok = ColorizeOptions::default();
    assert_eq!(
        ok,
        ColorizeOptions {
            diameter: 0.1,
            mask_threshold: 0.5,
            neighbours: 10
        }
    );
    assert!(matches!(
        g.colorize_depth(m, other, ok),
        Err(GraphError::Shape { ref what, .. }) if what == "mask and depth"
    ));
    assert!(matches!(
        g.colorize_depth(flat, flat, ok),
        Err(GraphError::Shape { ref what, .. }) if what == "mask and depth"
    ));
    assert!(matches!(
        g.colorize_depth(ints, d, ok),
        Err(GraphError::DType { ref operand, expected: DType::F32, found: DType::I32, .. }) if operand == "mask"
    ));
    assert!(matches!(
        g.colorize_depth(m, ints, ok),
        Err(GraphError::DType { ref operand, .. }) if operand == "depth"
    ));
    for diameter in [0.0, -0.1, f32::NAN, f32::INFINITY] {
        let e = g.colorize_depth(m, d, ColorizeOptions { diameter, ..ok });
        assert!(
            matches!(e, Err(GraphError::Value { ref what, .. }) if what == "diameter"),
            "diameter {diameter}: {e:?}"
        );
    }
    for neighbours in [0, COLORIZE_MAX_NEIGHBOURS + 1] {
        let e = g.colorize_depth(m, d, ColorizeOptions { neighbours, ..ok });
        assert!(
            matches!(e, Err(GraphError::Value { ref what, ref found, .. }) if what == "neighbours" && *found == neighbours.to_string()),
            "neighbours {neighbours}: {e:?}"
        );
    }
    let e = g.colorize_depth(
        m,
        d,
        ColorizeOptions {
            mask_threshold: f32::NAN,
            ..ok
        },
    );
    assert!(
        matches!(e, Err(GraphError::Value { ref what, .. }) if what == "mask_threshold"),
        "{e:?}"
    );
    // Sums that could pass 2³² − 1: a 4K frame.
    let big = g.input("big", &[1, 2160, 3840]).unwrap();
    assert!(matches!(
        g.colorize_depth(big, big, ok),
        Err(GraphError::Shape { ref what, .. }) if what == "image"
    ));
    // The largest neighbour count and 1 build.
    for neighbours in [1, COLORIZE_MAX_NEIGHBOURS] {
        g.colorize_depth(m, d, ColorizeOptions { neighbours, ..ok }).unwrap();
    }
}

#[test]
fn half_levels_round_to_even() {
    // D = 170/256 makes s = 255 / (1.5 D) = 256 exactly; with no foreground d_ref = 0 and
    // depth (2k + 1 − 170)/512 lands on u = k + 0.5 exactly (k = 85..=254: positive depths).
    let diameter = 170.0 / 256.0;
    let options = ColorizeOptions {
        diameter,
        ..Default::default()
    };
    assert_eq!(255f32 / (1.5f32 * diameter), 256.0);
    let levels: Vec<usize> = (85..=254).collect();
    let depth: Vec<f32> = levels.iter().map(|&k| (2 * k + 1 - 170) as f32 / 512.0).collect();
    let mask = vec![0f32; depth.len()];
    let (image, reference) = run(&mask, &depth, [1, 1, depth.len()], options);
    assert_eq!(reference, [0.0, 0.0]);
    let got = as_u8(&image);
    let jet = jet_colormap();
    let n = depth.len();
    for (p, &k) in levels.iter().enumerate() {
        let even = k + k % 2;
        let rgb = [got[p], got[n + p], got[2 * n + p]];
        assert_eq!(rgb, jet[even], "u = {k}.5 must round to {even}");
    }
}
