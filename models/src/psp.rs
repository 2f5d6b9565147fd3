//! The image branch DenseFusion and DTTDNet share (j96w/DenseFusion `lib/pspnet.py` +
//! `lib/extractors.py`; augcog/DTTD2 `model/pspnet.py` + `model/resnet.py`, the same code with
//! other widths): a PSPNet on a ResNet-18 **without batch norm**, gathered at the chosen
//! pixels.
//!
//! - Backbone: conv 7×7/2 (no bias) → ReLU → max-pool 3/2 → layer1..4 of basic blocks
//!   (conv → ReLU → conv, + identity or 1×1 downsample, ReLU). layer3 and layer4 keep stride 1;
//!   only their block 1 is dilated (2 and 4): the originals' `_make_layer` builds block 0
//!   without the dilation argument, and its 1×1 downsample has stride 1. Output stride 8.
//! - PSP: adaptive average pools 1, 2, 3, 6 (each two small constant pooling matrices, rows
//!   and columns, applied by matmuls: the engine has no adaptive pool, and PyTorch's
//!   overlapping bins at sizes that do not divide the map are exact that way) → 1×1 conv
//!   512 → 512 without bias → bilinear upsampling with `align_corners = False`
//!   (`F.upsample` / `F.interpolate`'s default) → concat with the features (2560) → 1×1 conv
//!   to 1024 (bias) → ReLU.
//! - Up-blocks: ×2 bilinear (`align_corners = True`) → conv 3×3 (bias) → PReLU (one
//!   parameter), widths `up` (DenseFusion 256, 64, 64; DTTDNet 512, 256, 256).
//! - `final`: 1×1 conv → `out_dim` (32; DTTDNet 256) → LogSoftmax over channels.
//!
//! `final` and the LogSoftmax act on each pixel alone, so they run after the gather, on the
//! N chosen pixels only (the same numbers; the full-resolution map is never normalised).
//! The PSP `classifier.*` (Linear 256 → 256 → classes) is in both checkpoints and never run:
//! its keys are read (so a converted checkpoint matches the key list) and dropped.
//!
//! # Shapes
//! `image (B, 3, H, W)` (H, W multiples of 8), i32 `choose (B, N)` (row-major indices into
//! the H·W crop) → `(B, N, out_dim)`.

use posefuse_engine::nn::{Conv, Linear, WeightScope};
use posefuse_engine::{BinaryOp, ConvOptions, Graph, GraphError, ReduceOp, UnaryOp, Value};
use serde::Deserialize;

use crate::resnet::BasicBlock;
use crate::{check_size, ModelError, MAX_CONFIG_COUNT};

/// Widths of the image branch (every key optional; defaults: DenseFusion's).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
#[non_exhaustive]
pub struct PspConfig {
    /// Output channels of `up_1`, `up_2`, `up_3`.
    pub up: [usize; 3],
    /// Channels of `final` (the per-point colour embedding).
    pub out_dim: usize,
    /// Classes of the unused PSP `classifier` (its last layer's rows).
    pub classes: usize,
}

impl Default for PspConfig {
    /// DenseFusion: up 256, 64, 64, `final` 32, classifier 21 classes.
    fn default() -> Self {
        PspConfig {
            up: [256, 64, 64],
            out_dim: 32,
            classes: 21,
        }
    }
}

impl PspConfig {
    /// DTTDNet's branch: up 512, 256, 256, `final` 256.
    pub fn dttdnet() -> Self {
        PspConfig {
            up: [512, 256, 256],
            out_dim: 256,
            classes: 21,
        }
    }

    /// Every width 1 to [`MAX_CONFIG_COUNT`].
    pub fn validate(&self, model: &'static str) -> Result<(), ModelError> {
        for (i, &c) in self.up.iter().enumerate() {
            check_size(model, format!("image.up[{i}]"), c, 1, MAX_CONFIG_COUNT)?;
        }
        check_size(model, "image.out_dim", self.out_dim, 1, MAX_CONFIG_COUNT)?;
        check_size(model, "image.classes", self.classes, 1, MAX_CONFIG_COUNT)?;
        Ok(())
    }
}

