//! PyTorch-compatible layers built from graph ops, loading `state_dict` keys through a
//! [`WeightReader`]. Each layer has `load` (reads its keys under a prefix) and `forward`
//! (adds nodes to a graph).

use crate::graph::{ConvOptions, Graph, GraphError, UnaryOp, Value};
use crate::weights::WeightReader;

fn key(prefix: &str, name: &str) -> String {
    if prefix.is_empty() {
        name.to_string()
    } else {
        format!("{prefix}.{name}")
    }
}

/// Reads `prefix.name` with the given shape into a graph weight (a placeholder if absent).
pub fn param(
    r: &mut WeightReader<'_>,
    g: &mut Graph,
    prefix: &str,
    name: &str,
    dims: &[usize],
) -> Result<Value, GraphError> {
    let k = key(prefix, name);
    let data = r.read(&k, dims);
    g.weight_or_placeholder(&k, dims, data)
}

/// `nn.Linear` (keys `weight` (out, in), `bias` (out)).
#[derive(Clone, Debug)]
pub struct Linear {
    weight: Value,
    bias: Option<Value>,
    /// Last component of the key prefix (`qkv`, `fc1`, ...): the node's scope name.
    scope: String,
}

impl Linear {
    /// Loads `prefix.weight` and, if `bias`, `prefix.bias`.
    pub fn load(
        r: &mut WeightReader<'_>,
        g: &mut Graph,
        prefix: &str,
        in_features: usize,
        out_features: usize,
        bias: bool,
    ) -> Result<Self, GraphError> {
        let weight = param(r, g, prefix, "weight", &[out_features, in_features])?;
        let bias = if bias {
            Some(param(r, g, prefix, "bias", &[out_features])?)
        } else {
            None
        };
        let scope = prefix.rsplit('.').next().unwrap_or("").to_string();
        Ok(Self { weight, bias, scope })
    }

    /// From existing weight values.
    pub fn from_values(weight: Value, bias: Option<Value>, scope: &str) -> Self {
        Self {
            weight,
            bias,
            scope: scope.to_string(),
        }
    }

    /// `x Wᵀ + b`.
    ///
    /// # Shapes
    /// `(..., in)` → `(..., out)`.
    pub fn forward(&self, g: &mut Graph, x: Value) -> Result<Value, GraphError> {
        self.forward_act(g, x, UnaryOp::None)
    }

    /// `act(x Wᵀ + b)` with the activation fused into the matmul.
    ///
    /// # Shapes
    /// `(..., in)` → `(..., out)`.
    pub fn forward_act(&self, g: &mut Graph, x: Value, act: UnaryOp) -> Result<Value, GraphError> {
        g.push_scope(&self.scope);
        let y = g.linear(x, self.weight, self.bias, act);
        g.pop_scope();
        y
    }
}

/// `nn.LayerNorm` over the last dimension (keys `weight`, `bias`).
#[derive(Clone, Debug)]
pub struct LayerNorm {
    weight: Value,
    bias: Value,
    eps: f32,
}

impl LayerNorm {
    /// Loads `prefix.weight` and `prefix.bias` of size `dim`.
    pub fn load(
        r: &mut WeightReader<'_>,
        g: &mut Graph,
        prefix: &str,
        dim: usize,
        eps: f32,
    ) -> Result<Self, GraphError> {
        Ok(Self {
            weight: param(r, g, prefix, "weight", &[dim])?,
            bias: param(r, g, prefix, "bias", &[dim])?,
            eps,
        })
    }

    /// Normalises the last dimension.
    ///
    /// # Shapes
    /// `(..., dim)` → `(..., dim)`.
    pub fn forward(&self, g: &mut Graph, x: Value) -> Result<Value, GraphError> {
        g.layer_norm(x, Some(self.weight), Some(self.bias), self.eps)
    }
}

/// timm `Mlp`: `fc1` → activation → `fc2`.
#[derive(Clone, Debug)]
pub struct Mlp {
    fc1: Linear,
    fc2: Linear,
    act: UnaryOp,
}

impl Mlp {
    /// Loads `prefix.fc1` (dim → hidden) and `prefix.fc2` (hidden → dim).
    pub fn load(
        r: &mut WeightReader<'_>,
        g: &mut Graph,
        prefix: &str,
        dim: usize,
        hidden: usize,
        act: UnaryOp,
    ) -> Result<Self, GraphError> {
        Ok(Self {
            fc1: Linear::load(r, g, &key(prefix, "fc1"), dim, hidden, true)?,
            fc2: Linear::load(r, g, &key(prefix, "fc2"), hidden, dim, true)?,
            act,
        })
    }

