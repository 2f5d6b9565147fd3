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

use posefuse_engine::nn::WeightScope;
use posefuse_engine::{Graph, ReduceOp, UnaryOp, Value, WeightReader, Weights};
use serde::Deserialize;

use crate::{check_size, input_shape, ModelError, MAX_CONFIG_COUNT};

/// The most chunks one level may be split into (see [`Config::chunk_bytes`]): each chunk is a
/// few graph nodes, so this bounds the graph a config can ask for (4096 chunks of the default
/// 128 MiB are 512 GiB of grouped activations).
pub const MAX_CHUNKS: usize = 4096;

/// WebGPU's default `max_storage_buffer_binding_size`, which every adapter supports: the
/// default budget for one chunk of grouped rows (see [`Config::chunk_bytes`]).
pub const DEFAULT_CHUNK_BYTES: u64 = 128 << 20;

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
pub struct Config {
    /// Levels in order.
    pub sa: Vec<Level>,
    /// Extra per-point feature channels of the input (0: xyz only).
    pub in_channels: usize,
    /// Batch-norm epsilon (PyTorch's default 1e-5).
    pub bn_eps: f32,
    /// Most bytes one grouped tensor or MLP activation may take; larger levels are split
    /// into chunks of batch elements (or of centroids).
    pub chunk_bytes: u64,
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

/// Channels of a level's grouped rows: its input features + 3 coordinates, padded to a
/// multiple of 4 (see [`SharedMlp`]), and the widest row its MLP writes.
fn row_widths(in_channels: usize, mlp: &[usize]) -> (usize, usize) {
    let padded = (in_channels + 3).next_multiple_of(4);
    (padded, mlp.iter().copied().chain([padded]).max().unwrap_or(padded))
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
    /// LIF-Net's encoder ([`Config::lifnet`]): xyz only, batch-norm ε 1e-5, chunks of
    /// [`DEFAULT_CHUNK_BYTES`].
    fn default() -> Self {
        Config::lifnet()
    }
}

impl Config {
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
            chunk_bytes: DEFAULT_CHUNK_BYTES,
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
            chunk_bytes: raw.chunk_bytes.unwrap_or(default.chunk_bytes),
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
        if self.chunk_bytes < 4096 {
            return Err(config_error(
                "chunk_bytes",
                "at least 4096",
                self.chunk_bytes.to_string(),
            ));
        }
        check_size("pointnet2", "in_channels", self.in_channels, 0, MAX_CONFIG_COUNT)?;
        self.check_widths()
    }

