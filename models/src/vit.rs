//! Vision Transformer image encoder: timm's `VisionTransformer.forward_features`, or the
//! ViTPose backbone HMR2.0 uses ([`Variant::VitPose`]).
//!
//! Keys (timm `state_dict`): `patch_embed.proj.{weight,bias}`, `cls_token`, `pos_embed`,
//! `blocks.{i}.{norm1,attn.qkv,attn.proj,norm2,mlp.fc1,mlp.fc2}.{weight,bias}`, `norm.*`.
//! Classifier keys (`head.*`, `fc_norm.*`) are ignored. The ViTPose variant (4D-Humans'
//! `hmr2/models/backbones/vit.py`) has the same block keys, a patch embedding with padding
//! 2, no class token, a `pos_embed` of `1 + N` rows applied as
//! `x + pos_embed[:, 1:] + pos_embed[:, :1]`, and `last_norm` instead of `norm`. Every size
//! (S/B/L/H) comes from the same code through [`Config`].

use std::collections::HashMap;

use posefuse_engine::nn::{FusedQkvAttention, LayerNorm, Mlp, WeightScope};
use posefuse_engine::{Graph, MemoryBudget, UnaryOp, Value, WeightReader, Weights};
use serde::Deserialize;

use crate::{check_size, checked_product, input_shape, ModelError, MAX_CONFIG_COUNT, MAX_CONFIG_DEPTH};

/// Which ViT family's embedding and key layout.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum Variant {
    /// timm's `VisionTransformer`.
    #[default]
    Timm,
    /// ViTPose as in HMR2.0: patch padding 2, no class token, `pos_embed[:, :1]` added to
    /// every patch, `last_norm`.
    VitPose,
}

/// ViT configuration (the runner's JSON keys). The sizes `img_size`, `patch_size`,
/// `embed_dim`, `depth`, `num_heads` and `mlp_ratio` are required; the others default as in
/// [`Config::default`].
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
#[non_exhaustive]
pub struct Config {
    /// Input `[H, W]` (non-square allowed, e.g. `[256, 192]`).
    pub img_size: [usize; 2],
    /// Patch size (kernel and stride of the patch embedding).
    pub patch_size: usize,
    /// Token width D.
    pub embed_dim: usize,
    /// Number of blocks.
    pub depth: usize,
    /// Attention heads (D must be divisible).
    pub num_heads: usize,
    /// MLP hidden width = `mlp_ratio · D`.
    pub mlp_ratio: f32,
    /// Bias on the fused qkv projection.
    pub qkv_bias: bool,
    /// Prepend a class token (default: true, false with variant `"vitpose"`).
    pub class_token: bool,
    /// LayerNorm epsilon (timm uses 1e-6).
    pub ln_eps: f32,
    /// Apply the final `norm` (timm: off when `global_pool='avg'` moves it to `fc_norm`).
    pub final_norm: bool,
    /// `"timm"` (default) or `"vitpose"` (HMR2's backbone; implies no class token).
    pub variant: Variant,
    /// Key prefix of the parameters (`"backbone"` for an HMR2 checkpoint), without the dot.
    pub prefix: String,
}

/// The keys a JSON config must give: the sizes, which were always required (serde has no
/// required field under a container `default`, so `from_json` checks these by name, with
/// serde's own message).
const REQUIRED_KEYS: [&str; 6] = ["img_size", "patch_size", "embed_dim", "depth", "num_heads", "mlp_ratio"];

impl Default for Config {
    /// timm's `VisionTransformer()`: ViT-B/16 at 224 × 224 (768 wide, 12 blocks, 12 heads, MLP
    /// ratio 4), qkv bias, a class token, LayerNorm ε 1e-6, the final norm, no key prefix.
    fn default() -> Self {
        Config {
            img_size: [224, 224],
            patch_size: 16,
            embed_dim: 768,
            depth: 12,
            num_heads: 12,
            mlp_ratio: 4.0,
            qkv_bias: true,
            class_token: true,
            ln_eps: 1e-6,
            final_norm: true,
            variant: Variant::Timm,
            prefix: String::new(),
        }
    }
}