    /// # Shapes
    /// `(..., dim)` → `(..., dim)`.
    pub fn forward(&self, g: &mut Graph, x: Value) -> Result<Value, GraphError> {
        let h = self.fc1.forward_act(g, x, self.act)?;
        self.fc2.forward(g, h)
    }
}

/// `(B, N, H·d)` → `(B, H, N, d)`.
pub fn split_heads(g: &mut Graph, x: Value, heads: usize) -> Result<Value, GraphError> {
    let s = g.shape(x).to_vec();
    let (b, n, e) = (s[0] as isize, s[1] as isize, s[2]);
    let x = g.reshape(x, &[b, n, heads as isize, (e / heads.max(1)) as isize])?;
    g.permute(x, &[0, 2, 1, 3])
}

/// `(B, H, N, d)` → `(B, N, H·d)`.
pub fn merge_heads(g: &mut Graph, x: Value) -> Result<Value, GraphError> {
    let s = g.shape(x).to_vec();
    let x = g.permute(x, &[0, 2, 1, 3])?;
    g.reshape(x, &[s[0] as isize, s[2] as isize, (s[1] * s[3]) as isize])
}

/// Constructor arguments of `nn.MultiheadAttention`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MultiheadAttentionConfig {
    /// `embed_dim` (E).
    pub embed_dim: usize,
    /// `num_heads`.
    pub num_heads: usize,
    /// `kdim` (E unless given).
    pub kdim: usize,
    /// `vdim` (E unless given).
    pub vdim: usize,
    /// `bias` (PyTorch default true).
    pub bias: bool,
}

impl MultiheadAttentionConfig {
    /// Self-attention defaults: `kdim = vdim = embed_dim`, biased.
    pub fn new(embed_dim: usize, num_heads: usize) -> Self {
        Self {
            embed_dim,
            num_heads,
            kdim: embed_dim,
            vdim: embed_dim,
            bias: true,
        }
    }
}

/// `nn.MultiheadAttention(embed_dim, num_heads, kdim, vdim, batch_first=True)`.
///
/// Keys: `in_proj_weight` (3E, E) when `kdim = vdim = E`, otherwise `q_proj_weight` (E, E),
/// `k_proj_weight` (E, kdim), `v_proj_weight` (E, vdim); `in_proj_bias` (3E) if biased;
/// `out_proj.weight` (E, E), `out_proj.bias` (E).
#[derive(Clone, Debug)]
pub struct MultiheadAttention {
    heads: usize,
    q: Linear,
    k: Linear,
    v: Linear,
    out: Linear,
}

impl MultiheadAttention {
    /// Loads the keys under `prefix`.
    pub fn load(
        r: &mut WeightReader<'_>,
        g: &mut Graph,
        prefix: &str,
        cfg: MultiheadAttentionConfig,
    ) -> Result<Self, GraphError> {
        let MultiheadAttentionConfig {
            embed_dim,
            num_heads: heads,
            kdim,
            vdim,
            bias,
        } = cfg;
        let e = embed_dim;
        if heads == 0 || !e.is_multiple_of(heads) {
            return Err(GraphError::Shape {
                node: key(prefix, "MultiheadAttention"),
                what: "embed_dim".into(),
                expected: format!("divisible by num_heads = {heads}"),
                found: e.to_string(),
            });
        }
        let (wq, wk, wv) = if kdim == e && vdim == e {
            let k = key(prefix, "in_proj_weight");
            match r.read(&k, &[3 * e, e]) {
                Some(w) => {
                    let n = e * e;
                    (
                        g.weight(&format!("{k}[q]"), &[e, e], w[..n].to_vec())?,
                        g.weight(&format!("{k}[k]"), &[e, e], w[n..2 * n].to_vec())?,
                        g.weight(&format!("{k}[v]"), &[e, e], w[2 * n..].to_vec())?,
                    )
                }
                None => (
                    g.weight_or_placeholder(&k, &[e, e], None)?,
                    g.weight_or_placeholder(&k, &[e, e], None)?,
                    g.weight_or_placeholder(&k, &[e, e], None)?,
                ),
            }
        } else {
            (
                param(r, g, prefix, "q_proj_weight", &[e, e])?,
                param(r, g, prefix, "k_proj_weight", &[e, kdim])?,
                param(r, g, prefix, "v_proj_weight", &[e, vdim])?,
            )
        };
        let (bq, bk, bv) = if bias {
            let k = key(prefix, "in_proj_bias");
            match r.read(&k, &[3 * e]) {
                Some(b) => (
                    Some(g.weight(&format!("{k}[q]"), &[e], b[..e].to_vec())?),
                    Some(g.weight(&format!("{k}[k]"), &[e], b[e..2 * e].to_vec())?),
                    Some(g.weight(&format!("{k}[v]"), &[e], b[2 * e..].to_vec())?),
                ),
                None => {
                    let p = g.weight_or_placeholder(&k, &[e], None)?;
                    (Some(p), Some(p), Some(p))
                }
            }
        } else {
            (None, None, None)
        };
        let out = Linear::load(r, g, &key(prefix, "out_proj"), e, e, bias)?;
        Ok(Self {
            heads,
            q: Linear::from_values(wq, bq, "q_proj"),
            k: Linear::from_values(wk, bk, "k_proj"),
            v: Linear::from_values(wv, bv, "v_proj"),
            out,
        })
    }