/// The PSP pooling sizes.
const SIZES: [usize; 4] = [1, 2, 3, 6];
/// Channels of layer4 (`psp_size`).
const PSP_SIZE: usize = 512;
/// Channels after the PSP bottleneck.
const BOTTLENECK: usize = 1024;

/// A no-BN basic block: `dilation` on both 3×3 convolutions (padding = dilation).
fn basic_block(
    mut w: WeightScope,
    cin: usize,
    c: usize,
    stride: usize,
    dilation: usize,
) -> Result<BasicBlock, GraphError> {
    let k3 = |s: usize| ConvOptions::conv2d([s, s], [dilation, dilation]).dilation2d([dilation, dilation]);
    let conv1 = Conv::load(w.pp("conv1"), cin, c, &[3, 3], k3(stride), false)?;
    let conv2 = Conv::load(w.pp("conv2"), c, c, &[3, 3], k3(1), false)?;
    let downsample = if stride != 1 || cin != c {
        let options = ConvOptions::conv2d([stride, stride], [0, 0]);
        Some(Conv::load(w.pp("downsample.0"), cin, c, &[1, 1], options, false)?)
    } else {
        None
    };
    Ok(BasicBlock {
        conv1,
        conv2,
        downsample,
    })
}

/// ×2 bilinear (align corners) → conv 3×3 → PReLU(1).
struct UpBlock {
    conv: Conv,
    prelu: Value,
}

impl UpBlock {
    /// Loads `up_i.conv` (`1.*`: the convolution, `2.weight`: PReLU's slope).
    fn new(mut w: WeightScope, cin: usize, c: usize) -> Result<Self, GraphError> {
        let conv = Conv::load(w.pp("1"), cin, c, &[3, 3], ConvOptions::conv2d([1, 1], [1, 1]), true)?;
        let prelu = w.pp("2").get("weight", &[1])?;
        Ok(UpBlock { conv, prelu })
    }

    fn forward(&self, g: &mut Graph, x: Value) -> Result<Value, GraphError> {
        let s = g.shape(x).to_vec();
        let x = g.upsample_bilinear(x, [2 * s[2], 2 * s[3]], true)?;
        let x = self.conv.forward(g, x, UnaryOp::None)?;
        prelu(g, x, self.prelu)
    }
}

/// `nn.PReLU` with one parameter: `relu(x) + a · min(x, 0)`.
fn prelu(g: &mut Graph, x: Value, a: Value) -> Result<Value, GraphError> {
    let pos = g.relu(x)?;
    let neg = g.sub(x, pos)?;
    let neg = g.mul(neg, a)?;
    g.add(pos, neg)
}

/// The loaded branch.
pub struct PspNet {
    stem: Conv,
    stages: Vec<Vec<BasicBlock>>,
    stage_convs: Vec<Conv>,
    bottleneck: Conv,
    up: Vec<UpBlock>,
    /// `final.0` as a linear layer over the gathered rows.
    final_rows: Linear,
}

