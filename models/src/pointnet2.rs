//! PointNet++ set-abstraction encoder (Qi et al. 2017) with the parameter keys of the
//! pure-PyTorch yanx27/Pointnet_Pointnet2_pytorch: `sa{i}.mlp_convs.{j}` / `sa{i}.mlp_bns.{j}`
//! for single-scale levels, `sa{i}.conv_blocks.{s}.{j}` / `sa{i}.bn_blocks.{s}.{j}` for
//! multi-scale ones (`i` from 1).
//!
//! Conventions (which differ between public implementations, see the README):
//! - farthest point sampling starts at index 0 and never skips points near the origin;
//! - ball query keeps the first `nsample` indices with `d² < r²` (strict), padding with the
//!   first hit;
//! - grouped coordinates are `xyz − centroid`, not divided by the radius; single-scale levels
//!   concatenate `[xyz, features]`, multi-scale levels `[features, xyz]` (yanx27's order);
//!   group-all uses absolute coordinates;
//! - each 1×1 conv + batch norm (eval statistics, folded into the conv at load) + ReLU runs
//!   as one linear kernel over channels-last rows, then a max over the neighbourhood.
//!
//! Tensors are channels-last: `points (B, N, 3)`, features `(B, N, C)` (yanx27 is
//! channels-first; transpose when comparing).

use std::collections::HashMap;

use posefuse_engine::budget::{self, Chunk, ChunkError};
use posefuse_engine::nn::{Conv, Linear, WeightScope};
use posefuse_engine::{ConvOptions, Graph, MemoryBudget, ReduceOp, UnaryOp, Value, WeightReader, Weights};
use serde::Deserialize;

use crate::{check_size, input_shape, ModelError, MAX_CHUNKS, MAX_CONFIG_COUNT};

/// One set-abstraction level.
#[derive(Clone, Debug, PartialEq)]
pub enum Level {
    /// `PointNetSetAbstraction`: sample, one ball query, shared MLP, max.
    SingleScale {
        /// Centroids sampled by farthest point sampling.
        npoint: usize,
        /// Ball radius.
        radius: f32,
        /// Neighbours per centroid.
        nsample: usize,
        /// Output widths of the shared MLP's layers.
        mlp: Vec<usize>,
    },
    /// `PointNetSetAbstractionMsg`: one sampling, one ball query + MLP per scale, outputs
    /// concatenated in scale order.
    MultiScale {
        /// Centroids.
        npoint: usize,
        /// One radius per scale.
        radii: Vec<f32>,
        /// Neighbours per scale.
        nsamples: Vec<usize>,
        /// MLP widths per scale.
        mlps: Vec<Vec<usize>>,
    },
    /// `group_all=True`: every point in one group around the origin.
    GroupAll {
        /// MLP widths.
        mlp: Vec<usize>,
    },
}

impl Level {
    /// Feature width this level outputs.
    pub fn out_channels(&self) -> usize {
        match self {
            Level::SingleScale { mlp, .. } | Level::GroupAll { mlp } => *mlp.last().unwrap_or(&0),
            Level::MultiScale { mlps, .. } => mlps.iter().map(|m| m.last().copied().unwrap_or(0)).sum(),
        }
    }
}

/// Encoder configuration (the runner's JSON).
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct Config {
    /// Levels in order.
    pub sa: Vec<Level>,
    /// Extra per-point feature channels of the input (0: xyz only).
    pub in_channels: usize,
    /// Batch-norm epsilon (PyTorch's default 1e-5).
    pub bn_eps: f32,
    /// Most bytes one grouped tensor or MLP activation may take; larger levels are split
    /// into chunks of batch elements (or of centroids). `None`: the device's budget
    /// ([`MemoryBudget::of`](posefuse_engine::MemoryBudget::of)); a config is validated
    /// against [`MemoryBudget::PORTABLE`] then, which every device binds.
    pub chunk_bytes: Option<u64>,
}

/// One level as the JSON writes it: which keys it gives decides its kind (`group_all`, single
/// or multi scale), which a derived `Deserialize` of [`Level`] cannot express with errors
/// naming the level, so the keys are read as written and [`LevelJson::level`] converts them.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LevelJson {
    npoint: Option<usize>,
    radius: Option<f32>,
    nsample: Option<usize>,
    mlp: Option<Vec<usize>>,
    radii: Option<Vec<f32>>,
    nsamples: Option<Vec<usize>>,
    mlps: Option<Vec<Vec<usize>>>,
    #[serde(default)]
    group_all: bool,
}