    /// `attn(query, key, value, attn_mask)[0]` with `batch_first=True`; `mask` is additive
    /// and broadcasts to `(B, H, Nq, Nk)` (a `(Nq, Nk)` float mask as in PyTorch).
    ///
    /// # Shapes
    /// `query (B, Nq, E)`, `key (B, Nk, kdim)`, `value (B, Nk, vdim)` → `(B, Nq, E)`.
    pub fn forward(
        &self,
        g: &mut Graph,
        query: Value,
        key_in: Value,
        value: Value,
        mask: Option<Value>,
    ) -> Result<Value, GraphError> {
        let q = self.q.forward(g, query)?;
        let k = self.k.forward(g, key_in)?;
        let v = self.v.forward(g, value)?;
        let (q, k, v) = (
            split_heads(g, q, self.heads)?,
            split_heads(g, k, self.heads)?,
            split_heads(g, v, self.heads)?,
        );
        let o = g.scaled_dot_product_attention(q, k, v, mask, None)?;
        let o = merge_heads(g, o)?;
        self.out.forward(g, o)
    }
}

/// timm `Attention`: fused `qkv` projection (3·dim), `proj` output projection.
#[derive(Clone, Debug)]
pub struct FusedQkvAttention {
    heads: usize,
    qkv: Linear,
    proj: Linear,
}

impl FusedQkvAttention {
    /// Loads `prefix.qkv.{weight,bias}` and `prefix.proj.{weight,bias}`.
    pub fn load(
        r: &mut WeightReader<'_>,
        g: &mut Graph,
        prefix: &str,
        dim: usize,
        heads: usize,
        qkv_bias: bool,
    ) -> Result<Self, GraphError> {
        if heads == 0 || !dim.is_multiple_of(heads) {
            return Err(GraphError::Shape {
                node: key(prefix, "Attention"),
                what: "dim".into(),
                expected: format!("divisible by num_heads = {heads}"),
                found: dim.to_string(),
            });
        }
        Ok(Self {
            heads,
            qkv: Linear::load(r, g, &key(prefix, "qkv"), dim, 3 * dim, qkv_bias)?,
            proj: Linear::load(r, g, &key(prefix, "proj"), dim, dim, true)?,
        })
    }

    /// Self-attention exactly as timm: `qkv(x).reshape(B, N, 3, H, d).permute(2, 0, 3, 1, 4)`.
    ///
    /// # Shapes
    /// `(B, N, dim)` → `(B, N, dim)`.
    pub fn forward(&self, g: &mut Graph, x: Value) -> Result<Value, GraphError> {
        let s = g.shape(x).to_vec();
        let (b, n, c) = (s[0], s[1], s[2]);
        let hd = c / self.heads;
        let qkv = self.qkv.forward(g, x)?;
        let qkv = g.reshape(qkv, &[b as isize, n as isize, 3, self.heads as isize, hd as isize])?;
        let qkv = g.permute(qkv, &[2, 0, 3, 1, 4])?;
        let q = g.narrow(qkv, 0, 0, 1)?;
        let k = g.narrow(qkv, 0, 1, 1)?;
        let v = g.narrow(qkv, 0, 2, 1)?;
        let dims = [b as isize, self.heads as isize, n as isize, hd as isize];
        let (q, k, v) = (g.reshape(q, &dims)?, g.reshape(k, &dims)?, g.reshape(v, &dims)?);
        let o = g.scaled_dot_product_attention(q, k, v, None, None)?;
        let o = merge_heads(g, o)?;
        self.proj.forward(g, o)
    }
}