impl PspNet {
    /// Loads the module `w` is at (DenseFusion `cnn.model.module`, DTTDNet `cnn.model`): its
    /// `feats.*`, `psp.*`, `up_{1,2,3}.conv.*`, `final.0.*` and the unused `classifier.*`.
    pub fn new(mut w: WeightScope, cfg: &PspConfig) -> Result<Self, GraphError> {
        let one = || ConvOptions::conv2d([1, 1], [0, 0]);
        // Loaded in the checkpoint's order: feats, psp, up_1..3, final, classifier.
        let mut f = w.pp("feats");
        let stem = Conv::load(
            f.pp("conv1"),
            3,
            64,
            &[7, 7],
            ConvOptions::conv2d([2, 2], [3, 3]),
            false,
        )?;
        let mut stages = Vec::new();
        let mut cin = 64;
        for (i, c) in [64, 128, 256, 512].into_iter().enumerate() {
            let stride = if i == 1 { 2 } else { 1 };
            // Block 0 of layer3 / layer4 is undilated; block 1 takes 2 / 4.
            let dilation = [1, 1, 2, 4][i];
            let mut layer = f.pp(format_args!("layer{}", i + 1));
            let b0 = basic_block(layer.pp(0), cin, c, stride, 1)?;
            let b1 = basic_block(layer.pp(1), c, c, 1, dilation)?;
            stages.push(vec![b0, b1]);
            cin = c;
        }
        drop(f);
        let mut psp = w.pp("psp");
        let stage_convs = (0..SIZES.len())
            .map(|i| {
                Conv::load(
                    psp.pp(format_args!("stages.{i}.1")),
                    PSP_SIZE,
                    PSP_SIZE,
                    &[1, 1],
                    one(),
                    false,
                )
            })
            .collect::<Result<Vec<_>, _>>()?;
        let cat = PSP_SIZE * (SIZES.len() + 1);
        let bottleneck = Conv::load(psp.pp("bottleneck"), cat, BOTTLENECK, &[1, 1], one(), true)?;
        drop(psp);
        let mut up = Vec::new();
        let mut c = BOTTLENECK;
        for (i, &o) in cfg.up.iter().enumerate() {
            up.push(UpBlock::new(w.pp(format_args!("up_{}.conv", i + 1)), c, o)?);
            c = o;
        }
        let final_conv = Conv::load(w.pp("final.0"), c, cfg.out_dim, &[1, 1], one(), true)?;
        let final_rows = final_conv.pointwise(w.graph())?;
        // In the checkpoint, never run (see the module docs).
        let mut cls = w.pp("classifier");
        cls.read("0.weight", &[256, 256]);
        cls.read("0.bias", &[256]);
        cls.read("2.weight", &[cfg.classes, 256]);
        cls.read("2.bias", &[cfg.classes]);
        Ok(PspNet {
            stem,
            stages,
            stage_convs,
            bottleneck,
            up,
            final_rows,
        })
    }

    /// The branch up to `up_3`, gathered at `choose`, then `final` and LogSoftmax.
    ///
    /// # Shapes
    /// `image (B, 3, H, W)` (H, W multiples of 8), i32 `choose (B, N)` → `(B, N, out_dim)`.
    /// An index outside `[0, H·W)` gathers zeros (the runners check them on the host: see
    /// [`crate::densefusion::check_indices`]).
    pub fn forward(&self, g: &mut Graph, image: Value, choose: Value) -> Result<Value, GraphError> {
        let x = g.scoped("feats", |g| {
            let x = self.stem.forward(g, image, UnaryOp::Relu)?;
            let mut x = g.max_pool(x, &[3, 3], &[2, 2], &[1, 1])?;
            for (i, stage) in self.stages.iter().enumerate() {
                x = g.scoped(format_args!("layer{}", i + 1), |g| {
                    stage.iter().try_fold(x, |v, block| block.forward(g, v))
                })?;
            }
            Ok::<_, GraphError>(x)
        })?;
        let p = g.scoped("psp", |g| self.psp(g, x))?;
        let p = self.up.iter().enumerate().try_fold(p, |p, (i, up)| {
            g.scoped(format_args!("up_{}", i + 1), |g| up.forward(g, p))
        })?;
        // (B, C, H, W) → rows (B, H·W, C) → the chosen rows.
        let s = g.shape(p).to_vec();
        let rows = g.reshape(p, &[s[0] as isize, s[1] as isize, (s[2] * s[3]) as isize])?;
        let rows = g.transpose(rows, 1, 2)?;
        let picked = g.gather_rows(rows, choose)?;
        let logits = self.final_rows.forward(g, picked)?;
        g.scoped("final", |g| log_softmax(g, logits))
    }