impl Config {
    /// Parses the runner's JSON (the sizes required, the rest defaulting as in
    /// [`Config::default`]) and [validates](Self::validate) it.
    pub fn from_json(v: &serde_json::Value) -> Result<Self, ModelError> {
        let expected = "the keys in the README's runner table";
        let mut cfg: Self = crate::deserialize("vit", "JSON", expected, v)?;
        // The sizes are given by key, or as the first six values of serde's positional form.
        let missing = match v {
            serde_json::Value::Object(keys) => REQUIRED_KEYS.iter().find(|&&k| !keys.contains_key(k)),
            serde_json::Value::Array(values) => REQUIRED_KEYS.get(values.len()),
            _ => None,
        };
        if let Some(key) = missing {
            return Err(ModelError::config(
                "vit",
                "JSON",
                expected,
                format!("missing field `{key}`"),
            ));
        }
        // ViTPose has no class token: the default follows the variant.
        if cfg.variant == Variant::VitPose && v.get("class_token").is_none() {
            cfg.class_token = false;
        }
        cfg.validate()?;
        Ok(cfg)
    }

    /// A timm size preset: `"small"` (384, 12 blocks, 6 heads), `"base"` (768, 12, 12),
    /// `"large"` (1024, 24, 16) or `"huge"` (1280, 32, 16), MLP ratio 4.
    pub fn preset(size: &str, img_size: [usize; 2], patch_size: usize) -> Option<Self> {
        let (embed_dim, depth, num_heads) = match size {
            "small" | "s" => (384, 12, 6),
            "base" | "b" => (768, 12, 12),
            "large" | "l" => (1024, 24, 16),
            "huge" | "h" => (1280, 32, 16),
            _ => return None,
        };
        Some(Self {
            img_size,
            patch_size,
            embed_dim,
            depth,
            num_heads,
            ..Self::default()
        })
    }

    /// HMR2.0's ViTPose backbone at a size (`"huge"` is HMR2's own: 1280, 32 blocks, 16
    /// heads) on its 256 × 192 input, keys under `backbone.`.
    pub fn vitpose_preset(size: &str) -> Option<Self> {
        let mut c = Self::preset(size, [256, 192], 16)?;
        c.class_token = false;
        c.variant = Variant::VitPose;
        c.prefix = "backbone".into();
        Some(c)
    }

    /// Zero padding of the patch-embedding convolution (ViTPose: `4 + 2 (ratio / 2 − 1)` = 2).
    pub fn patch_padding(&self) -> usize {
        match self.variant {
            Variant::Timm => 0,
            Variant::VitPose => 2,
        }
    }

    /// Checks every value ([`from_json`](Self::from_json) and [`VisionTransformer::new`] call
    /// it): image sides, `patch_size`, `embed_dim`, `num_heads` 1 to [`MAX_CONFIG_COUNT`];
    /// `depth` at most [`MAX_CONFIG_DEPTH`]; the sides multiples of the patch; the patch grid at
    /// most [`MAX_CONFIG_COUNT`] tokens; `embed_dim` divisible by `num_heads`; and the MLP's
    /// hidden width `⌊embed_dim · mlp_ratio⌋` (timm's `int(D · ratio)`) a whole number of
    /// units from 1 to [`MAX_CONFIG_COUNT`].
    pub fn validate(&self) -> Result<(), ModelError> {
        let err = |what: &str, expected: String, found: String| Err(ModelError::config("vit", what, expected, found));
        for (i, &side) in self.img_size.iter().enumerate() {
            check_size("vit", format!("img_size[{i}]"), side, 1, MAX_CONFIG_COUNT)?;
        }
        check_size("vit", "patch_size", self.patch_size, 1, MAX_CONFIG_COUNT)?;
        check_size("vit", "embed_dim", self.embed_dim, 1, MAX_CONFIG_COUNT)?;
        check_size("vit", "num_heads", self.num_heads, 1, MAX_CONFIG_COUNT)?;
        check_size("vit", "depth", self.depth, 0, MAX_CONFIG_DEPTH)?;
        if self.patch_size == 0 || self.img_size.iter().any(|&s| s == 0 || s % self.patch_size != 0) {
            return err(
                "img_size",
                format!("positive multiples of patch_size {}", self.patch_size),
                format!("{:?}", self.img_size),
            );
        }
        if self.num_heads == 0 || !self.embed_dim.is_multiple_of(self.num_heads) {
            return err(
                "embed_dim",
                format!("divisible by num_heads {}", self.num_heads),
                self.embed_dim.to_string(),
            );
        }
        let (gh, gw) = self.grid();
        checked_product(
            "vit",
            "patch grid (tokens)",
            &[gh, gw],
            MAX_CONFIG_COUNT,
            "img_size / patch_size",
        )?;
        if self.mlp_ratio.is_nan() || self.mlp_ratio <= 0.0 {
            return err("mlp_ratio", "positive".into(), self.mlp_ratio.to_string());
        }
        if !(1.0..=MAX_CONFIG_COUNT as f64).contains(&self.hidden_f32()) {
            return err(
                "mlp_ratio",
                format!("a ratio giving an MLP hidden width ⌊embed_dim · mlp_ratio⌋ from 1 to {MAX_CONFIG_COUNT}"),
                format!(
                    "{} (embed_dim {} · {} = {:e})",
                    self.mlp_ratio,
                    self.embed_dim,
                    self.mlp_ratio,
                    self.hidden_f32()
                ),
            );
        }
        if self.variant == Variant::VitPose && self.class_token {
            return err(
                "class_token",
                "false with variant \"vitpose\" (it has no class token)".into(),
                "true".into(),
            );
        }
        Ok(())
    }