/// `nn.Conv2d` / `nn.Conv3d` (keys `weight` (O, C/groups, k…), `bias` (O)), optionally with
/// the `nn.BatchNorm` that follows it folded in at load (eval statistics):
/// `W' = W·γ/√(var + ε)`, `b' = (b − mean)·γ/√(var + ε) + β`.
#[derive(Clone, Debug)]
pub struct Conv {
    weight: Value,
    bias: Option<Value>,
    options: ConvOptions,
    scope: String,
}

fn conv_weight_dims(out_ch: usize, in_per_group: usize, kernel: &[usize]) -> Vec<usize> {
    let mut dims = vec![out_ch, in_per_group];
    dims.extend_from_slice(kernel);
    dims
}

fn weight_and_bias(
    r: &mut WeightReader<'_>,
    g: &mut Graph,
    prefix: &str,
    dims: &[usize],
    out_channels: usize,
    bias: bool,
) -> Result<(Value, Option<Value>), GraphError> {
    let weight = param(r, g, prefix, "weight", dims)?;
    let bias = bias.then(|| param(r, g, prefix, "bias", &[out_channels])).transpose()?;
    Ok((weight, bias))
}

fn scope_of(prefix: &str) -> String {
    prefix.rsplit('.').next().unwrap_or("").to_string()
}

impl Conv {
    /// Loads `prefix.weight` `(out, in / groups, kernel…)` (kernel of 2 or 3 axes) and, if
    /// `bias`, `prefix.bias`.
    #[allow(clippy::too_many_arguments)]
    pub fn load(
        r: &mut WeightReader<'_>,
        g: &mut Graph,
        prefix: &str,
        in_channels: usize,
        out_channels: usize,
        kernel: &[usize],
        options: ConvOptions,
        bias: bool,
    ) -> Result<Self, GraphError> {
        let dims = conv_weight_dims(out_channels, in_channels / options.groups.max(1), kernel);
        let (weight, bias) = weight_and_bias(r, g, prefix, &dims, out_channels, bias)?;
        Ok(Conv {
            weight,
            bias,
            options,
            scope: scope_of(prefix),
        })
    }

    /// A convolution without bias followed by `bn_prefix`'s batch norm (`weight`, `bias`,
    /// `running_mean`, `running_var`), folded into one convolution with bias.
    #[allow(clippy::too_many_arguments)]
    pub fn load_with_batch_norm(
        r: &mut WeightReader<'_>,
        g: &mut Graph,
        prefix: &str,
        bn_prefix: &str,
        in_channels: usize,
        out_channels: usize,
        kernel: &[usize],
        options: ConvOptions,
        eps: f32,
    ) -> Result<Self, GraphError> {
        g.require_eps(&key(bn_prefix, "batch_norm"), eps)?;
        let dims = conv_weight_dims(out_channels, in_channels / options.groups.max(1), kernel);
        let w = r.read(&key(prefix, "weight"), &dims);
        let mut bn = ["weight", "bias", "running_mean", "running_var"]
            .map(|n| r.read(&key(bn_prefix, n), &[out_channels]))
            .into_iter();
        r.ignore_suffix("num_batches_tracked");
        let (gamma, beta, mean, var) = (
            bn.next().flatten(),
            bn.next().flatten(),
            bn.next().flatten(),
            bn.next().flatten(),
        );
        let folded = match (w, gamma, beta, mean, var) {
            (Some(w), Some(gamma), Some(beta), Some(mean), Some(var)) => {
                let per = w.len() / out_channels;
                let mut fw = w;
                let mut fb = vec![0f32; out_channels];
                if let Some(o) = (0..out_channels).find(|&o| var[o].is_nan() || var[o] < 0.0) {
                    return Err(GraphError::Value {
                        node: key(bn_prefix, "running_var"),
                        what: format!("channel {o}"),
                        expected: "a variance ≥ 0".into(),
                        found: var[o].to_string(),
                    });
                }
                for o in 0..out_channels {
                    let scale = gamma[o] as f64 / (var[o] as f64 + eps as f64).sqrt();
                    for v in &mut fw[o * per..(o + 1) * per] {
                        *v = (*v as f64 * scale) as f32;
                    }
                    fb[o] = (beta[o] as f64 - mean[o] as f64 * scale) as f32;
                }
                Some((fw, fb))
            }
            _ => None,
        };
        let (fw, fb) = folded.unzip();
        Ok(Conv {
            weight: g.weight_or_placeholder(&key(prefix, "weight"), &dims, fw)?,
            bias: Some(g.weight_or_placeholder(&key(prefix, "bias"), &[out_channels], fb)?),
            options,
            scope: scope_of(prefix),
        })
    }

