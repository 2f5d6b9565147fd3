//! LIF-Net (seed `000_cecb072a8b89f83b.txt`, section III): the HMR2.0 ViTPose image encoder,
//! a PointNet++ LiDAR encoder, cross-attention fusion (Eq. 1) and HMR2's SMPL decoder head.
//!
//! Fusion: the image tokens `f_img (B, N, D)` are the queries; the LiDAR feature projected
//! by `fusion.lidar_proj` (Linear 1024 → D) is one key/value token (`lidar_tokens:
//! "global"`, the paper), or the sa2 centroid features projected by `fusion.lidar_token_proj`
//! (Linear C_sa2 → D) are 128 of them (`"sa2"`); `fusion.attn` is an
//! `nn.MultiheadAttention(D, heads, batch_first=True)`, and `f_fusion = f_img + attn(f_img, l, l)`.
//! `modality: "image"` feeds the head `f_img` alone (HMR2 itself, the paper's image-only
//! ablation; only `backbone.` and `smpl_head.` weights are read), `"lidar"` the projected
//! LiDAR tokens alone. One full checkpoint runs in every modality: the groups a modality
//! does not read are ignored ([`Config::unused_weight_groups`]), a missing group it reads is
//! an error naming it.
//!
//! Keys: `backbone.*` and `smpl_head.*` (an HMR2 checkpoint), `lidar_encoder.sa{i}.*`
//! (yanx27's PointNet++), `fusion.{lidar_proj,lidar_token_proj,attn}.*`.

use posefuse_engine::nn::{Linear, MultiheadAttention, MultiheadAttentionConfig, WeightScope};
use posefuse_engine::{Graph, MemoryBudget, Value, WeightReader, Weights};
use serde::Deserialize;

use crate::hmr2::{self, SmplHead};
use crate::pointnet2::{self, PointNet2};
use crate::vit::VisionTransformer;
use crate::{input_shape, ModelError};

/// Which features the head attends to.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum Modality {
    /// Image tokens refined by cross-attention to the LiDAR tokens (LIF-Net).
    #[default]
    Fusion,
    /// Image tokens only (HMR2.0).
    Image,
    /// Projected LiDAR tokens only.
    Lidar,
}

/// Which LiDAR features become key/value tokens.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum LidarTokens {
    /// The 1024-d global feature: one token (the paper).
    #[default]
    Global,
    /// The sa2 centroid features: one token per centroid.
    Sa2,
}

/// Fusion settings (every key optional, defaults in [`FusionConfig::default`]).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
#[non_exhaustive]
pub struct FusionConfig {
    /// `"fusion"` (default), `"image"` or `"lidar"`.
    pub modality: Modality,
    /// `"global"` (default) or `"sa2"`.
    pub lidar_tokens: LidarTokens,
    /// Heads of `fusion.attn`.
    pub heads: usize,
}

impl Default for FusionConfig {
    /// LIF-Net as published: image tokens attending to the one global LiDAR token, 8 heads.
    fn default() -> Self {
        FusionConfig {
            modality: Modality::Fusion,
            lidar_tokens: LidarTokens::Global,
            heads: 8,
        }
    }
}

/// LIF-Net configuration.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct Config {
    /// Image encoder + head (as the `hmr2` model).
    pub hmr2: hmr2::Config,
    /// LiDAR encoder.
    pub pointnet2: pointnet2::Config,
    /// Fusion.
    pub fusion: FusionConfig,
}

/// The JSON form: `vit` and `head` are read as the `hmr2` model reads them, and `pointnet2`
/// (optional) as the `pointnet2` model does, so those stay JSON and are converted by
/// [`Config::from_json`]; `fusion` is a [`FusionConfig`] (left out or `null`: the default).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ConfigJson {
    vit: serde_json::Value,
    head: Option<serde_json::Value>,
    pointnet2: Option<serde_json::Value>,
    fusion: Option<FusionConfig>,
}