impl LevelJson {
    /// Level `i` (`sa[i]`): `group_all` with `mlp` only, `npoint` with either `radius` +
    /// `nsample` + `mlp` or `radii` + `nsamples` + `mlps`.
    fn level(self, i: usize) -> Result<Level, ModelError> {
        let LevelJson {
            npoint,
            radius,
            nsample,
            mlp,
            radii,
            nsamples,
            mlps,
            group_all,
        } = self;
        if group_all {
            if npoint.is_some() || radius.is_some() || radii.is_some() {
                return Err(config_error(
                    format!("sa[{i}]"),
                    "group_all without npoint/radius",
                    "both",
                ));
            }
            let mlp = mlp.ok_or_else(|| config_error(format!("sa[{i}].mlp"), "a list", "missing"))?;
            return Ok(Level::GroupAll { mlp });
        }
        let npoint = npoint.ok_or_else(|| config_error(format!("sa[{i}].npoint"), "a positive count", "missing"))?;
        match (radius, nsample, mlp, radii, nsamples, mlps) {
            (Some(radius), Some(nsample), Some(mlp), None, None, None) => Ok(Level::SingleScale {
                npoint,
                radius,
                nsample,
                mlp,
            }),
            (None, None, None, Some(radii), Some(nsamples), Some(mlps)) => Ok(Level::MultiScale {
                npoint,
                radii,
                nsamples,
                mlps,
            }),
            _ => Err(config_error(
                format!("sa[{i}]"),
                "either radius + nsample + mlp (single scale) or radii + nsamples + mlps (multi scale)",
                "a mix or neither",
            )),
        }
    }
}

/// The JSON form of [`Config`]: the levels (`sa`, required) are read as [`LevelJson`]s and
/// converted with their index; any other key left out (or `null`) takes its value from
/// [`Config::default`].
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ConfigJson {
    sa: Vec<LevelJson>,
    in_channels: Option<usize>,
    bn_eps: Option<f32>,
    chunk_bytes: Option<u64>,
}

fn config_error(what: impl Into<String>, expected: impl Into<String>, found: impl Into<String>) -> ModelError {
    ModelError::config("pointnet2", what, expected, found)
}

fn check_mlp(level: usize, mlp: &[usize]) -> Result<(), ModelError> {
    if mlp.is_empty() || mlp.contains(&0) {
        return Err(config_error(
            format!("sa[{level}] mlp"),
            "a non-empty list of positive widths",
            format!("{mlp:?}"),
        ));
    }
    for (j, &w) in mlp.iter().enumerate() {
        check_size("pointnet2", format!("sa[{level}] mlp[{j}]"), w, 1, MAX_CONFIG_COUNT)?;
    }
    Ok(())
}

fn check_ball(level: usize, radius: f32, nsample: usize) -> Result<(), ModelError> {
    if !(radius.is_finite() && radius > 0.0) || nsample == 0 {
        return Err(config_error(
            format!("sa[{level}] radius / nsample"),
            "radius > 0 and nsample ≥ 1",
            format!("{radius} / {nsample}"),
        ));
    }
    check_size(
        "pointnet2",
        format!("sa[{level}].nsample"),
        nsample,
        1,
        MAX_CONFIG_COUNT,
    )?;
    Ok(())
}

/// The widest row a level's MLP reads or writes: its grouped rows (input features + 3
/// coordinates, as [`Graph::linear`] lays them out) or one of its layers.
fn widest_row(in_channels: usize, mlp: &[usize]) -> usize {
    let rows = posefuse_engine::linear_row_width(in_channels + 3);
    mlp.iter().copied().chain([rows]).max().unwrap_or(rows)
}

/// Checks that one centroid's grouped rows (`nsample` rows of the MLP's widest width, f32)
/// fit `chunk_bytes`: chunks split clouds and centroids, never one neighbourhood.
fn check_neighbourhood(
    level: usize,
    key: &str,
    nsample: usize,
    widest: usize,
    chunk_bytes: u64,
) -> Result<(), ModelError> {
    let row = widest as u64 * 4;
    if (nsample as u64).saturating_mul(row) <= chunk_bytes {
        return Ok(());
    }
    Err(config_error(
        format!("sa[{level}].{key}"),
        format!(
            "at most {} (one centroid's grouped rows, {key} × {widest} channels × 4 bytes, must fit chunk_bytes {chunk_bytes})",
            chunk_bytes / row
        ),
        nsample.to_string(),
    ))
}

impl Default for Config {
    /// LIF-Net's encoder ([`Config::lifnet`]): xyz only, batch-norm ε 1e-5, chunks of the
    /// device's budget.
    fn default() -> Self {
        Config::lifnet()
    }
}