    /// `act(conv(x))` (ReLU fused).
    ///
    /// # Shapes
    /// See [`Graph::convolution`].
    pub fn forward(&self, g: &mut Graph, x: Value, act: UnaryOp) -> Result<Value, GraphError> {
        g.push_scope(&self.scope);
        let y = g.convolution(x, self.weight, self.bias, &self.options, act);
        g.pop_scope();
        y
    }
}

/// `nn.ConvTranspose2d` / `nn.ConvTranspose3d` (keys `weight` (C, O/groups, k…), `bias` (O)).
#[derive(Clone, Debug)]
pub struct ConvTranspose {
    weight: Value,
    bias: Option<Value>,
    options: ConvOptions,
    scope: String,
}

impl ConvTranspose {
    /// Loads `prefix.weight` `(in, out / groups, kernel…)` and, if `bias`, `prefix.bias`.
    #[allow(clippy::too_many_arguments)]
    pub fn load(
        r: &mut WeightReader<'_>,
        g: &mut Graph,
        prefix: &str,
        in_channels: usize,
        out_channels: usize,
        kernel: &[usize],
        options: ConvOptions,
        bias: bool,
    ) -> Result<Self, GraphError> {
        let dims = conv_weight_dims(in_channels, out_channels / options.groups.max(1), kernel);
        let (weight, bias) = weight_and_bias(r, g, prefix, &dims, out_channels, bias)?;
        Ok(ConvTranspose {
            weight,
            bias,
            options,
            scope: scope_of(prefix),
        })
    }

    /// `act(conv_transpose(x))`.
    ///
    /// # Shapes
    /// See [`Graph::conv_transpose`].
    pub fn forward(&self, g: &mut Graph, x: Value, act: UnaryOp) -> Result<Value, GraphError> {
        g.push_scope(&self.scope);
        let y = g.conv_transpose(x, self.weight, self.bias, &self.options, act);
        g.pop_scope();
        y
    }
}

/// Squeeze-and-excitation with two `nn.Linear` layers (`fc1` (R, C), `fc2` (C, R)):
/// `x · sigmoid(fc2(relu(fc1(mean(x)))))`.
#[derive(Clone, Debug)]
pub struct SqueezeExcitation {
    fc1: (Value, Value),
    fc2: (Value, Value),
    scope: String,
}

impl SqueezeExcitation {
    /// Loads `prefix.fc1.{weight,bias}` and `prefix.fc2.{weight,bias}`.
    pub fn load(
        r: &mut WeightReader<'_>,
        g: &mut Graph,
        prefix: &str,
        channels: usize,
        hidden: usize,
    ) -> Result<Self, GraphError> {
        let fc1 = key(prefix, "fc1");
        let fc2 = key(prefix, "fc2");
        Ok(SqueezeExcitation {
            fc1: (
                param(r, g, &fc1, "weight", &[hidden, channels])?,
                param(r, g, &fc1, "bias", &[hidden])?,
            ),
            fc2: (
                param(r, g, &fc2, "weight", &[channels, hidden])?,
                param(r, g, &fc2, "bias", &[channels])?,
            ),
            scope: scope_of(prefix),
        })
    }

    /// # Shapes
    /// `(B, C, ...)` → unchanged.
    pub fn forward(&self, g: &mut Graph, x: Value) -> Result<Value, GraphError> {
        g.push_scope(&self.scope);
        let y = g.squeeze_excitation(x, self.fc1.0, self.fc1.1, self.fc2.0, self.fc2.1);
        g.pop_scope();
        y
    }
}
