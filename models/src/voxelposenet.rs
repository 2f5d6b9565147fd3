//! VoxelPoseNet-SE (seed 003, section 2, Table 1): a 3-D U-Net with squeeze-and-excitation
//! that turns an occupancy grid and tiled 2-D keypoint scoremaps into 3-D keypoint score
//! volumes, with the side outputs of the original VoxelPoseNet (Zimmermann et al.,
//! lmb-freiburg/rgbd-pose3d) summed into the final one.
//!
//! ```text
//! SE(c):          fc1 = Linear(c, max(1, c/4)), fc2 = Linear(max(1, c/4), c)
//! EncBlock(i, c): conv1 = Conv3d(i, c, 3, pad 1); se1 = SE(i + c)
//!                 conv2 = Conv3d(i + c, c, 3, pad 1); se2 = SE(c)
//!                 y = se1(cat(x, relu(conv1 x))); y = se2(relu(conv2 y)); maxpool3d(y, 2)
//! enc1..3 = EncBlock(1 + K, c1), (c1, c2), (c2, c3)            # (c1, c2, c3) = (64, 128, 256)
//! d1 = se4(relu(conv4(cat(up1(p3), p2))))                     # up1: ConvT(c3, c3, 4, 2, 1)
//! d2 = se5(relu(conv5(cat(up2(d1), p1))))                     # up2: ConvT(c2, c2, 4, 2, 1)
//! s  = se_fin(relu(conv_fin(up_fin(d2))))                     # up_fin: ConvT(c1, c1, 4, 2, 1); conv_fin 1×1
//! side1 = side1.up(side1.conv(p3)), side2 = side2.up(side2.conv(d1))   # ConvT(K, K, 2f, f, f/2), f = 8, 4
//! scoremaps = s + side1 + side2
//! ```
//!
//! Keys are these attribute paths (`enc1.conv1.weight`, `enc1.se1.fc1.bias`, `up1.weight`,
//! `side1.conv.weight`, …). Volumes are `(B, C, D, H, W)` with (D, H, W) = camera (z, y, x).

use std::collections::HashMap;

use posefuse_engine::nn::{Conv, ConvTranspose, SqueezeExcitation, WeightScope};
use posefuse_engine::{
    budget, ConvOptions, Graph, MemoryBudget, UnaryOp, Value, WeightReader, Weights, ROOT_SEARCH_MAX_RADIUS,
};
use serde::Deserialize;

use crate::{check_size, input_shape, ModelError, MAX_CHUNKS, MAX_CONFIG_COUNT};

/// VoxelPoseNet-SE configuration (every key optional; defaults: the paper's S = 64, K = 18,
/// [`Config::default`]).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
#[non_exhaustive]
pub struct Config {
    /// K: keypoints (18 = OpenPose COCO-18; 14 keeps indices 0–13).
    pub num_keypoints: usize,
    /// S: voxels per axis (a multiple of 8).
    pub grid_size: usize,
    /// Voxel edge in metres.
    pub voxel_size: f32,
    /// Pixels searched around the root joint for a valid depth.
    pub root_search_radius: usize,
    /// Encoder widths (c1, c2, c3); (64, 128, 256) in the paper.
    pub channels: [usize; 3],
    /// The largest activation one chunk of the batch may hold (bytes); larger batches run
    /// element groups one after another. `None`: the device's budget when the graph is built
    /// for one ([`Config::for_budget`]), else [`MemoryBudget::PORTABLE`].
    pub chunk_bytes: Option<u64>,
}

impl Default for Config {
    /// The paper's network: K = 18 keypoints, S = 64 voxels of 3.4375 cm (a 2.2 m cube), a
    /// root search radius of 5 pixels, widths (64, 128, 256), chunks of the device's budget.
    fn default() -> Self {
        Config {
            num_keypoints: 18,
            grid_size: 64,
            voxel_size: 0.034375,
            root_search_radius: 5,
            channels: [64, 128, 256],
            chunk_bytes: None,
        }
    }
}