    /// Patch grid (rows, columns).
    pub fn grid(&self) -> (usize, usize) {
        // validate() refuses patch_size 0; this keeps grid() total for a Config built in Rust.
        let p = self.patch_size.max(1);
        (self.img_size[0] / p, self.img_size[1] / p)
    }

    /// Tokens out: patches plus the class token.
    pub fn tokens(&self) -> usize {
        let (h, w) = self.grid();
        h * w + self.class_token as usize
    }

    /// `embed_dim · mlp_ratio` as the f32 product the hidden width is truncated from.
    fn hidden_f32(&self) -> f64 {
        (self.embed_dim as f32 * self.mlp_ratio) as f64
    }

    /// The MLP's hidden width, `⌊embed_dim · mlp_ratio⌋` ([`validate`](Self::validate) bounds it).
    fn hidden(&self) -> usize {
        self.hidden_f32().floor() as usize
    }
}

/// One pre-norm transformer block: `x + attn(norm1 x)`, then `x + mlp(norm2 x)`.
struct Block {
    norm1: LayerNorm,
    attn: FusedQkvAttention,
    norm2: LayerNorm,
    mlp: Mlp,
}

impl Block {
    fn new(mut w: WeightScope, cfg: &Config) -> Result<Self, ModelError> {
        let d = cfg.embed_dim;
        Ok(Self {
            norm1: LayerNorm::load(w.pp("norm1"), d, cfg.ln_eps)?,
            attn: FusedQkvAttention::load(w.pp("attn"), d, cfg.num_heads, cfg.qkv_bias)?,
            norm2: LayerNorm::load(w.pp("norm2"), d, cfg.ln_eps)?,
            mlp: Mlp::load(w.pp("mlp"), d, cfg.hidden(), UnaryOp::Gelu)?,
        })
    }

    fn forward(&self, g: &mut Graph, x: Value) -> Result<Value, ModelError> {
        let h = self.norm1.forward(g, x)?;
        let h = g.scoped("attn", |g| self.attn.forward(g, h))?;
        let x = g.add(x, h)?;
        let h = self.norm2.forward(g, x)?;
        let h = g.scoped("mlp", |g| self.mlp.forward(g, h))?;
        Ok(g.add(x, h)?)
    }
}

/// The encoder's parameters as graph values.
pub struct VisionTransformer {
    cfg: Config,
    patch_weight: Value,
    patch_bias: Value,
    cls_token: Option<Value>,
    pos_embed: Value,
    blocks: Vec<Block>,
    norm: Option<LayerNorm>,
}

impl VisionTransformer {
    /// Reads the parameters under `cfg.prefix` (`""` for a bare timm checkpoint) in the
    /// module `w` is at.
    pub fn new(mut w: WeightScope, cfg: &Config) -> Result<Self, ModelError> {
        cfg.validate()?;
        let d = cfg.embed_dim;
        let p = cfg.patch_size;
        let mut w = w.pp(&cfg.prefix);
        let (patch_weight, patch_bias) = {
            let mut proj = w.pp("patch_embed.proj");
            (proj.get("weight", &[d, 3, p, p])?, proj.get("bias", &[d])?)
        };
        let cls_token = cfg.class_token.then(|| w.get("cls_token", &[1, 1, d])).transpose()?;
        let pos_embed = match cfg.variant {
            Variant::Timm => w.get("pos_embed", &[1, cfg.tokens(), d])?,
            // x + pos[:, 1:] + pos[:, :1]: the class slot is folded into every patch row at load.
            Variant::VitPose => {
                let n = cfg.tokens();
                let data = w
                    .read("pos_embed", &[1, n + 1, d])
                    .map(|pos| (0..n * d).map(|i| pos[d + i] + pos[i % d]).collect::<Vec<f32>>());
                w.weight_or_placeholder("pos_embed", &[1, n, d], data)?
            }
        };
        let blocks = (0..cfg.depth)
            .map(|i| Block::new(w.pp(format_args!("blocks.{i}")), cfg))
            .collect::<Result<Vec<_>, _>>()?;
        let norm_key = match cfg.variant {
            Variant::Timm => "norm",
            Variant::VitPose => "last_norm",
        };
        let norm = cfg
            .final_norm
            .then(|| LayerNorm::load(w.pp(norm_key), d, cfg.ln_eps))
            .transpose()?;
        w.ignore_prefix("head.");
        w.ignore_prefix("fc_norm.");
        Ok(Self {
            cfg: cfg.clone(),
            patch_weight,
            patch_bias,
            cls_token,
            pos_embed,
            blocks,
            norm,
        })
    }

