//! The paths MaxViT's speed rests on, each against a CPU reference in f64 (the model's own
//! agreement with torchvision is tests/maxvit_golden.rs): packed attention of 49-token
//! windows read in place from the fused projection (and its permute + sdpa form), the
//! one-invocation-per-row layer norm, broadcasting binary ops over collapsed rows and 1 × 1
//! convolutions run as matmuls.

mod common;

use posefuse::engine::{AttentionKernel, CompiledGraph, ConvOptions, Graph, UnaryOp};

/// Deterministic values in [-1, 1).
fn data(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 33) as f64 / (1u64 << 31) as f64 * 2.0 - 1.0) as f32
        })
        .collect()
}

/// Builds `f`'s graph over inputs `x0, x1, …` and returns output `out`.
fn run(
    inputs: &[(&[usize], &[f32])],
    kernel: AttentionKernel,
    f: impl Fn(&mut Graph, &[posefuse::engine::Value]) -> posefuse::engine::Value,
) -> Vec<f32> {
    let gpu = common::gpu();
    let mut g = Graph::new();
    g.set_attention_kernel(kernel);
    let names: Vec<String> = (0..inputs.len()).map(|i| format!("x{i}")).collect();
    let values: Vec<_> = inputs
        .iter()
        .zip(&names)
        .map(|((dims, _), n)| g.input(n, dims).unwrap())
        .collect();
    let y = f(&mut g, &values);
    g.output("out", y).unwrap();
    let mut c = CompiledGraph::compile(&gpu, &g).unwrap();
    let feed: Vec<(&str, &[f32])> = names.iter().zip(inputs).map(|(n, (_, d))| (n.as_str(), *d)).collect();
    c.run_with(&feed).unwrap();
    c.read_output("out").unwrap()
}

/// `softmax(scale · q kᵀ + bias[h]) v` per (sequence, head) from `(N, T, 3, H, d)`.
fn attention_reference(
    qkv: &[f32],
    bias: Option<&[f32]>,
    n: usize,
    t: usize,
    heads: usize,
    d: usize,
    scale: f64,
) -> Vec<f32> {
    let c = heads * d;
    let at = |s: usize, b: usize, tok: usize, h: usize, i: usize| qkv[(b * t + tok) * 3 * c + s * c + h * d + i] as f64;
    let mut out = vec![0f32; n * t * c];
    for b in 0..n {
        for h in 0..heads {
            for qi in 0..t {
                let scores: Vec<f64> = (0..t)
                    .map(|kj| {
                        let dot: f64 = (0..d).map(|i| at(0, b, qi, h, i) * at(1, b, kj, h, i)).sum();
                        dot * scale + bias.map_or(0.0, |bb| bb[(h * t + qi) * t + kj] as f64)
                    })
                    .collect();
                let m = scores.iter().cloned().fold(f64::MIN, f64::max);
                let p: Vec<f64> = scores.iter().map(|s| (s - m).exp()).collect();
                let sum: f64 = p.iter().sum();
                for i in 0..d {
                    let v: f64 = (0..t).map(|kj| p[kj] * at(2, b, kj, h, i)).sum();
                    out[(b * t + qi) * c + h * d + i] = (v / sum) as f32;
                }
            }
        }
    }
    out
}

#[test]
fn packed_attention_matches_the_reference() {
    // MaxViT's windows (49 tokens, heads of 32) with the bias; without it; a head dimension
    // below 32; a sequence longer than the kernel takes (the permute + sdpa fallback).
    for (n, t, heads, d, with_bias) in [
        (5, 49, 3, 32, true),
        (3, 49, 2, 32, false),
        (4, 20, 3, 12, true),
        (2, 70, 2, 32, true),
    ] {
        let qkv = data(n * t * 3 * heads * d, 1);
        let bias = data(heads * t * t, 2);
        let scale = 1.0 / ((heads * d) as f64).sqrt();
        let want = attention_reference(&qkv, with_bias.then_some(&bias[..]), n, t, heads, d, scale);
        let qkv_dims = [n, t, 3 * heads * d];
        let bias_dims = [1, heads, t, t];
        for kernel in [AttentionKernel::Auto, AttentionKernel::Flash] {
            let inputs: Vec<(&[usize], &[f32])> = if with_bias {
                vec![(&qkv_dims, &qkv), (&bias_dims, &bias)]
            } else {
                vec![(&qkv_dims, &qkv)]
            };
            let got = run(&inputs, kernel, |g, v| {
                g.packed_attention(v[0], heads, v.get(1).copied(), scale as f32)
                    .unwrap()
            });
            common::assert_close(
                &format!("packed attention n {n} t {t} heads {heads} d {d} bias {with_bias} {kernel:?}"),
                &got,
                &want,
                1e-5,
            );
        }
    }
}