    fn psp(&self, g: &mut Graph, f: Value) -> Result<Value, GraphError> {
        let s = g.shape(f).to_vec();
        let (h, w) = (s[2], s[3]);
        let mut priors = Vec::new();
        for (i, (&size, conv)) in SIZES.iter().zip(&self.stage_convs).enumerate() {
            let pooled = g.scoped(format_args!("stages.{i}"), |g| {
                // Separable: columns (B, C, h, w) · Pxᵀ (w, s), then rows Py (s, h) · that.
                let px = g.weight(&format!("psp.pool_{size}_of_{w}"), &[w, size], pool_matrix_t(size, w))?;
                let py = g.weight(&format!("psp.pool_{size}_of_{h}"), &[size, h], pool_matrix(size, h))?;
                let p = g.matmul(f, px)?;
                let p = g.matmul(py, p)?;
                let p = conv.forward(g, p, UnaryOp::None)?;
                g.upsample_bilinear(p, [h, w], false)
            })?;
            priors.push(pooled);
        }
        priors.push(f);
        let cat = g.concat(&priors, 1)?;
        self.bottleneck.forward(g, cat, UnaryOp::Relu)
    }
}

/// One axis of `adaptive_avg_pool2d` to `size` bins as a `(size, n)` matrix: PyTorch's bins
/// `[⌊i·n/size⌋, ⌈(i+1)·n/size⌉)` (overlapping where `size` does not divide `n`), each row
/// the bin's mean. The 2-D pool is this along the rows and along the columns.
fn pool_matrix(size: usize, n: usize) -> Vec<f32> {
    let mut m = vec![0f32; size * n];
    for i in 0..size {
        let (start, end) = (i * n / size, ((i + 1) * n).div_ceil(size));
        m[i * n + start..i * n + end].fill(1.0 / (end - start) as f32);
    }
    m
}

/// [`pool_matrix`] transposed, `(n, size)`.
fn pool_matrix_t(size: usize, n: usize) -> Vec<f32> {
    let m = pool_matrix(size, n);
    (0..n * size).map(|j| m[(j % size) * n + j / size]).collect()
}

/// LogSoftmax over the last axis: `z − ln Σ e^z` with `z = x − max x`.
///
/// The engine has no logarithm, so `ln s` (s = Σ e^z ∈ [1, C]) is computed from its
/// exponential: a start `k (s^{1/k} − 1)` (k = 1024; above `ln s` by at most `ln² s / 2k`,
/// 0.015 at C = 256) and two Newton steps on `e^y = s`, `y ← y − 1 + s e^{−y}` (the error
/// squares and halves each step: 1e-4, then below f32 rounding).
///
/// # Shapes
/// `(.., C)` → `(.., C)`.
pub fn log_softmax(g: &mut Graph, x: Value) -> Result<Value, GraphError> {
    const K: f32 = 1024.0;
    let m = g.reduce(ReduceOp::Max, x, -1, true)?;
    let z = g.sub(x, m)?;
    let e = g.activation(z, UnaryOp::Exp)?;
    let s = g.reduce(ReduceOp::Sum, e, -1, true)?;
    let inv_k = g.full(&[1], 1.0 / K)?;
    let root = g.binary(BinaryOp::Pow, s, inv_k)?;
    let root = g.activation(root, UnaryOp::AddScalar(-1.0))?;
    let mut y = g.activation(root, UnaryOp::Scale(K))?;
    for _ in 0..2 {
        let neg = g.activation(y, UnaryOp::Neg)?;
        let inv = g.activation(neg, UnaryOp::Exp)?;
        let step = g.mul(s, inv)?;
        let y1 = g.add(y, step)?;
        y = g.activation(y1, UnaryOp::AddScalar(-1.0))?;
    }
    g.sub(z, y)
}