    /// `forward_features`: patch embedding, class token, position embedding, blocks, norm.
    ///
    /// # Shapes
    /// `image (B, 3, H, W)` → `tokens (B, N, D)` with `N = (H/p)(W/p) + class_token`.
    pub fn forward(&self, g: &mut Graph, image: Value) -> Result<Value, ModelError> {
        let b = g.shape(image)[0];
        let d = self.cfg.embed_dim;
        let p = self.cfg.patch_size;
        let (gh, gw) = self.cfg.grid();
        let pad = self.cfg.patch_padding();
        let x = g.conv2d_tokens(image, self.patch_weight, Some(self.patch_bias), [p, p], [pad, pad])?;
        let mut x = g.reshape(x, &[b as isize, (gh * gw) as isize, d as isize])?;
        if let Some(cls) = self.cls_token {
            let cls = g.expand(cls, &[b, 1, d])?;
            x = g.concat(&[cls, x], 1)?;
        }
        x = g.add(x, self.pos_embed)?;
        for (i, block) in self.blocks.iter().enumerate() {
            x = g.scoped(format_args!("blocks.{i}"), |g| block.forward(g, x))?;
        }
        if let Some(norm) = &self.norm {
            x = norm.forward(g, x)?;
        }
        Ok(x)
    }
}

pub(crate) fn expected_weights(
    cfg: &Config,
    empty: &Weights,
    inputs: &HashMap<String, Vec<usize>>,
) -> Result<Vec<(String, Vec<usize>)>, ModelError> {
    let _ = input_shape("vit", inputs, "image", "(B, 3, H, W)")?;
    let mut g = Graph::new();
    let mut r = WeightReader::new(empty, "vit");
    VisionTransformer::new(WeightScope::new(&mut r, &mut g), cfg)?;
    Ok(r.missing().to_vec())
}

/// The runner's graph: input `image (B, 3, H, W)`, output `tokens (B, N, D)`.
pub fn build_graph(cfg: &Config, weights: &Weights, inputs: &crate::InputShapes, budget: MemoryBudget) -> crate::Built {
    let [h, w] = cfg.img_size;
    let shape = input_shape("vit", inputs, "image", &format!("(B, 3, {h}, {w})"))?;
    if shape.len() != 4 || shape[1] != 3 || shape[2] != h || shape[3] != w {
        return Err(ModelError::input(
            "vit",
            "image",
            format!("(B, 3, {h}, {w})"),
            format!("{shape:?}"),
        ));
    }
    let mut g = Graph::for_budget(budget);
    let image = g.input("image", shape)?;
    let mut r = WeightReader::new(weights, "vit");
    let vit = VisionTransformer::new(WeightScope::new(&mut r, &mut g), cfg)?;
    r.finish()?;
    let tokens = vit.forward(&mut g, image)?;
    g.output("tokens", tokens)?;
    Ok(g)
}

/// The `vit` runner: timm's `VisionTransformer.forward_features` (or HMR2's ViTPose backbone).
pub struct Vit;

impl crate::Model for Vit {
    const NAME: &'static str = "vit";
    const SUMMARY: &'static str = "ViT encoder (timm VisionTransformer, ViTPose): image → tokens";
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

    fn config_error(v: serde_json::Value) -> (String, String) {
        match Config::from_json(&v) {
            Err(ModelError::Config {
                model: "vit",
                what,
                found,
                ..
            }) => (what, found),
            other => panic!("{v}: expected a vit config error, got {other:?}"),
        }
    }