#[test]
fn many_short_rows_layer_norm_matches_the_reference() {
    let (rows, len) = (300, 64);
    let x = data(rows * len, 3);
    let (w, b) = (data(len, 4), data(len, 5));
    let mut want = vec![0f32; rows * len];
    for r in 0..rows {
        let row = &x[r * len..(r + 1) * len];
        let mean = row.iter().map(|&v| v as f64).sum::<f64>() / len as f64;
        let var = row.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / len as f64;
        for c in 0..len {
            want[r * len + c] = (((row[c] as f64 - mean) / (var + 1e-5).sqrt()) * w[c] as f64 + b[c] as f64) as f32;
        }
    }
    let got = run(
        &[(&[rows, len], &x), (&[len], &w), (&[len], &b)],
        AttentionKernel::Auto,
        |g, v| g.layer_norm(v[0], Some(v[1]), Some(v[2]), 1e-5).unwrap(),
    );
    common::assert_close("layer norm 300 x 64", &got, &want, 1e-5);
}

#[test]
fn broadcasting_binary_ops_over_collapsed_rows_match_the_reference() {
    // (B, C, H, W) · (B, C, 1, 1) (squeeze-excitation's scale), + (C, 1, W), − (1, 1, H, W).
    let a_dims = [2, 6, 7, 9];
    let a = data(2 * 6 * 7 * 9, 6);
    for (b_dims, b_strides) in [
        (vec![2, 6, 1, 1], [6, 1, 0, 0]),
        (vec![6, 1, 9], [0, 9, 0, 1]),
        (vec![1, 1, 7, 9], [0, 0, 9, 1]),
    ] {
        let b = data(b_dims.iter().product(), 7);
        let mut want = vec![0f32; a.len()];
        for (i, w) in want.iter_mut().enumerate() {
            let idx = [i / (6 * 63), (i / 63) % 6, (i / 9) % 7, i % 9];
            let j: usize = idx.iter().zip(&b_strides).map(|(x, s)| x * s).sum();
            *w = a[i] * b[j] + b[j];
        }
        let got = run(&[(&a_dims, &a), (&b_dims, &b)], AttentionKernel::Auto, |g, v| {
            let m = g.mul(v[0], v[1]).unwrap();
            g.add(m, v[1]).unwrap()
        });
        common::assert_close(&format!("a · b + b, b {b_dims:?}"), &got, &want, 1e-6);
    }
}

#[test]
fn pointwise_convolution_as_matmul_matches_the_reference() {
    let (batch, cin, cout, h, w) = (2, 20, 24, 5, 7);
    let x = data(batch * cin * h * w, 8);
    let weight = data(cout * cin, 9);
    let bias = data(cout, 10);
    let mut want = vec![0f32; batch * cout * h * w];
    for b in 0..batch {
        for o in 0..cout {
            for p in 0..h * w {
                let s: f64 = (0..cin)
                    .map(|i| weight[o * cin + i] as f64 * x[(b * cin + i) * h * w + p] as f64)
                    .sum::<f64>()
                    + bias[o] as f64;
                want[(b * cout + o) * h * w + p] = s.max(0.0) as f32;
            }
        }
    }
    let got = run(
        &[
            (&[batch, cin, h, w], &x),
            (&[cout, cin, 1, 1], &weight),
            (&[cout], &bias),
        ],
        AttentionKernel::Auto,
        |g, v| {
            let one = ConvOptions::conv2d([1, 1], [0, 0]);
            g.convolution(v[0], v[1], Some(v[2]), &one, UnaryOp::Relu).unwrap()
        },
    );
    common::assert_close("1 x 1 convolution + ReLU", &got, &want, 1e-5);
}