impl Config {
    /// `{"vit": .., "head": .., "pointnet2": .., "fusion": {"modality", "lidar_tokens",
    /// "heads"}}`; `vit` and `head` as for `hmr2`, `pointnet2` defaults to LIF-Net's SSG
    /// encoder. [Validated](Self::validate).
    pub fn from_json(v: &serde_json::Value) -> Result<Self, ModelError> {
        let raw: ConfigJson =
            crate::deserialize("lifnet", "JSON", "{\"vit\", \"head\", \"pointnet2\", \"fusion\"}", v)?;
        let mut h = serde_json::json!({ "vit": raw.vit });
        if let Some(head) = raw.head {
            h["head"] = head;
        }
        let cfg = Config {
            hmr2: hmr2::Config::from_json(&h)?,
            pointnet2: match raw.pointnet2 {
                Some(p) => pointnet2::Config::from_json(&p)?,
                None => pointnet2::Config::lifnet(),
            },
            fusion: raw.fusion.unwrap_or_default(),
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every value ([`from_json`](Self::from_json) calls it): the image model
    /// ([`hmr2::Config::validate`]) and the encoder ([`pointnet2::Config::validate`]);
    /// `fusion.heads` a divisor of the image width; `"sa2"` tokens only from a PointNet++ of
    /// at least two levels.
    pub fn validate(&self) -> Result<(), ModelError> {
        self.hmr2.validate()?;
        self.pointnet2.validate()?;
        let (width, heads) = (self.hmr2.vit.embed_dim, self.fusion.heads);
        if heads == 0 || !width.is_multiple_of(heads) {
            return Err(ModelError::config(
                "lifnet",
                "fusion.heads",
                format!("a divisor of the image width {width}"),
                heads.to_string(),
            ));
        }
        if self.fusion.lidar_tokens == LidarTokens::Sa2 && self.pointnet2.sa.len() < 2 {
            return Err(ModelError::config(
                "lifnet",
                "fusion.lidar_tokens",
                "\"global\" with a PointNet++ of fewer than two levels",
                "\"sa2\"",
            ));
        }
        Ok(())
    }

    fn uses_lidar(&self) -> bool {
        self.fusion.modality != Modality::Image
    }

    fn uses_image(&self) -> bool {
        self.fusion.modality != Modality::Lidar
    }

    /// Key prefixes of a full LIF-Net checkpoint that this modality and token choice do not
    /// read, so loading ignores them: `backbone.` for `lidar`; `lidar_encoder.` and `fusion.`
    /// for `image`; `fusion.attn.` unless `fusion`; the projection of the other
    /// `lidar_tokens` choice.
    pub fn unused_weight_groups(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        if !self.uses_image() {
            v.push("backbone.");
        }
        if !self.uses_lidar() {
            v.extend(["lidar_encoder.", "fusion."]);
            return v;
        }
        if self.fusion.modality != Modality::Fusion {
            v.push("fusion.attn.");
        }
        v.push(match self.fusion.lidar_tokens {
            LidarTokens::Global => "fusion.lidar_token_proj.",
            LidarTokens::Sa2 => "fusion.lidar_proj.",
        });
        v
    }

    /// Weight groups (key prefixes, see [`WEIGHT_GROUPS`]) the modality reads: `backbone.`
    /// unless `lidar`; `smpl_head.`; unless `image`, `lidar_encoder.` and the projection of
    /// the `lidar_tokens` choice; `fusion.attn.` for `fusion`.
    pub fn weight_groups(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        if self.uses_image() {
            v.push("backbone.");
        }
        v.push("smpl_head.");
        if self.uses_lidar() {
            v.push("lidar_encoder.");
            v.push(match self.fusion.lidar_tokens {
                LidarTokens::Global => "fusion.lidar_proj.",
                LidarTokens::Sa2 => "fusion.lidar_token_proj.",
            });
        }
        if self.fusion.modality == Modality::Fusion {
            v.push("fusion.attn.");
        }
        v
    }
}

struct Fusion {
    lidar_proj: Linear,
    attn: Option<MultiheadAttention>,
}

/// The loaded model.
pub struct LifNet {
    cfg: Config,
    /// Absent for `modality: lidar`, which never looks at the image.
    backbone: Option<VisionTransformer>,
    lidar: Option<(PointNet2, Fusion)>,
    head: SmplHead,
}

impl LifNet {
    /// Loads every part the modality needs from the module `w` is at.
    pub fn new(mut w: WeightScope, cfg: &Config) -> Result<Self, ModelError> {
        let d = cfg.hmr2.vit.embed_dim;
        let backbone = if cfg.uses_image() {
            Some(VisionTransformer::new(w.by_ref(), &cfg.hmr2.vit)?)
        } else {
            None
        };
        let lidar = if cfg.uses_lidar() {
            let encoder = PointNet2::new(w.pp("lidar_encoder"), &cfg.pointnet2)?;
            let mut fusion = w.pp("fusion");
            let lidar_proj = match cfg.fusion.lidar_tokens {
                LidarTokens::Global => Linear::load(fusion.pp("lidar_proj"), cfg.pointnet2.out_channels(), d, true)?,
                LidarTokens::Sa2 => {
                    let c = cfg
                        .pointnet2
                        .sa
                        .get(1)
                        .map(pointnet2::Level::out_channels)
                        .ok_or_else(|| {
                            ModelError::config(
                                "lifnet",
                                "fusion.lidar_tokens",
                                "\"global\" with a PointNet++ of fewer than two levels",
                                "\"sa2\"",
                            )
                        })?;
                    Linear::load(fusion.pp("lidar_token_proj"), c, d, true)?
                }
            };
            let attn = match cfg.fusion.modality {
                Modality::Fusion => Some(MultiheadAttention::load(
                    fusion.pp("attn"),
                    MultiheadAttentionConfig::new(d, cfg.fusion.heads),
                )?),
                _ => None,
            };
            Some((encoder, Fusion { lidar_proj, attn }))
        } else {
            None
        };
        let head = SmplHead::new(w.pp("smpl_head"), &cfg.hmr2.head)?;
        w.ignore_prefix("discriminator.");
        w.ignore_prefix("smpl.");
        // One full checkpoint serves every modality (a sensor dropout needs no other file):
        // the groups this modality does not read are ignored, the ones it reads must be
        // complete.
        for group in cfg.unused_weight_groups() {
            w.ignore_prefix(group);
        }
        Ok(LifNet {
            cfg: cfg.clone(),
            backbone,
            lidar,
            head,
        })
    }

    /// `image (B, 3, 256, 192)` (unless `modality: lidar`), `points (B, N, 3)` (unless
    /// `modality: image`) → the head's predictions.
    pub fn forward(
        &self,
        g: &mut Graph,
        image: Option<Value>,
        points: Option<Value>,
    ) -> Result<hmr2::HeadOutput, ModelError> {
        let f_img = match (&self.backbone, image) {
            (Some(backbone), Some(image)) => Some(g.scoped("backbone", |g| backbone.forward(g, image))?),
            (Some(_), None) => {
                return Err(ModelError::input(
                    "lifnet",
                    "image",
                    "(B, 3, 256, 192) for modality fusion or image",
                    "no such input",
                ))
            }
            (None, _) => None,
        };
        let context = match (&self.lidar, points) {
            (None, _) => f_img.expect("image-only models have a backbone"),
            (Some((encoder, fusion)), Some(points)) => {
                let levels = g.scoped("lidar_encoder", |g| encoder.forward(g, points, None))?;
                g.scoped("fusion", |g| self.fuse(g, fusion, &levels, f_img))?
            }
            (Some(_), None) => {
                return Err(ModelError::input(
                    "lifnet",
                    "points",
                    "(B, N, 3) for modality fusion or lidar",
                    "no such input",
                ))
            }
        };
        self.head.forward(g, context)
    }

    /// The fusion step (nodes under `fusion.`): the LiDAR tokens projected to the image width,
    /// and with `modality: fusion`, `f_img + attn(f_img, tokens, tokens)`.
    fn fuse(
        &self,
        g: &mut Graph,
        fusion: &Fusion,
        levels: &[pointnet2::LevelOutput],
        f_img: Option<Value>,
    ) -> Result<Value, ModelError> {
        let tokens = match self.cfg.fusion.lidar_tokens {
            LidarTokens::Global => {
                let last = levels.last().expect("at least one level").features;
                let global = g.reduce(posefuse_engine::ReduceOp::Max, last, 1, true)?;
                fusion.lidar_proj.forward(g, global)?
            }
            LidarTokens::Sa2 => {
                // LifNet::new already refused "sa2" with fewer than two levels.
                let sa2 = levels.get(1).ok_or_else(|| {
                    ModelError::config(
                        "lifnet",
                        "fusion.lidar_tokens",
                        "a PointNet++ of at least two levels for \"sa2\"",
                        format!("{} levels", levels.len()),
                    )
                })?;
                fusion.lidar_proj.forward(g, sa2.features)?
            }
        };
        Ok(match (&fusion.attn, f_img) {
            (Some(attn), Some(f_img)) => {
                let a = attn.forward(g, f_img, tokens, tokens, None)?;
                g.add(f_img, a)?
            }
            _ => tokens,
        })
    }
}

pub(crate) fn expected_weights(cfg: &Config) -> Result<Vec<(String, Vec<usize>)>, ModelError> {
    let empty = Weights::from_f32(Vec::new())?;
    let mut g = Graph::new();
    let mut r = WeightReader::new(&empty, "lifnet");
    LifNet::new(WeightScope::new(&mut r, &mut g), cfg)?;
    Ok(r.missing().to_vec())
}

/// The weight groups (key prefixes) of a full LIF-Net checkpoint; each modality reads some
/// ([`Config::weight_groups`]) and ignores the others ([`Config::unused_weight_groups`]).
pub const WEIGHT_GROUPS: [&str; 6] = [
    "backbone.",
    "smpl_head.",
    "lidar_encoder.",
    "fusion.lidar_proj.",
    "fusion.lidar_token_proj.",
    "fusion.attn.",
];

/// The [`WEIGHT_GROUPS`] a weights file holds, to say which parts of LIF-Net it has.
pub fn weight_groups(weights: &Weights) -> Vec<&'static str> {
    WEIGHT_GROUPS
        .into_iter()
        .filter(|p| weights.keys().any(|k| k.starts_with(p)))
        .collect()
}

/// The runner's graph: inputs `image (B, 3, 256, 192)` (unless `modality: lidar`) and
/// `points (B, N, 3)` (unless `modality: image`); outputs as the `hmr2` model's
/// (`global_orient`, `body_pose`, `betas`, `pred_cam`, `pred_cam_t`, `pred_pose_6d`).
pub fn build_graph(cfg: &Config, weights: &Weights, inputs: &crate::InputShapes, budget: MemoryBudget) -> crate::Built {
    let image_shape = cfg
        .uses_image()
        .then(|| hmr2::image_shape("lifnet", &cfg.hmr2.vit, inputs))
        .transpose()?;
    let batch = image_shape.as_ref().map(|s| s[0]);
    let points_shape = if cfg.uses_lidar() {
        let b = batch.map_or("B".to_string(), |b| b.to_string());
        let p = input_shape("lifnet", inputs, "points", &format!("({b}, N, 3)"))?.to_vec();
        if p.len() != 3 || batch.is_some_and(|b| p[0] != b) || p[0] == 0 || p[2] != 3 || p[1] == 0 {
            return Err(ModelError::input(
                "lifnet",
                "points",
                format!("({b}, N ≥ 1, 3): an empty cloud cannot be fused"),
                format!("{p:?}"),
            ));
        }
        Some(p)
    } else {
        None
    };
    let needed = cfg.weight_groups();
    let present = weight_groups(weights);
    let absent: Vec<&str> = needed.iter().copied().filter(|p| !present.contains(p)).collect();
    if !absent.is_empty() {
        return Err(ModelError::MissingGroups {
            model: "lifnet",
            needed_by: format!("modality {:?}", cfg.fusion.modality),
            missing: absent.iter().map(|g| g.to_string()).collect(),
            present: present.iter().map(|g| g.to_string()).collect(),
        });
    }
    let mut g = Graph::for_budget(budget);
    let image = image_shape.map(|s| g.input("image", &s)).transpose()?;
    let points = points_shape.map(|p| g.input("points", &p)).transpose()?;
    let mut r = WeightReader::new(weights, "lifnet");
    let model = LifNet::new(WeightScope::new(&mut r, &mut g), cfg)?;
    let out = model.forward(&mut g, image, points)?;
    hmr2::add_smpl_outputs(&mut g, &mut r, weights, &out, &cfg.hmr2.head)?;
    r.finish()?;
    hmr2::add_head_outputs(&mut g, &out, cfg.hmr2.head.joints)?;
    Ok(g)
}

/// The `lifnet` runner: the model built by this file.
impl crate::Model for LifNet {
    const NAME: &'static str = "lifnet";
    const SUMMARY: &'static str = "LIF-Net: crop + LiDAR points → SMPL parameters, fused by cross-attention";
    type Config = Config;
    fn config(json: &serde_json::Value) -> Result<Config, ModelError> {
        Config::from_json(json)
    }
    fn build(cfg: &Config, weights: &Weights, inputs: &crate::InputShapes, budget: MemoryBudget) -> crate::Built {
        build_graph(cfg, weights, inputs, budget)
    }
    fn weights(cfg: &Config, _: &crate::InputShapes, _: Option<&Weights>) -> Result<crate::WeightList, ModelError> {
        expected_weights(cfg)
    }
}