impl Config {
    /// This config for a device binding `budget` bytes per tensor: an absent `chunk_bytes`
    /// becomes the device's, so passes and chunks grow with what the device binds; validate
    /// the result (a budget below [`MemoryBudget::PORTABLE`] may not fit the grid).
    pub fn for_budget(&self, budget: MemoryBudget) -> Config {
        Config {
            chunk_bytes: Some(self.chunk_bytes.unwrap_or(budget.bytes())),
            ..self.clone()
        }
    }

    /// The bytes chunks and passes are sized to: `chunk_bytes`, else
    /// [`MemoryBudget::PORTABLE`]'s.
    pub fn budget_bytes(&self) -> u64 {
        self.chunk_bytes.unwrap_or(MemoryBudget::PORTABLE.bytes())
    }

    /// Parses the runner's JSON and [validates](Self::validate) it.
    pub fn from_json(v: &serde_json::Value) -> Result<Self, ModelError> {
        let cfg: Self = crate::deserialize(
            "voxelposenet",
            "JSON",
            "num_keypoints, grid_size, voxel_size, root_search_radius, channels, chunk_bytes",
            v,
        )?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every value ([`from_json`](Self::from_json), the runner and the RGB-D pipeline
    /// call it): `num_keypoints` and `channels` 1 to [`MAX_CONFIG_COUNT`];
    /// `root_search_radius` at most [`ROOT_SEARCH_MAX_RADIUS`]; `voxel_size` a normal
    /// positive length; `grid_size` a multiple of 8 from 8 to [`largest_grid`](Self::largest_grid)
    /// (one volume's largest activation within `chunk_bytes` and within
    /// [`MAX_ELEMENTS`](posefuse_engine::MAX_ELEMENTS) elements). All arithmetic is
    /// overflow-checked.
    pub fn validate(&self) -> Result<(), ModelError> {
        let err =
            |what: &str, expected: String, found: String| ModelError::config("voxelposenet", what, expected, found);
        check_size("voxelposenet", "num_keypoints", self.num_keypoints, 1, MAX_CONFIG_COUNT)?;
        for (i, &c) in self.channels.iter().enumerate() {
            check_size("voxelposenet", format!("channels[{i}]"), c, 1, MAX_CONFIG_COUNT)?;
        }
        if self.root_search_radius > ROOT_SEARCH_MAX_RADIUS {
            return Err(err(
                "root_search_radius",
                format!("at most {ROOT_SEARCH_MAX_RADIUS} pixels (squared distances exact in 32 bits)"),
                self.root_search_radius.to_string(),
            ));
        }
        if !(self.voxel_size.is_normal() && self.voxel_size > 0.0) {
            return Err(err(
                "voxel_size",
                "a normal positive length in metres".into(),
                self.voxel_size.to_string(),
            ));
        }
        let largest = self.largest_grid();
        if self.grid_size < 8 || !self.grid_size.is_multiple_of(8) || self.grid_size > largest {
            let found = match self.volume_floats() {
                Some(n) => format!("{} ({} floats per volume)", self.grid_size, n),
                None => format!("{} (the volume's size overflows)", self.grid_size),
            };
            return Err(err(
                "grid_size",
                match largest {
                    0 => format!(
                        "a multiple of 8; but even S = 8 does not fit chunk_bytes {} with K = {} and c1 = {}",
                        self.budget_bytes(), self.num_keypoints, self.channels[0]
                    ),
                    _ => format!(
                        "a multiple of 8, at least 8 and at most {largest} for chunk_bytes {} (one volume's largest activation, (1 + K + c1) · S³ floats, must fit it and stay within {} elements)",
                        self.budget_bytes(),
                        posefuse_engine::MAX_ELEMENTS
                    ),
                },
                found,
            ));
        }
        Ok(())
    }

    /// Floats of one volume's largest activation, (1 + K + c1) · S³ (the first block's
    /// concatenation); `None` when that overflows.
    fn volume_floats_at(&self, grid_size: usize) -> Option<usize> {
        [1usize, self.num_keypoints, self.channels[0]]
            .iter()
            .try_fold(0usize, |a, &b| a.checked_add(b))
            .and_then(|c| c.checked_mul(grid_size)?.checked_mul(grid_size)?.checked_mul(grid_size))
    }

    fn volume_floats(&self) -> Option<usize> {
        self.volume_floats_at(self.grid_size)
    }

    /// Whether one volume at `grid_size` fits: its largest activation within `chunk_bytes` and
    /// [`MAX_ELEMENTS`](posefuse_engine::MAX_ELEMENTS).
    fn fits(&self, grid_size: usize) -> bool {
        self.volume_floats_at(grid_size).is_some_and(|n| {
            n <= posefuse_engine::MAX_ELEMENTS && (n as u64).checked_mul(4).is_some_and(|b| b <= self.budget_bytes())
        })
    }

    /// The largest activation of one volume: the first block's concatenation, (1 + K + c1) · S³
    /// floats (every later tensor is smaller), in bytes; `usize::MAX` when that overflows
    /// (a config [`validate`](Self::validate) accepts never does).
    pub fn element_bytes(&self) -> usize {
        self.volume_floats()
            .and_then(|n| n.checked_mul(4))
            .unwrap_or(usize::MAX)
    }

    /// The largest S (a multiple of 8) whose volume fits `chunk_bytes` (and
    /// [`MAX_ELEMENTS`](posefuse_engine::MAX_ELEMENTS)); 0 when not even S = 8 does.
    pub fn largest_grid(&self) -> usize {
        // fits() is monotonic in S: bisect over multiples of 8 (S³ ≤ MAX_ELEMENTS bounds S by 1625).
        let (mut lo, mut hi) = (0usize, 1625 / 8 + 1);
        while hi - lo > 1 {
            let mid = (lo + hi) / 2;
            if self.fits(mid * 8) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo * 8
    }

    /// Volumes per chunk of the batch.
    pub fn chunk_elements(&self) -> usize {
        usize::try_from(self.budget_bytes() / (self.element_bytes() as u64).max(1))
            .unwrap_or(usize::MAX)
            .max(1)
    }

    /// The most volumes one pass takes: the input `(B, 1 + K, S³)` and the outputs
    /// `(B, K, S³)` are whole tensors, so `B (1 + K) S³ · 4` must fit `chunk_bytes` (6 at
    /// S = 64, K = 18 with 128 MiB); at least 1 (a config that [`validate`](Self::validate)
    /// accepts fits one volume).
    pub fn max_batch(&self) -> usize {
        let s = self.grid_size;
        let per = [self.num_keypoints.saturating_add(1), s, s, s, 4]
            .iter()
            .try_fold(1u64, |a, &b| a.checked_mul(b as u64));
        usize::try_from(self.budget_bytes() / per.unwrap_or(u64::MAX).max(1))
            .unwrap_or(usize::MAX)
            .max(1)
    }
}

fn se(w: WeightScope, c: usize) -> Result<SqueezeExcitation, ModelError> {
    Ok(SqueezeExcitation::load(w, c, (c / 4).max(1))?)
}

fn conv3(w: WeightScope, cin: usize, cout: usize) -> Result<Conv, ModelError> {
    let o = ConvOptions::conv3d([1; 3], [1; 3]);
    Ok(Conv::load(w, cin, cout, &[3, 3, 3], o, true)?)
}

fn up(w: WeightScope, c: usize, factor: usize) -> Result<ConvTranspose, ModelError> {
    let o = ConvOptions::conv3d([factor; 3], [factor / 2; 3]);
    Ok(ConvTranspose::load(w, c, c, &[2 * factor; 3], o, true)?)
}

struct EncBlock {
    conv1: Conv,
    se1: SqueezeExcitation,
    conv2: Conv,
    se2: SqueezeExcitation,
}

impl EncBlock {
    fn new(mut w: WeightScope, cin: usize, c: usize) -> Result<Self, ModelError> {
        Ok(EncBlock {
            conv1: conv3(w.pp("conv1"), cin, c)?,
            se1: se(w.pp("se1"), cin + c)?,
            conv2: conv3(w.pp("conv2"), cin + c, c)?,
            se2: se(w.pp("se2"), c)?,
        })
    }

    fn forward(&self, g: &mut Graph, x: Value) -> Result<Value, ModelError> {
        let y = self.conv1.forward(g, x, UnaryOp::Relu)?;
        let y = g.concat(&[x, y], 1)?;
        let y = self.se1.forward(g, y)?;
        let y = self.conv2.forward(g, y, UnaryOp::Relu)?;
        let y = self.se2.forward(g, y)?;
        Ok(g.max_pool(y, &[2, 2, 2], &[2, 2, 2], &[0, 0, 0])?)
    }
}

struct Side {
    conv: Conv,
    up: ConvTranspose,
}

/// The loaded network.
pub struct VoxelPoseNetSe {
    enc: [EncBlock; 3],
    up1: ConvTranspose,
    conv4: Conv,
    se4: SqueezeExcitation,
    up2: ConvTranspose,
    conv5: Conv,
    se5: SqueezeExcitation,
    up_fin: ConvTranspose,
    conv_fin: Conv,
    se_fin: SqueezeExcitation,
    sides: [Side; 2],
}

/// The network's outputs.
pub struct Scoremaps {
    /// `s + side1 + side2`, `(B, K, S, S, S)`.
    pub scoremaps: Value,
    /// From the S/8 stage, `(B, K, S, S, S)`.
    pub side1: Value,
    /// From the S/4 stage, `(B, K, S, S, S)`.
    pub side2: Value,
}

impl VoxelPoseNetSe {
    /// Loads every key of the network in the module `w` is at.
    pub fn new(mut w: WeightScope, cfg: &Config) -> Result<Self, ModelError> {
        cfg.validate()?;
        let k = cfg.num_keypoints;
        let [c1, c2, c3] = cfg.channels;
        let one = ConvOptions::default();
        let side = |mut w: WeightScope, c: usize, f: usize| -> Result<Side, ModelError> {
            Ok(Side {
                conv: Conv::load(w.pp("conv"), c, k, &[1, 1, 1], one, true)?,
                up: up(w.pp("up"), k, f)?,
            })
        };
        Ok(VoxelPoseNetSe {
            enc: [
                EncBlock::new(w.pp("enc1"), 1 + k, c1)?,
                EncBlock::new(w.pp("enc2"), c1, c2)?,
                EncBlock::new(w.pp("enc3"), c2, c3)?,
            ],
            up1: up(w.pp("up1"), c3, 2)?,
            conv4: conv3(w.pp("conv4"), c3 + c2, c2)?,
            se4: se(w.pp("se4"), c2)?,
            up2: up(w.pp("up2"), c2, 2)?,
            conv5: conv3(w.pp("conv5"), c2 + c1, c1)?,
            se5: se(w.pp("se5"), c1)?,
            up_fin: up(w.pp("up_fin"), c1, 2)?,
            conv_fin: Conv::load(w.pp("conv_fin"), c1, k, &[1, 1, 1], one, true)?,
            se_fin: se(w.pp("se_fin"), k)?,
            sides: [side(w.pp("side1"), c3, 8)?, side(w.pp("side2"), c2, 4)?],
        })
    }

    /// `volume (B, 1 + K, S, S, S)` → score volumes.
    pub fn forward(&self, g: &mut Graph, volume: Value) -> Result<Scoremaps, ModelError> {
        let p1 = g.scoped("enc1", |g| self.enc[0].forward(g, volume))?;
        let p2 = g.scoped("enc2", |g| self.enc[1].forward(g, p1))?;
        let p3 = g.scoped("enc3", |g| self.enc[2].forward(g, p2))?;
        let d1 = g.scoped("dec1", |g| {
            let u = self.up1.forward(g, p3, UnaryOp::None)?;
            let y = g.concat(&[u, p2], 1)?;
            let y = self.conv4.forward(g, y, UnaryOp::Relu)?;
            self.se4.forward(g, y)
        })?;
        let d2 = g.scoped("dec2", |g| {
            let u = self.up2.forward(g, d1, UnaryOp::None)?;
            let y = g.concat(&[u, p1], 1)?;
            let y = self.conv5.forward(g, y, UnaryOp::Relu)?;
            self.se5.forward(g, y)
        })?;
        let s = g.scoped("final", |g| {
            let u = self.up_fin.forward(g, d2, UnaryOp::None)?;
            let y = self.conv_fin.forward(g, u, UnaryOp::Relu)?;
            self.se_fin.forward(g, y)
        })?;
        let side = |g: &mut Graph, i: usize, x: Value| -> Result<Value, ModelError> {
            let y = self.sides[i].conv.forward(g, x, UnaryOp::None)?;
            Ok(self.sides[i].up.forward(g, y, UnaryOp::None)?)
        };
        let side1 = g.scoped("side1", |g| side(g, 0, p3))?;
        let side2 = g.scoped("side2", |g| side(g, 1, d1))?;
        let sum = g.add(s, side1)?;
        let scoremaps = g.add(sum, side2)?;
        Ok(Scoremaps {
            scoremaps,
            side1,
            side2,
        })
    }

    /// The batch in chunks of `cfg.chunk_elements()` volumes, outputs concatenated.
    pub fn forward_chunked(&self, g: &mut Graph, volume: Value, cfg: &Config) -> Result<Scoremaps, ModelError> {
        let b = g.shape(volume)[0];
        let budget = MemoryBudget::new(cfg.budget_bytes());
        // A validated config fits one volume, and the batch is at most max_batch().
        let chunks = budget::chunks(b, 1, cfg.element_bytes() as u64, budget, MAX_CHUNKS).map_err(|e| {
            ModelError::input(
                "voxelposenet-net",
                "volume",
                "volumes within the chunk budget",
                e.to_string(),
            )
        })?;
        if chunks.len() == 1 {
            return self.forward(g, volume);
        }
        let mut parts = (Vec::new(), Vec::new(), Vec::new());
        for c in chunks {
            let chunk = g.narrow(volume, 0, c.outer.start, c.outer.len())?;
            let out = self.forward(g, chunk)?;
            parts.0.push(out.scoremaps);
            parts.1.push(out.side1);
            parts.2.push(out.side2);
        }
        Ok(Scoremaps {
            scoremaps: g.concat(&parts.0, 0)?,
            side1: g.concat(&parts.1, 0)?,
            side2: g.concat(&parts.2, 0)?,
        })
    }
}

/// Checks `volume (B ≥ 1, 1 + K, S, S, S)`.
pub(crate) fn volume_shape(cfg: &Config, inputs: &HashMap<String, Vec<usize>>) -> Result<Vec<usize>, ModelError> {
    let (k, s) = (cfg.num_keypoints, cfg.grid_size);
    let expected = format!("(B, {}, {s}, {s}, {s})", 1 + k);
    let shape = input_shape("voxelposenet-net", inputs, "volume", &expected)?;
    if shape.len() != 5 || shape[0] == 0 || shape[1..] != [1 + k, s, s, s] {
        return Err(ModelError::input(
            "voxelposenet-net",
            "volume",
            expected,
            format!("{shape:?}"),
        ));
    }
    if shape[0] > cfg.max_batch() {
        return Err(ModelError::Input {
            model: "voxelposenet-net",
            name: "volume".into(),
            expected: format!(
                "at most {} volumes per run at S = {s} (the input must fit one {} MiB binding)",
                cfg.max_batch(),
                cfg.budget_bytes() >> 20
            ),
            found: format!("{shape:?}"),
        });
    }
    Ok(shape.to_vec())
}

/// Every parameter the network reads for `cfg`, with its shape.
pub fn expected_weights(cfg: &Config) -> Result<Vec<(String, Vec<usize>)>, ModelError> {
    let empty = Weights::from_f32(Vec::new())?;
    let mut g = Graph::new();
    let mut r = WeightReader::new(&empty, "voxelposenet");
    VoxelPoseNetSe::new(WeightScope::new(&mut r, &mut g), cfg)?;
    Ok(r.missing().to_vec())
}

/// The `voxelposenet-net` runner: input `volume (B, 1 + K, S, S, S)`; outputs `scoremaps`,
/// `side1`, `side2`, each `(B, K, S, S, S)`.
pub fn build_net_graph(
    cfg: &Config,
    weights: &Weights,
    inputs: &HashMap<String, Vec<usize>>,
    budget: MemoryBudget,
) -> Result<Graph, ModelError> {
    let cfg = &cfg.for_budget(budget);
    cfg.validate()?;
    let shape = volume_shape(cfg, inputs)?;
    let mut g = Graph::for_budget(budget);
    let volume = g.input("volume", &shape)?;
    let mut r = WeightReader::new(weights, "voxelposenet");
    let net = VoxelPoseNetSe::new(WeightScope::new(&mut r, &mut g), cfg)?;
    r.finish()?;
    let out = net.forward_chunked(&mut g, volume, cfg)?;
    g.output("scoremaps", out.scoremaps)?;
    g.output("side1", out.side1)?;
    g.output("side2", out.side2)?;
    Ok(g)
}

/// COCO-18 indices of the root candidates, in order: neck, right hip, left hip.
pub const ROOT_JOINTS: [usize; 3] = [1, 8, 11];
/// The 2-D confidence a root candidate needs.
pub const ROOT_CONFIDENCE: f32 = 0.5;
/// σ of the tiled keypoint Gaussians, in voxels.
pub const SCOREMAP_SIGMA: f32 = 3.0;

fn frame_inputs(
    g: &mut Graph,
    cfg: &Config,
    height: usize,
    width: usize,
    people: usize,
) -> Result<[Value; 3], ModelError> {
    if height == 0 || width == 0 {
        return Err(ModelError::input(
            "voxelposenet",
            "depth",
            "(H ≥ 1, W ≥ 1) in metres",
            format!("({height}, {width})"),
        ));
    }
    Ok([
        g.input("depth", &[height, width])?,
        g.input("keypoints2d", &[people, cfg.num_keypoints, 3])?,
        g.input("intrinsics", &[4])?,
    ])
}

/// Checks camera intrinsics `[fx, fy, cx, cy]` (pixels): the focal lengths normal positive
/// numbers (a zero, subnormal, negative or non-finite focal length makes back-projection
/// divide by nothing or overflow), the principal point finite.
pub fn check_intrinsics(intrinsics: &[f32]) -> Result<(), ModelError> {
    let bad = |found: String| {
        ModelError::input("voxelposenet", "intrinsics", "(4,) = fx, fy, cx, cy: fx and fy normal positive numbers (not zero, subnormal, negative or non-finite), cx and cy finite", found)
    };
    let [fx, fy, cx, cy] = <[f32; 4]>::try_from(intrinsics).map_err(|_| bad(format!("{} values", intrinsics.len())))?;
    for (name, f) in [("fx", fx), ("fy", fy)] {
        if !(f.is_normal() && f > 0.0) {
            return Err(bad(format!("{name} = {f:e}")));
        }
    }
    for (name, c) in [("cx", cx), ("cy", cy)] {
        if !c.is_finite() {
            return Err(bad(format!("{name} = {c}")));
        }
    }
    Ok(())
}

/// Steps 1–2 of the pipeline for `people ≥ 1` people: inputs `depth (H, W)` (metres, 0 = no
/// depth), `keypoints2d (P, K, 3)` (u, v, confidence), `intrinsics (4,)` (fx, fy, cx, cy);
/// output `roots (P, 5)` = found, root depth, root (x, y, z) (see `Graph::root_depth`).
pub fn roots_graph(cfg: &Config, height: usize, width: usize, people: usize) -> Result<Graph, ModelError> {
    cfg.validate()?;
    let mut g = Graph::new();
    let [depth, keypoints, intrinsics] = frame_inputs(&mut g, cfg, height, width, people)?;
    let roots = g.root_depth(
        depth,
        keypoints,
        intrinsics,
        &ROOT_JOINTS,
        ROOT_CONFIDENCE,
        cfg.root_search_radius,
    )?;
    g.output("roots", roots)?;
    Ok(g)
}

/// Steps 3–5 for `found ≥ 1` people whose roots were found: inputs `depth`, `keypoints2d (F,
/// K, 3)`, `intrinsics` and `roots (F, 5)` (the found rows of [`roots_graph`]'s output);
/// outputs `keypoints3d (F, K, 3)` (metres, camera frame), `confidence3d (F, K)` and, with
/// `with_volume`, the network input `volume (F, 1 + K, S, S, S)`. `F` is at most
/// [`Config::max_batch`] (the volume and score volumes are whole tensors): more people take
/// several passes (`posefuse::rgbd` splits them).
pub fn keypoints_graph(
    cfg: &Config,
    weights: &Weights,
    height: usize,
    width: usize,
    found: usize,
    with_volume: bool,
) -> Result<Graph, ModelError> {
    cfg.validate()?;
    if found > cfg.max_batch() {
        let s = cfg.grid_size;
        return Err(ModelError::Input {
            model: "voxelposenet",
            name: "keypoints2d".into(),
            expected: format!(
                "at most {} people per pass at S = {s}, K = {} (the network's input (F, 1 + K, S³) must fit chunk_bytes {}); split them into passes",
                cfg.max_batch(),
                cfg.num_keypoints,
                cfg.budget_bytes()
            ),
            found: format!("{found} people"),
        });
    }
    let mut g = Graph::new();
    let [depth, keypoints, intrinsics] = frame_inputs(&mut g, cfg, height, width, found)?;
    let roots = g.input("roots", &[found, 5])?;
    let mut r = WeightReader::new(weights, "voxelposenet");
    let net = VoxelPoseNetSe::new(WeightScope::new(&mut r, &mut g), cfg)?;
    r.finish()?;
    let grid = posefuse_engine::VoxelGrid {
        size: cfg.grid_size,
        voxel: cfg.voxel_size,
        sigma: SCOREMAP_SIGMA,
    };
    let volume = g.scoped("voxelize", |g| g.voxelize(depth, keypoints, roots, intrinsics, grid))?;
    let out = net.forward_chunked(&mut g, volume, cfg)?;
    let decoded = g.scoped("decode", |g| {
        g.decode_keypoints(out.scoremaps, keypoints, roots, intrinsics, cfg.voxel_size)
    })?;
    let xyz = g.narrow(decoded, 2, 0, 3)?;
    let c3d = g.narrow(decoded, 2, 3, 1)?;
    let c3d = g.reshape(c3d, &[found as isize, cfg.num_keypoints as isize])?;
    g.output("keypoints3d", xyz)?;
    g.output("confidence3d", c3d)?;
    if with_volume {
        g.output("volume", volume)?;
    }
    Ok(g)
}

/// The `voxelposenet-net` runner: the network alone, on voxel volumes.
pub struct VoxelPoseNetNet;

impl crate::Model for VoxelPoseNetNet {
    const NAME: &'static str = "voxelposenet-net";
    const SUMMARY: &'static str = "VoxelPoseNet-SE network: occupancy + keypoint volumes → 3-D score maps";
    type Config = Config;
    fn config(json: &serde_json::Value) -> Result<Config, ModelError> {
        Config::from_json(json)
    }
    fn build(cfg: &Config, weights: &Weights, inputs: &crate::InputShapes, budget: MemoryBudget) -> crate::Built {
        build_net_graph(cfg, weights, inputs, budget)
    }
    fn weights(cfg: &Config, _: &crate::InputShapes, _: Option<&Weights>) -> Result<crate::WeightList, ModelError> {
        expected_weights(cfg)
    }
}

/// The `voxelposenet` pipeline: depth + 2-D keypoints → 3-D keypoints ([`roots_graph`], the
/// host's pass planning, [`keypoints_graph`]; run by `posefuse::rgbd`).
pub struct VoxelPoseNet;

impl crate::Model for VoxelPoseNet {
    const NAME: &'static str = "voxelposenet";
    const SUMMARY: &'static str = "VoxelPoseNet-SE RGB-D pipeline: depth + 2-D keypoints → 3-D keypoints";
    type Config = Config;
    fn config(json: &serde_json::Value) -> Result<Config, ModelError> {
        Config::from_json(json)
    }
    fn build(cfg: &Config, weights: &Weights, inputs: &crate::InputShapes, budget: MemoryBudget) -> crate::Built {
        build_net_graph(cfg, weights, inputs, budget)
    }
    fn weights(cfg: &Config, _: &crate::InputShapes, _: Option<&Weights>) -> Result<crate::WeightList, ModelError> {
        expected_weights(cfg)
    }
}