impl Config {
    /// The budget chunks are cut to: `chunk_bytes` when given, else `device`'s.
    pub fn budget(&self, device: MemoryBudget) -> MemoryBudget {
        self.chunk_bytes.map_or(device, MemoryBudget::new)
    }

    /// LIF-Net's single-scale encoder: 512 → 128 centroids → group-all, 1024-d.
    pub fn lifnet() -> Self {
        Config {
            sa: vec![
                Level::SingleScale {
                    npoint: 512,
                    radius: 0.2,
                    nsample: 32,
                    mlp: vec![64, 64, 128],
                },
                Level::SingleScale {
                    npoint: 128,
                    radius: 0.4,
                    nsample: 64,
                    mlp: vec![128, 128, 256],
                },
                Level::GroupAll {
                    mlp: vec![256, 512, 1024],
                },
            ],
            in_channels: 0,
            bn_eps: 1e-5,
            chunk_bytes: None,
        }
    }

    /// Parses the runner's JSON (`sa` required, the rest defaulting as in [`Config::default`])
    /// and [validates](Self::validate) it.
    pub fn from_json(v: &serde_json::Value) -> Result<Self, ModelError> {
        let raw: ConfigJson = crate::deserialize("pointnet2", "JSON", "the pointnet2 config", v)?;
        let default = Config::default();
        let cfg = Config {
            sa: raw
                .sa
                .into_iter()
                .enumerate()
                .map(|(i, level)| level.level(i))
                .collect::<Result<_, _>>()?,
            in_channels: raw.in_channels.unwrap_or(default.in_channels),
            bn_eps: raw.bn_eps.unwrap_or(default.bn_eps),
            chunk_bytes: raw.chunk_bytes.or(default.chunk_bytes),
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every value ([`from_json`](Self::from_json) and [`PointNet2::new`] call it):
    /// at least one level; counts and widths (`npoint`, `nsample`, MLP widths, `in_channels`,
    /// a level's output channels) within [`MAX_CONFIG_COUNT`]; radii positive and finite;
    /// `bn_eps` positive; `chunk_bytes` ≥ 4096 and large enough for one centroid's grouped
    /// rows (`nsample` × the widest channel count × 4 bytes; one point's row for group-all),
    /// since chunks split clouds and centroids, never a neighbourhood. `npoint` and `nsample`
    /// are also checked against each level's point count when the graph is built.
    pub fn validate(&self) -> Result<(), ModelError> {
        if self.sa.is_empty() {
            return Err(config_error("sa", "at least one level", "[]"));
        }
        for (i, level) in self.sa.iter().enumerate() {
            match level {
                Level::GroupAll { mlp } => check_mlp(i, mlp)?,
                Level::SingleScale {
                    npoint,
                    radius,
                    nsample,
                    mlp,
                } => {
                    check_size("pointnet2", format!("sa[{i}].npoint"), *npoint, 1, MAX_CONFIG_COUNT)?;
                    check_ball(i, *radius, *nsample)?;
                    check_mlp(i, mlp)?;
                }
                Level::MultiScale {
                    npoint,
                    radii,
                    nsamples,
                    mlps,
                } => {
                    check_size("pointnet2", format!("sa[{i}].npoint"), *npoint, 1, MAX_CONFIG_COUNT)?;
                    if radii.is_empty() || radii.len() != nsamples.len() || radii.len() != mlps.len() {
                        return Err(config_error(
                            format!("sa[{i}] radii / nsamples / mlps"),
                            "three non-empty lists of one length",
                            format!("lengths {} / {} / {}", radii.len(), nsamples.len(), mlps.len()),
                        ));
                    }
                    for s in 0..radii.len() {
                        check_ball(i, radii[s], nsamples[s])?;
                        check_mlp(i, &mlps[s])?;
                    }
                }
            }
        }
        if !(self.bn_eps.is_finite() && self.bn_eps > 0.0) {
            return Err(config_error("bn_eps", "a positive number", self.bn_eps.to_string()));
        }
        if let Some(bytes) = self.chunk_bytes.filter(|&b| b < 4096) {
            return Err(config_error("chunk_bytes", "at least 4096", bytes.to_string()));
        }
        check_size("pointnet2", "in_channels", self.in_channels, 0, MAX_CONFIG_COUNT)?;
        self.check_widths()
    }

    /// Every level's widths: the concatenated multi-scale output stays within
    /// [`MAX_CONFIG_COUNT`] channels, and one centroid's grouped rows (one point's, for
    /// group-all) fit `chunk_bytes`.
    fn check_widths(&self) -> Result<(), ModelError> {
        let budget = self.budget(MemoryBudget::PORTABLE).bytes();
        let mut c = self.in_channels;
        for (i, level) in self.sa.iter().enumerate() {
            let last_widths: Vec<usize> = match level {
                Level::SingleScale { nsample, mlp, .. } => {
                    check_neighbourhood(i, "nsample", *nsample, widest_row(c, mlp), budget)?;
                    vec![*mlp.last().unwrap_or(&0)]
                }
                Level::MultiScale { nsamples, mlps, .. } => {
                    for (s, (&k, mlp)) in nsamples.iter().zip(mlps).enumerate() {
                        let key = format!("nsamples[{s}]");
                        check_neighbourhood(i, &key, k, widest_row(c, mlp), budget)?;
                    }
                    mlps.iter().map(|m| m.last().copied().unwrap_or(0)).collect()
                }
                Level::GroupAll { mlp } => {
                    check_neighbourhood(i, "mlp (one point's row)", 1, widest_row(c, mlp), budget)?;
                    vec![*mlp.last().unwrap_or(&0)]
                }
            };
            let total = last_widths.iter().try_fold(0usize, |a, &w| a.checked_add(w));
            c = check_size(
                "pointnet2",
                format!("sa[{i}] output channels (the scales' last widths summed)"),
                total.unwrap_or(usize::MAX),
                1,
                MAX_CONFIG_COUNT,
            )?;
        }
        Ok(())
    }

    /// Width of the final feature.
    pub fn out_channels(&self) -> usize {
        self.sa.last().map_or(0, Level::out_channels)
    }
}

/// A shared MLP: 1×1 conv + batch norm + ReLU layers, each folded at load into one linear
/// over channel rows (`y = relu(W' x + b')`), then a max over the neighbourhood.
struct SharedMlp {
    layers: Vec<Linear>,
    /// The first layer of a sampled level: the columns of its weight that multiply the
    /// relative coordinates, `(C_out, 3)` (see [`Graph::group_projected`]).
    xyz_weight: Option<Value>,
    /// The widest row it reads or writes (see [`widest_row`]), for chunk budgets.
    widest: usize,
}

impl SharedMlp {
    /// Layers `conv.{j}` / `bn.{j}` of the level `w` is at, taking rows of `in_ch` channels
    /// whose coordinates start at `xyz_column` (sampled levels).
    fn new(
        w: &mut WeightScope,
        (conv, bn): (&str, &str),
        in_ch: usize,
        xyz_column: Option<usize>,
        widths: &[usize],
        eps: f32,
    ) -> Result<Self, ModelError> {
        let mut layers = Vec::new();
        let mut c = in_ch;
        let pointwise = ConvOptions::conv2d([1, 1], [0, 0]);
        for (j, &width) in widths.iter().enumerate() {
            let (conv_j, bn_j) = (format!("{conv}.{j}"), format!("{bn}.{j}"));
            let layer =
                Conv::load_with_batch_norm(w.by_ref(), &conv_j, &bn_j, c, width, &[1, 1], pointwise, eps, true)?;
            layers.push(layer.pointwise(w.graph())?);
            c = width;
        }
        let first = layers.first().map(Linear::weight);
        let xyz_weight = match (xyz_column, first) {
            (Some(col), Some(weight)) => Some(w.graph().narrow(weight, 1, col, 3)?),
            _ => None,
        };
        Ok(SharedMlp {
            layers,
            xyz_weight,
            widest: widest_row(in_ch - 3, widths),
        })
    }

    /// `grouped (b, s, k, c_in)` → `(b, s, c_out)`.
    fn forward(&self, g: &mut Graph, grouped: Value) -> Result<Value, ModelError> {
        let first = &self.layers[0];
        let first = g.linear(grouped, first.weight(), first.bias(), UnaryOp::Relu)?;
        self.forward_from_first(g, first)
    }

    /// Layers after the first, then the max over the neighbourhood (dim 2).
    fn forward_from_first(&self, g: &mut Graph, first: Value) -> Result<Value, ModelError> {
        let mut x = first;
        for l in &self.layers[1..] {
            x = g.linear(x, l.weight(), l.bias(), UnaryOp::Relu)?;
        }
        Ok(g.reduce(ReduceOp::Max, x, 2, false)?)
    }

    /// `(P, C)` of [`Graph::group_projected`]: the first layer applied once per point to the
    /// (padded) point rows and its xyz columns once per centroid.
    fn project(&self, g: &mut Graph, point_rows: Value, centroids: Value) -> Result<(Value, Value), ModelError> {
        let first = &self.layers[0];
        let xyz_weight = self.xyz_weight.expect("sampled levels keep the xyz columns");
        let none = UnaryOp::None;
        Ok((
            g.linear(point_rows, first.weight(), None, none)?,
            g.linear(centroids, xyz_weight, None, none)?,
        ))
    }
}

/// Splits `(batch, centroids)` with [`budget::chunks`] (whole clouds per chunk when one fits,
/// else runs of centroids), refused with [`ModelError::Config`] past [`MAX_CHUNKS`] or when one
/// centroid's rows alone exceed the budget (only possible with a device budget below
/// [`MemoryBudget::PORTABLE`], which configs are validated against).
fn checked_chunks(
    level: usize,
    what: &str,
    (batch, centroids): (usize, usize),
    bytes_per_centroid: u64,
    budget: MemoryBudget,
) -> Result<Vec<Chunk>, ModelError> {
    budget::chunks(batch, centroids, bytes_per_centroid, budget, MAX_CHUNKS).map_err(|e| match e {
        ChunkError::TooMany { chunks, .. } => {
            let total = bytes_per_centroid
                .saturating_mul(centroids as u64)
                .saturating_mul(batch as u64);
            config_error(
                format!("sa[{level}] {what}"),
                format!(
                    "at most {MAX_CHUNKS} chunks of chunk_bytes {} per level",
                    budget.bytes()
                ),
                format!("{batch} × {centroids} × {bytes_per_centroid} bytes = {total} bytes, {chunks} chunks"),
            )
        }
        ChunkError::ItemTooLarge { item_bytes, budget } => config_error(
            format!("sa[{level}] {what}"),
            format!("one centroid's rows within the budget of {budget} bytes"),
            format!("{item_bytes} bytes"),
        ),
    })
}

/// Runs `per_chunk` on every chunk and stitches its `(clouds, centroids, C)` results into
/// `(B, S, C)`.
fn chunked(
    g: &mut Graph,
    parts: &[Chunk],
    mut per_chunk: impl FnMut(&mut Graph, &Chunk) -> Result<Value, ModelError>,
) -> Result<Value, ModelError> {
    let mut by_batch: Vec<Value> = Vec::new();
    let mut row: Vec<Value> = Vec::new();
    for (i, c) in parts.iter().enumerate() {
        row.push(per_chunk(g, c)?);
        let row_done = parts.get(i + 1).is_none_or(|n| n.inner.start == 0);
        if row_done {
            let v = if row.len() == 1 { row[0] } else { g.concat(&row, 1)? };
            by_batch.push(v);
            row.clear();
        }
    }
    Ok(if by_batch.len() == 1 {
        by_batch[0]
    } else {
        g.concat(&by_batch, 0)?
    })
}

struct Scale {
    radius: f32,
    nsample: usize,
    mlp: SharedMlp,
}

enum Block {
    Sampled {
        npoint: usize,
        scales: Vec<Scale>,
        xyz_first: bool,
    },
    GroupAll {
        mlp: SharedMlp,
    },
}

/// What one level produced.
pub struct LevelOutput {
    /// Centroids `(B, S, 3)` (zeros for group-all, as in yanx27).
    pub xyz: Value,
    /// Features `(B, S, C)`.
    pub features: Value,
    /// Farthest-point-sampling indices `(B, S)` (i32); `None` for group-all.
    pub indices: Option<Value>,
}

/// The encoder, with every level's parameters loaded.
pub struct PointNet2 {
    blocks: Vec<Block>,
    /// The config's explicit budget; `None`: the graph's ([`Graph::memory_budget`]).
    chunk_bytes: Option<u64>,
}

impl PointNet2 {
    /// Loads the parameters of every level (keys `sa{i}.…` in the module `w` is at).
    pub fn new(mut w: WeightScope, cfg: &Config) -> Result<Self, ModelError> {
        cfg.validate()?;
        w.ignore_suffix("num_batches_tracked");
        let mut blocks = Vec::new();
        let mut c = cfg.in_channels;
        for (i, level) in cfg.sa.iter().enumerate() {
            let mut p = w.pp(format_args!("sa{}", i + 1));
            let block = match level {
                Level::SingleScale {
                    npoint,
                    radius,
                    nsample,
                    mlp,
                } => Block::Sampled {
                    npoint: *npoint,
                    scales: vec![Scale {
                        radius: *radius,
                        nsample: *nsample,
                        mlp: SharedMlp::new(&mut p, ("mlp_convs", "mlp_bns"), c + 3, Some(0), mlp, cfg.bn_eps)?,
                    }],
                    xyz_first: true,
                },
                Level::MultiScale {
                    npoint,
                    radii,
                    nsamples,
                    mlps,
                } => {
                    let mut scales = Vec::new();
                    for s in 0..radii.len() {
                        scales.push(Scale {
                            radius: radii[s],
                            nsample: nsamples[s],
                            mlp: SharedMlp::new(
                                &mut p,
                                (&format!("conv_blocks.{s}"), &format!("bn_blocks.{s}")),
                                c + 3,
                                Some(c),
                                &mlps[s],
                                cfg.bn_eps,
                            )?,
                        });
                    }
                    Block::Sampled {
                        npoint: *npoint,
                        scales,
                        xyz_first: false,
                    }
                }
                Level::GroupAll { mlp } => Block::GroupAll {
                    mlp: SharedMlp::new(&mut p, ("mlp_convs", "mlp_bns"), c + 3, None, mlp, cfg.bn_eps)?,
                },
            };
            blocks.push(block);
            c = level.out_channels();
        }
        Ok(PointNet2 {
            blocks,
            chunk_bytes: cfg.chunk_bytes,
        })
    }

    /// Runs every level: `points (B, N, 3)`, `features (B, N, C_in)` → one output per level.
    pub fn forward(
        &self,
        g: &mut Graph,
        points: Value,
        features: Option<Value>,
    ) -> Result<Vec<LevelOutput>, ModelError> {
        let mut xyz = points;
        let mut feats = features;
        let mut outs = Vec::new();
        for (i, block) in self.blocks.iter().enumerate() {
            let out = g.scoped(format_args!("sa{}", i + 1), |g| self.level(g, i, block, xyz, feats))?;
            xyz = out.xyz;
            feats = Some(out.features);
            outs.push(out);
        }
        Ok(outs)
    }

    fn level(
        &self,
        g: &mut Graph,
        level: usize,
        block: &Block,
        xyz: Value,
        feats: Option<Value>,
    ) -> Result<LevelOutput, ModelError> {
        let (batch, n) = (g.shape(xyz)[0], g.shape(xyz)[1]);
        let feat_ch = feats.map_or(0, |f| g.shape(f)[2]);
        let budget = self.chunk_bytes.map_or(g.memory_budget(), MemoryBudget::new);
        match block {
            Block::Sampled {
                npoint,
                scales,
                xyz_first,
            } => {
                // Sampling more centroids than there are points only repeats them, and a ball
                // cannot hold more distinct points than the cloud has (yanx27's
                // query_ball_point fails on such a config): both are refused.
                let within = |what: String, value: usize| {
                    if value <= n {
                        return Ok(());
                    }
                    Err(config_error(
                        what,
                        format!("at most the {n} points this level receives"),
                        value.to_string(),
                    ))
                };
                within(format!("sa[{level}].npoint"), *npoint)?;
                for sc in scales {
                    within(format!("sa[{level}].nsample"), sc.nsample)?;
                }
                let indices = g.farthest_point_sample(xyz, *npoint)?;
                let centroids = g.gather_rows(xyz, indices)?;
                // Per-point rows in the grouped order ([xyz, f] or [f, xyz]).
                let row_parts = match (feats, *xyz_first) {
                    (Some(f), true) => vec![xyz, f],
                    (Some(f), false) => vec![f, xyz],
                    (None, _) => vec![xyz],
                };
                let point_rows = if row_parts.len() == 1 {
                    xyz
                } else {
                    g.concat(&row_parts, 2)?
                };
                let mut per_scale = Vec::new();
                for sc in scales {
                    let index = g.ball_query(xyz, centroids, sc.radius, sc.nsample)?;
                    let (projected_points, projected_centroids) = sc.mlp.project(g, point_rows, centroids)?;
                    let bias = sc.mlp.layers[0].bias().expect("a folded batch norm has a bias");
                    let bytes = (sc.nsample as u64).saturating_mul(sc.mlp.widest as u64 * 4);
                    let parts = checked_chunks(level, "grouped rows", (batch, *npoint), bytes, budget)?;
                    let f = chunked(g, &parts, |g, c| {
                        let (b0, nb) = (c.outer.start, c.outer.len());
                        let (s0, ns) = (c.inner.start, c.inner.len());
                        let p = g.narrow(projected_points, 0, b0, nb)?;
                        let cv = g.narrow(projected_centroids, 0, b0, nb)?;
                        let cv = g.narrow(cv, 1, s0, ns)?;
                        let iv = g.narrow(index, 0, b0, nb)?;
                        let iv = g.narrow(iv, 1, s0, ns)?;
                        let first = g.group_projected(p, cv, iv, bias, true)?;
                        sc.mlp.forward_from_first(g, first)
                    })?;
                    per_scale.push(f);
                }
                let features = if per_scale.len() == 1 {
                    per_scale[0]
                } else {
                    g.concat(&per_scale, 2)?
                };
                Ok(LevelOutput {
                    xyz: centroids,
                    features,
                    indices: Some(indices),
                })
            }
            Block::GroupAll { mlp } => {
                let mut parts = vec![xyz];
                parts.extend(feats);
                let grouped = if parts.len() == 1 { xyz } else { g.concat(&parts, 2)? };
                let grouped = g.reshape(grouped, &[batch as isize, 1, n as isize, (feat_ch + 3) as isize])?;
                // Chunks of whole clouds; a cloud too large on its own is split into runs of
                // points whose maxima are maxed again.
                let row = mlp.widest as u64 * 4;
                let bytes = (n as u64).saturating_mul(row);
                let parts = checked_chunks(level, "group-all rows", (batch, n), row, budget)?;
                let features = chunked(g, &parts, |g, c| {
                    let v = g.narrow(grouped, 0, c.outer.start, c.outer.len())?;
                    let v = g.narrow(v, 2, c.inner.start, c.inner.len())?;
                    mlp.forward(g, v)
                })?;
                let features = if bytes > budget.bytes() {
                    g.reduce(ReduceOp::Max, features, 1, true)?
                } else {
                    features
                };
                let zeros = g.full(&[batch, 1, 3], 0.0)?;
                Ok(LevelOutput {
                    xyz: zeros,
                    features,
                    indices: None,
                })
            }
        }
    }
}

/// Reads `points (B, N, 3)` and, when `in_channels > 0`, `features (B, N, in_channels)`.
fn input_shapes(
    cfg: &Config,
    inputs: &HashMap<String, Vec<usize>>,
) -> Result<(Vec<usize>, Option<Vec<usize>>), ModelError> {
    let p = input_shape("pointnet2", inputs, "points", "(B, N, 3)")?.to_vec();
    if p.len() != 3 || p[2] != 3 || p[0] == 0 || p[1] == 0 {
        return Err(ModelError::input(
            "pointnet2",
            "points",
            "(B, N, 3) with B, N ≥ 1",
            format!("{p:?}"),
        ));
    }
    let f = if cfg.in_channels > 0 {
        let expected = format!("({}, {}, {})", p[0], p[1], cfg.in_channels);
        let f = input_shape("pointnet2", inputs, "features", &expected)?.to_vec();
        if f != [p[0], p[1], cfg.in_channels] {
            return Err(ModelError::input("pointnet2", "features", expected, format!("{f:?}")));
        }
        Some(f)
    } else {
        None
    };
    Ok((p, f))
}

pub(crate) fn expected_weights(
    cfg: &Config,
    empty: &Weights,
    _inputs: &HashMap<String, Vec<usize>>,
) -> Result<Vec<(String, Vec<usize>)>, ModelError> {
    let mut g = Graph::new();
    let mut r = WeightReader::new(empty, "pointnet2");
    PointNet2::new(WeightScope::new(&mut r, &mut g), cfg)?;
    Ok(r.missing().to_vec())
}

/// The runner's graph: inputs `points (B, N, 3)` and, with `in_channels > 0`,
/// `features (B, N, C)`; outputs `global_feature (B, C_last)` (the last level's features
/// max-pooled over its centroids, i.e. the group-all feature itself) and per level `i`
/// (from 1) `sa{i}_xyz`, `sa{i}_features` and, for sampled levels, `sa{i}_indices`.
pub fn build_graph(cfg: &Config, weights: &Weights, inputs: &crate::InputShapes, budget: MemoryBudget) -> crate::Built {
    let (ps, fs) = input_shapes(cfg, inputs)?;
    let mut g = Graph::for_budget(budget);
    let points = g.input("points", &ps)?;
    let features = fs.map(|f| g.input("features", &f)).transpose()?;
    let mut r = WeightReader::new(weights, "pointnet2");
    let net = PointNet2::new(WeightScope::new(&mut r, &mut g), cfg)?;
    r.finish()?;
    let outs = net.forward(&mut g, points, features)?;
    for (i, o) in outs.iter().enumerate() {
        g.output(&format!("sa{}_xyz", i + 1), o.xyz)?;
        g.output(&format!("sa{}_features", i + 1), o.features)?;
        if let Some(idx) = o.indices {
            g.output(&format!("sa{}_indices", i + 1), idx)?;
        }
    }
    // validate() (through PointNet2::new) refuses a config without levels.
    let last = outs
        .last()
        .ok_or_else(|| config_error("sa", "at least one level", "[]"))?
        .features;
    let global = g.reduce(ReduceOp::Max, last, 1, false)?;
    g.output("global_feature", global)?;
    Ok(g)
}

/// The `pointnet2` runner: the model built by this file.
impl crate::Model for PointNet2 {
    const NAME: &'static str = "pointnet2";
    const SUMMARY: &'static str = "PointNet++ encoder (single- or multi-scale): points → global and per-level features";
    type Config = Config;
    fn config(json: &serde_json::Value) -> Result<Config, ModelError> {
        Config::from_json(json)
    }
    fn build(cfg: &Config, weights: &Weights, inputs: &crate::InputShapes, budget: MemoryBudget) -> crate::Built {
        build_graph(cfg, weights, inputs, budget)
    }
    fn weights(
        cfg: &Config,
        inputs: &crate::InputShapes,
        _: Option<&Weights>,
    ) -> Result<crate::WeightList, ModelError> {
        expected_weights(cfg, &Weights::from_f32(Vec::new())?, inputs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_issue_config() {
        let v = serde_json::json!({"sa": [
            {"npoint": 512, "radius": 0.2, "nsample": 32, "mlp": [64, 64, 128]},
            {"npoint": 128, "radius": 0.4, "nsample": 64, "mlp": [128, 128, 256]},
            {"group_all": true, "mlp": [256, 512, 1024]}], "in_channels": 0});
        assert_eq!(Config::from_json(&v).unwrap(), Config::lifnet());
        // Every key but `sa` defaults as in Config::default.
        let v = serde_json::json!({"sa": [{"group_all": true, "mlp": [8]}]});
        let want = Config {
            sa: vec![Level::GroupAll { mlp: vec![8] }],
            ..Config::default()
        };
        assert_eq!(Config::from_json(&v).unwrap(), want);
    }

    #[test]
    fn rejects_bad_levels() {
        use serde_json::json;
        let ga = json!({"group_all": true, "mlp": [8]});
        for (bad, key) in [
            (json!({"sa": []}), "sa"),
            (json!({}), "JSON"),
            (json!({"sa": [{"npoint": 4, "radius": 0.2, "nsample": 4}]}), "sa[0]"),
            (
                json!({"sa": [ga, {"radius": 0.2, "nsample": 4, "mlp": [8]}]}),
                "sa[1].npoint",
            ),
            (json!({"sa": [{"group_all": true}]}), "sa[0].mlp"),
            (
                json!({"sa": [{"npoint": 4, "radius": -1.0, "nsample": 4, "mlp": [8]}]}),
                "sa[0] radius / nsample",
            ),
            (
                json!({"sa": [{"npoint": 4, "radii": [0.1], "nsamples": [4, 8], "mlps": [[8]]}]}),
                "sa[0] radii / nsamples / mlps",
            ),
            (json!({"sa": [{"group_all": true, "npoint": 3, "mlp": [8]}]}), "sa[0]"),
            (json!({"sa": [ga], "typo": 1}), "JSON"),
            (json!({"sa": [ga], "bn_eps": 0.0}), "bn_eps"),
            (json!({"sa": [ga], "chunk_bytes": 4095}), "chunk_bytes"),
        ] {
            assert!(
                matches!(Config::from_json(&bad), Err(ModelError::Config { model: "pointnet2", what, .. }) if what == key),
                "{bad}: {:?}",
                Config::from_json(&bad)
            );
        }
    }

    #[test]
    fn keys_follow_yanx27() {
        let v = serde_json::json!({"sa": [
            {"npoint": 8, "radii": [0.1, 0.2], "nsamples": [4, 8], "mlps": [[8], [16, 16]]},
            {"group_all": true, "mlp": [32]}]});
        let keys = expected_weights(
            &Config::from_json(&v).unwrap(),
            &Weights::from_f32(vec![]).unwrap(),
            &HashMap::new(),
        )
        .unwrap();
        let names: Vec<&str> = keys.iter().map(|(k, _)| k.as_str()).collect();
        assert!(names.contains(&"sa1.conv_blocks.1.1.weight"));
        assert!(names.contains(&"sa1.bn_blocks.0.0.running_var"));
        let last = keys.iter().find(|(k, _)| k == "sa2.mlp_convs.0.weight").unwrap();
        // 8 + 16 channels from the two scales, + 3 coordinates.
        assert_eq!(last.1, vec![32, 27, 1, 1]);
    }
}