    #[test]
    fn config_rejects_bad_sizes() {
        let bad = serde_json::json!({"img_size": [250, 192], "patch_size": 16, "embed_dim": 64, "depth": 1, "num_heads": 4, "mlp_ratio": 4.0});
        assert_eq!(config_error(bad), ("img_size".into(), "[250, 192]".into()));
        let bad = serde_json::json!({"img_size": [256, 192], "patch_size": 16, "embed_dim": 65, "depth": 1, "num_heads": 4, "mlp_ratio": 4.0});
        assert_eq!(config_error(bad), ("embed_dim".into(), "65".into()));
        let unknown = serde_json::json!({"img_size": [256, 192], "patch_size": 16, "embed_dim": 64, "depth": 1, "num_heads": 4, "mlp_ratio": 4.0, "typo": 1});
        let (what, found) = config_error(unknown);
        assert!(what == "JSON" && found.starts_with("unknown field `typo`"), "{found}");
    }

    #[test]
    fn sizes_are_required_and_the_rest_default() {
        let sizes = serde_json::json!({"img_size": [32, 32], "patch_size": 16, "embed_dim": 64, "depth": 1, "num_heads": 2, "mlp_ratio": 4.0});
        let want = Config {
            img_size: [32, 32],
            embed_dim: 64,
            depth: 1,
            num_heads: 2,
            ..Config::default()
        };
        assert_eq!(Config::from_json(&sizes).unwrap(), want);
        for key in REQUIRED_KEYS {
            let mut v = sizes.clone();
            v.as_object_mut().unwrap().remove(key);
            assert_eq!(config_error(v), ("JSON".into(), format!("missing field `{key}`")));
        }
    }

    #[test]
    fn presets_have_timm_widths() {
        let b = Config::preset("base", [256, 192], 16).unwrap();
        assert_eq!((b.embed_dim, b.depth, b.num_heads, b.tokens()), (768, 12, 12, 193));
        assert!(Config::preset("giant", [224, 224], 16).is_none());
    }

    #[test]
    fn vitpose_variant_defaults_and_keys() {
        let v = serde_json::json!({"img_size": [256, 192], "patch_size": 16, "embed_dim": 64, "depth": 1,
                                   "num_heads": 2, "mlp_ratio": 4.0, "variant": "vitpose", "prefix": "backbone"});
        let cfg = Config::from_json(&v).unwrap();
        assert!(!cfg.class_token);
        assert_eq!((cfg.patch_padding(), cfg.tokens()), (2, 192));
        let keys = expected_weights(
            &cfg,
            &Weights::from_f32(vec![]).unwrap(),
            &HashMap::from([("image".to_string(), vec![1, 3, 256, 192])]),
        )
        .unwrap();
        assert!(keys
            .iter()
            .any(|(k, s)| k == "backbone.pos_embed" && s == &vec![1, 193, 64]));
        assert!(keys.iter().any(|(k, _)| k == "backbone.last_norm.weight"));
        let h = Config::vitpose_preset("huge").unwrap();
        assert_eq!((h.embed_dim, h.depth, h.num_heads, h.hidden()), (1280, 32, 16, 5120));
        let with_cls = serde_json::json!({"img_size": [256, 192], "patch_size": 16, "embed_dim": 64, "depth": 1,
                                          "num_heads": 2, "mlp_ratio": 4.0, "variant": "vitpose", "class_token": true});
        assert_eq!(config_error(with_cls), ("class_token".into(), "true".into()));
    }

    #[test]
    fn missing_and_unexpected_keys_reported_together() {
        let cfg = Config {
            img_size: [32, 32],
            patch_size: 16,
            embed_dim: 8,
            depth: 1,
            num_heads: 2,
            mlp_ratio: 2.0,
            qkv_bias: true,
            class_token: false,
            ln_eps: 1e-6,
            final_norm: true,
            variant: Variant::Timm,
            prefix: String::new(),
        };
        let w = Weights::from_f32(vec![
            ("pos_embed".into(), vec![1, 4, 8], vec![0.0; 32]),
            ("extra.weight".into(), vec![2], vec![0.0; 2]),
            ("norm.weight".into(), vec![9], vec![0.0; 9]),
        ])
        .unwrap();
        let mut inputs = HashMap::new();
        inputs.insert("image".to_string(), vec![1, 3, 32, 32]);
        match build_graph(&cfg, &w, &inputs, MemoryBudget::PORTABLE) {
            Err(ModelError::Weights(posefuse_engine::WeightError::Mismatch {
                missing,
                unexpected,
                shapes,
                ..
            })) => {
                assert!(missing.contains(&"blocks.0.attn.qkv.weight".to_string()));
                assert_eq!(unexpected, vec!["extra.weight".to_string()]);
                assert_eq!(shapes.len(), 1);
                assert_eq!(shapes[0].name, "norm.weight");
            }
            Err(e) => panic!("wrong error {e}"),
            Ok(_) => panic!("a graph was built from incomplete weights"),
        }
    }
}