    /// Every level's widths: the concatenated multi-scale output stays within
    /// [`MAX_CONFIG_COUNT`] channels, and one centroid's grouped rows (one point's, for
    /// group-all) fit `chunk_bytes`.
    fn check_widths(&self) -> Result<(), ModelError> {
        let mut c = self.in_channels;
        for (i, level) in self.sa.iter().enumerate() {
            let last_widths: Vec<usize> = match level {
                Level::SingleScale { nsample, mlp, .. } => {
                    check_neighbourhood(i, "nsample", *nsample, row_widths(c, mlp).1, self.chunk_bytes)?;
                    vec![*mlp.last().unwrap_or(&0)]
                }
                Level::MultiScale { nsamples, mlps, .. } => {
                    for (s, (&k, mlp)) in nsamples.iter().zip(mlps).enumerate() {
                        let key = format!("nsamples[{s}]");
                        check_neighbourhood(i, &key, k, row_widths(c, mlp).1, self.chunk_bytes)?;
                    }
                    mlps.iter().map(|m| m.last().copied().unwrap_or(0)).collect()
                }
                Level::GroupAll { mlp } => {
                    check_neighbourhood(i, "mlp (one point's row)", 1, row_widths(c, mlp).1, self.chunk_bytes)?;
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

/// One 1×1 conv with its batch norm folded in: `y = relu(W' x + b')`.
struct ConvBn {
    weight: Value,
    bias: Value,
    /// The first layer of a sampled level: the columns of W' that multiply the relative
    /// coordinates, `(C_out, 3)` (see [`Graph::group_projected`]).
    xyz_weight: Option<Value>,
}

/// The rows a conv reads: real channels, padded row length, and where xyz sits in them.
#[derive(Clone, Copy)]
struct ConvInput {
    channels: usize,
    padded: usize,
    xyz_column: Option<usize>,
}

impl ConvBn {
    fn new(
        r: &mut WeightReader,
        g: &mut Graph,
        conv: &str,
        bn: &str,
        input: ConvInput,
        out_ch: usize,
        eps: f32,
    ) -> Result<Self, ModelError> {
        let (in_ch, in_padded) = (input.channels, input.padded);
        let w = r.read(&format!("{conv}.weight"), &[out_ch, in_ch, 1, 1]);
        let b = r.read(&format!("{conv}.bias"), &[out_ch]);
        let gamma = r.read(&format!("{bn}.weight"), &[out_ch]);
        let beta = r.read(&format!("{bn}.bias"), &[out_ch]);
        let mean = r.read(&format!("{bn}.running_mean"), &[out_ch]);
        let var = r.read(&format!("{bn}.running_var"), &[out_ch]);
        let folded = match (w, b, gamma, beta, mean, var) {
            (Some(w), Some(b), Some(gamma), Some(beta), Some(mean), Some(var)) => {
                // Columns past in_ch (padding of the grouped rows) stay zero.
                let mut fw = vec![0f32; out_ch * in_padded];
                let mut fb = vec![0f32; out_ch];
                for o in 0..out_ch {
                    let scale = gamma[o] as f64 / (var[o] as f64 + eps as f64).sqrt();
                    for i in 0..in_ch {
                        fw[o * in_padded + i] = (w[o * in_ch + i] as f64 * scale) as f32;
                    }
                    fb[o] = ((b[o] as f64 - mean[o] as f64) * scale + beta[o] as f64) as f32;
                }
                Some((fw, fb))
            }
            _ => None,
        };
        let (fw, fb) = folded.unzip();
        let xyz_weight = match input.xyz_column {
            Some(col) => {
                let data = fw.as_ref().map(|w| {
                    (0..out_ch)
                        .flat_map(|o| w[o * in_padded + col..o * in_padded + col + 3].to_vec())
                        .collect::<Vec<f32>>()
                });
                Some(g.weight_or_placeholder(&format!("{conv}.weight[xyz]"), &[out_ch, 3], data)?)
            }
            None => None,
        };
        Ok(ConvBn {
            weight: g.weight_or_placeholder(&format!("{conv}.weight"), &[out_ch, in_padded], fw)?,
            bias: g.weight_or_placeholder(&format!("{conv}.bias"), &[out_ch], fb)?,
            xyz_weight,
        })
    }
}

/// A shared MLP: 1×1 conv + BN + ReLU layers, then a max over the neighbourhood.
struct SharedMlp {
    layers: Vec<ConvBn>,
    widest: usize,
    /// Channels of the grouped rows it takes (3 + C rounded up to a multiple of 4).
    padded_input: usize,
}

impl SharedMlp {
    fn new(
        r: &mut WeightReader,
        g: &mut Graph,
        (conv, bn): (&str, &str),
        in_ch: usize,
        xyz_column: Option<usize>,
        widths: &[usize],
        eps: f32,
    ) -> Result<Self, ModelError> {
        let mut layers = Vec::new();
        // The grouped rows are zero-padded to a multiple of 4 channels (3 + C is odd in
        // every standard config), so the first product loads vec4s like the others.
        let padded = in_ch.next_multiple_of(4);
        let mut c = ConvInput {
            channels: in_ch,
            padded,
            xyz_column,
        };
        for (j, &w) in widths.iter().enumerate() {
            layers.push(ConvBn::new(
                r,
                g,
                &format!("{conv}.{j}"),
                &format!("{bn}.{j}"),
                c,
                w,
                eps,
            )?);
            c = ConvInput {
                channels: w,
                padded: w,
                xyz_column: None,
            };
        }
        let widest = widths.iter().copied().chain([padded]).max().unwrap_or(padded);
        Ok(SharedMlp {
            layers,
            widest,
            padded_input: padded,
        })
    }

    /// `grouped (b, s, k, c_in)` → `(b, s, c_out)`.
    fn forward(&self, g: &mut Graph, grouped: Value) -> Result<Value, ModelError> {
        let first = g.linear(grouped, self.layers[0].weight, Some(self.layers[0].bias), UnaryOp::Relu)?;
        self.forward_from_first(g, first)
    }

    /// Layers after the first, then the max over the neighbourhood (dim 2).
    fn forward_from_first(&self, g: &mut Graph, first: Value) -> Result<Value, ModelError> {
        let mut x = first;
        for l in &self.layers[1..] {
            x = g.linear(x, l.weight, Some(l.bias), UnaryOp::Relu)?;
        }
        Ok(g.reduce(ReduceOp::Max, x, 2, false)?)
    }

    /// `(P, C)` of [`Graph::group_projected`]: the first layer applied once per point to the
    /// (padded) point rows and its xyz columns once per centroid.
    fn project(&self, g: &mut Graph, point_rows: Value, centroids: Value) -> Result<(Value, Value), ModelError> {
        let first = &self.layers[0];
        let xyz_weight = first.xyz_weight.expect("sampled levels keep the xyz columns");
        let none = UnaryOp::None;
        Ok((
            g.linear(point_rows, first.weight, None, none)?,
            g.linear(centroids, xyz_weight, None, none)?,
        ))
    }
}

/// A contiguous block of centroids processed at once: batch elements `b0..b0+nb`, and
/// centroids `s0..s0+ns` of each.
#[derive(Clone, Copy, Debug)]
struct Chunk {
    b0: usize,
    nb: usize,
    s0: usize,
    ns: usize,
}

/// How many chunks [`chunks`] makes of `(batch, centroids)`: whole clouds per chunk when one
/// cloud fits the budget, else runs of centroids (at least one) per cloud.
fn chunk_count(batch: usize, centroids: usize, bytes_per_centroid: u64, budget: u64) -> u64 {
    let per_batch = bytes_per_centroid.saturating_mul(centroids as u64);
    if per_batch <= budget {
        let step = (budget / per_batch.max(1)).clamp(1, batch.max(1) as u64);
        (batch as u64).div_ceil(step)
    } else {
        let step = (budget / bytes_per_centroid.max(1)).max(1);
        (batch as u64).saturating_mul((centroids as u64).div_ceil(step))
    }
}

/// Splits `(batch, centroids)` so that `row_bytes × rows` of each chunk stays within budget
/// (call [`chunk_count`] first: this allocates one entry per chunk).
fn chunks(batch: usize, centroids: usize, bytes_per_centroid: u64, budget: u64) -> Vec<Chunk> {
    let per_batch = bytes_per_centroid.saturating_mul(centroids as u64);
    let mut out = Vec::new();
    if per_batch <= budget {
        let step = usize::try_from(budget / per_batch.max(1))
            .unwrap_or(usize::MAX)
            .clamp(1, batch.max(1));
        for b0 in (0..batch).step_by(step) {
            out.push(Chunk {
                b0,
                nb: step.min(batch - b0),
                s0: 0,
                ns: centroids,
            });
        }
    } else {
        let step = usize::try_from(budget / bytes_per_centroid.max(1))
            .unwrap_or(usize::MAX)
            .max(1);
        for b0 in 0..batch {
            for s0 in (0..centroids).step_by(step) {
                out.push(Chunk {
                    b0,
                    nb: 1,
                    s0,
                    ns: step.min(centroids - s0),
                });
            }
        }
    }
    out
}

/// [`chunks`], refused with [`ModelError::Config`] past [`MAX_CHUNKS`].
fn checked_chunks(
    level: usize,
    what: &str,
    (batch, centroids): (usize, usize),
    bytes_per_centroid: u64,
    budget: u64,
) -> Result<Vec<Chunk>, ModelError> {
    let count = chunk_count(batch, centroids, bytes_per_centroid, budget);
    if count > MAX_CHUNKS as u64 {
        let total = bytes_per_centroid
            .saturating_mul(centroids as u64)
            .saturating_mul(batch as u64);
        return Err(config_error(
            format!("sa[{level}] {what}"),
            format!("at most {MAX_CHUNKS} chunks of chunk_bytes {budget} per level"),
            format!("{batch} × {centroids} × {bytes_per_centroid} bytes = {total} bytes, {count} chunks"),
        ));
    }
    Ok(chunks(batch, centroids, bytes_per_centroid, budget))
}

/// Runs `per_chunk` on every chunk and stitches the `(nb, ns, C)` results into `(B, S, C)`.
fn chunked(
    g: &mut Graph,
    parts: &[Chunk],
    mut per_chunk: impl FnMut(&mut Graph, Chunk) -> Result<Value, ModelError>,
) -> Result<Value, ModelError> {
    let mut by_batch: Vec<Value> = Vec::new();
    let mut row: Vec<Value> = Vec::new();
    for (i, &c) in parts.iter().enumerate() {
        row.push(per_chunk(g, c)?);
        let row_done = parts.get(i + 1).is_none_or(|n| n.s0 == 0);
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
    chunk_bytes: u64,
}

/// A level's [`SharedMlp`] from its modules `conv` and `bn` in `w` (the level, `sa{i}`).
fn load_mlp(
    w: &mut WeightScope,
    (conv, bn): (&str, &str),
    in_ch: usize,
    xyz_column: Option<usize>,
    widths: &[usize],
    eps: f32,
) -> Result<SharedMlp, ModelError> {
    let (conv, bn) = (w.key(conv), w.key(bn));
    let (r, g) = w.parts();
    SharedMlp::new(r, g, (&conv, &bn), in_ch, xyz_column, widths, eps)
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
                        mlp: load_mlp(&mut p, ("mlp_convs", "mlp_bns"), c + 3, Some(0), mlp, cfg.bn_eps)?,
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
                            mlp: load_mlp(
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
                    mlp: load_mlp(&mut p, ("mlp_convs", "mlp_bns"), c + 3, None, mlp, cfg.bn_eps)?,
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
                // Per-point rows in the grouped order ([xyz, f] or [f, xyz]), zero-padded.
                let pad = scales[0].mlp.padded_input - (feat_ch + 3);
                let mut row_parts = match (feats, *xyz_first) {
                    (Some(f), true) => vec![xyz, f],
                    (Some(f), false) => vec![f, xyz],
                    (None, _) => vec![xyz],
                };
                if pad > 0 {
                    row_parts.push(g.weight("point_row_padding", &[batch, n, pad], vec![0.0; batch * n * pad])?);
                }
                let point_rows = if row_parts.len() == 1 {
                    xyz
                } else {
                    g.concat(&row_parts, 2)?
                };
                let mut per_scale = Vec::new();
                for sc in scales {
                    let index = g.ball_query(xyz, centroids, sc.radius, sc.nsample)?;
                    let (projected_points, projected_centroids) = sc.mlp.project(g, point_rows, centroids)?;
                    let bias = sc.mlp.layers[0].bias;
                    let bytes = (sc.nsample as u64).saturating_mul(sc.mlp.widest as u64 * 4);
                    let parts = checked_chunks(level, "grouped rows", (batch, *npoint), bytes, self.chunk_bytes)?;
                    let f = chunked(g, &parts, |g, c| {
                        let p = g.narrow(projected_points, 0, c.b0, c.nb)?;
                        let cv = g.narrow(projected_centroids, 0, c.b0, c.nb)?;
                        let cv = g.narrow(cv, 1, c.s0, c.ns)?;
                        let iv = g.narrow(index, 0, c.b0, c.nb)?;
                        let iv = g.narrow(iv, 1, c.s0, c.ns)?;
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
                let pad = mlp.padded_input - (feat_ch + 3);
                if pad > 0 {
                    parts.push(g.weight("group_all_padding", &[batch, n, pad], vec![0.0; batch * n * pad])?);
                }
                let grouped = if parts.len() == 1 { xyz } else { g.concat(&parts, 2)? };
                let grouped = g.reshape(grouped, &[batch as isize, 1, n as isize, mlp.padded_input as isize])?;
                // Chunks of whole clouds; a cloud too large on its own is split into runs of
                // points whose maxima are maxed again.
                let row = mlp.widest as u64 * 4;
                let bytes = (n as u64).saturating_mul(row);
                let parts = checked_chunks(level, "group-all rows", (batch, n), row, self.chunk_bytes)?;
                let features = chunked(g, &parts, |g, c| {
                    let v = g.narrow(grouped, 0, c.b0, c.nb)?;
                    let v = g.narrow(v, 2, c.s0, c.ns)?;
                    mlp.forward(g, v)
                })?;
                let features = if bytes > self.chunk_bytes {
                    g.reduce(ReduceOp::Max, features, 1, true)?
                } else {
                    features
                };
                let zeros = g.weight("sa_xyz_origin", &[batch, 1, 3], vec![0.0; batch * 3])?;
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
pub fn build_graph(cfg: &Config, weights: &Weights, inputs: &HashMap<String, Vec<usize>>) -> Result<Graph, ModelError> {
    let (ps, fs) = input_shapes(cfg, inputs)?;
    let mut g = Graph::new();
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
    fn build(cfg: &Config, weights: &Weights, inputs: &crate::InputShapes) -> Result<Graph, ModelError> {
        build_graph(cfg, weights, inputs)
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

    #[test]
    fn chunks_cover_everything_once() {
        for (batch, s, per, budget) in [(32, 128, 1000, 1_000_000), (3, 100, 50_000, 1_000_000), (1, 7, 10, 25)] {
            let parts = chunks(batch, s, per, budget);
            let total: usize = parts.iter().map(|c| c.nb * c.ns).sum();
            assert_eq!(total, batch * s);
            assert!(parts
                .iter()
                .all(|c| c.nb * c.ns * per as usize <= budget as usize || c.nb * c.ns == 1));
        }
    }
}
