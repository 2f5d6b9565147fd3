//! PyTorch-compatible layers built from graph ops, loading `state_dict` keys through a
//! [`WeightScope`] (a [`crate::WeightReader`] and the graph, positioned at one module of the
//! checkpoint). Each layer has `load`, which takes the scope already positioned at the layer
//! (`Linear::load(w.pp("qkv"), ..)` reads `….qkv.weight`), and `forward` (adds nodes to a
//! graph, named under the last component of the layer's key, e.g. `qkv.linear`).

mod scope;

pub use scope::WeightScope;

use crate::graph::{ConvOptions, Graph, GraphError, UnaryOp, Value};

/// `nn.Linear` (keys `weight` (out, in), `bias` (out)).
#[derive(Clone, Debug)]
pub struct Linear {
    weight: Value,
    bias: Option<Value>,
    /// Last component of the key prefix (`qkv`, `fc1`, ...): the node's scope name.
    scope: String,
}

impl Linear {
    /// Loads `weight` and, if `bias`, `bias` of the module `w` is at.
    pub fn load(
        mut w: WeightScope<'_, '_>,
        in_features: usize,
        out_features: usize,
        bias: bool,
    ) -> Result<Self, GraphError> {
        let weight = w.get("weight", &[out_features, in_features])?;
        let bias = bias.then(|| w.get("bias", &[out_features])).transpose()?;
        Ok(Self {
            weight,
            bias,
            scope: w.name().to_string(),
        })
    }

    /// The weight `(out, in)`.
    pub fn weight(&self) -> Value {
        self.weight
    }

    /// The bias `(out,)`, if any.
    pub fn bias(&self) -> Option<Value> {
        self.bias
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
        g.scoped(&self.scope, |g| g.linear(x, self.weight, self.bias, act))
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
    /// Loads `weight` and `bias` of size `dim` of the module `w` is at.
    pub fn load(mut w: WeightScope<'_, '_>, dim: usize, eps: f32) -> Result<Self, GraphError> {
        Ok(Self {
            weight: w.get("weight", &[dim])?,
            bias: w.get("bias", &[dim])?,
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
    /// Loads `fc1` (dim → hidden) and `fc2` (hidden → dim) of the module `w` is at.
    pub fn load(mut w: WeightScope<'_, '_>, dim: usize, hidden: usize, act: UnaryOp) -> Result<Self, GraphError> {
        Ok(Self {
            fc1: Linear::load(w.pp("fc1"), dim, hidden, true)?,
            fc2: Linear::load(w.pp("fc2"), hidden, dim, true)?,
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
    /// Loads the keys of the module `w` is at.
    pub fn load(mut w: WeightScope<'_, '_>, cfg: MultiheadAttentionConfig) -> Result<Self, GraphError> {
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
                node: w.key("MultiheadAttention"),
                what: "embed_dim".into(),
                expected: format!("divisible by num_heads = {heads}"),
                found: e.to_string(),
            });
        }
        let (wq, wk, wv) = if kdim == e && vdim == e {
            let k = w.key("in_proj_weight");
            match w.read("in_proj_weight", &[3 * e, e]) {
                Some(data) => {
                    let n = e * e;
                    let g = w.graph();
                    (
                        g.weight(&format!("{k}[q]"), &[e, e], data[..n].to_vec())?,
                        g.weight(&format!("{k}[k]"), &[e, e], data[n..2 * n].to_vec())?,
                        g.weight(&format!("{k}[v]"), &[e, e], data[2 * n..].to_vec())?,
                    )
                }
                None => (
                    w.weight_or_placeholder("in_proj_weight", &[e, e], None)?,
                    w.weight_or_placeholder("in_proj_weight", &[e, e], None)?,
                    w.weight_or_placeholder("in_proj_weight", &[e, e], None)?,
                ),
            }
        } else {
            (
                w.get("q_proj_weight", &[e, e])?,
                w.get("k_proj_weight", &[e, kdim])?,
                w.get("v_proj_weight", &[e, vdim])?,
            )
        };
        let (bq, bk, bv) = if bias {
            let k = w.key("in_proj_bias");
            match w.read("in_proj_bias", &[3 * e]) {
                Some(b) => {
                    let g = w.graph();
                    (
                        Some(g.weight(&format!("{k}[q]"), &[e], b[..e].to_vec())?),
                        Some(g.weight(&format!("{k}[k]"), &[e], b[e..2 * e].to_vec())?),
                        Some(g.weight(&format!("{k}[v]"), &[e], b[2 * e..].to_vec())?),
                    )
                }
                None => {
                    let p = w.weight_or_placeholder("in_proj_bias", &[e], None)?;
                    (Some(p), Some(p), Some(p))
                }
            }
        } else {
            (None, None, None)
        };
        let out = Linear::load(w.pp("out_proj"), e, e, bias)?;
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
    /// Loads `qkv.{weight,bias}` and `proj.{weight,bias}` of the module `w` is at.
    pub fn load(mut w: WeightScope<'_, '_>, dim: usize, heads: usize, qkv_bias: bool) -> Result<Self, GraphError> {
        if heads == 0 || !dim.is_multiple_of(heads) {
            return Err(GraphError::Shape {
                node: w.key("Attention"),
                what: "dim".into(),
                expected: format!("divisible by num_heads = {heads}"),
                found: dim.to_string(),
            });
        }
        Ok(Self {
            heads,
            qkv: Linear::load(w.pp("qkv"), dim, 3 * dim, qkv_bias)?,
            proj: Linear::load(w.pp("proj"), dim, dim, true)?,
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

/// The `weight` of `dims` and, if `bias`, the `bias` of `out_channels` of the module `w` is at.
fn weight_and_bias(
    w: &mut WeightScope<'_, '_>,
    dims: &[usize],
    out_channels: usize,
    bias: bool,
) -> Result<(Value, Option<Value>), GraphError> {
    let weight = w.get("weight", dims)?;
    let bias = bias.then(|| w.get("bias", &[out_channels])).transpose()?;
    Ok((weight, bias))
}

impl Conv {
    /// Loads `weight` `(out, in / groups, kernel…)` (kernel of 2 or 3 axes) and, if `bias`,
    /// `bias` of the module `w` is at.
    pub fn load(
        mut w: WeightScope<'_, '_>,
        in_channels: usize,
        out_channels: usize,
        kernel: &[usize],
        options: ConvOptions,
        bias: bool,
    ) -> Result<Self, GraphError> {
        let dims = conv_weight_dims(out_channels, in_channels / options.groups.max(1), kernel);
        let (weight, bias) = weight_and_bias(&mut w, &dims, out_channels, bias)?;
        Ok(Conv {
            weight,
            bias,
            options,
            scope: w.name().to_string(),
        })
    }

    /// From existing weight values (a convolution folded at load by the model, e.g. with a
    /// batch norm in front of it); `scope` names its forward node.
    pub fn from_values(weight: Value, bias: Option<Value>, options: ConvOptions, scope: &str) -> Self {
        Conv {
            weight,
            bias,
            options,
            scope: scope.to_string(),
        }
    }

    /// A convolution (module `conv` of `w`: `conv.weight`, and `conv.bias` if `conv_bias`)
    /// followed by the batch norm `bn` of `w` (`bn.weight`, `bn.bias`, `bn.running_mean`,
    /// `bn.running_var`), folded into one convolution with bias (`conv.weight`, `conv.bias` in
    /// the graph): `b' = (b − mean)·γ/√(var + ε) + β` (`b` = 0 without a conv bias), e.g.
    /// `Conv::load_with_batch_norm(w.pp("layer1.0"), "conv1", "bn1", ..)` or
    /// `(.., "downsample.0", "downsample.1", ..)`. The forward scope is `conv`'s last component.
    #[allow(clippy::too_many_arguments)]
    pub fn load_with_batch_norm(
        mut w: WeightScope<'_, '_>,
        conv: &str,
        bn: &str,
        in_channels: usize,
        out_channels: usize,
        kernel: &[usize],
        options: ConvOptions,
        eps: f32,
        conv_bias: bool,
    ) -> Result<Self, GraphError> {
        w.graph().require_eps(&scope::join(bn, "batch_norm"), eps)?;
        let dims = conv_weight_dims(out_channels, in_channels / options.groups.max(1), kernel);
        let (weight, bias) = {
            let mut c = w.pp(conv);
            let weight = c.read("weight", &dims);
            // No conv bias reads as zeros; a missing one stays missing (None).
            let bias = if conv_bias {
                c.read("bias", &[out_channels])
            } else {
                Some(vec![0.0; out_channels])
            };
            (weight, bias)
        };
        let mut norm = w.pp(bn);
        let mut stats = ["weight", "bias", "running_mean", "running_var"]
            .map(|n| norm.read(n, &[out_channels]))
            .into_iter();
        let running_var_key = norm.key("running_var");
        drop(norm);
        w.ignore_suffix("num_batches_tracked");
        let (gamma, beta, mean, var) = (
            stats.next().flatten(),
            stats.next().flatten(),
            stats.next().flatten(),
            stats.next().flatten(),
        );
        let folded = match (weight, bias, gamma, beta, mean, var) {
            (Some(weight), Some(bias), Some(gamma), Some(beta), Some(mean), Some(var)) => {
                let per = weight.len() / out_channels;
                let mut fw = weight;
                let mut fb = vec![0f32; out_channels];
                if let Some(o) = (0..out_channels).find(|&o| var[o].is_nan() || var[o] < 0.0) {
                    return Err(GraphError::Value {
                        node: running_var_key,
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
                    fb[o] = ((bias[o] as f64 - mean[o] as f64) * scale + beta[o] as f64) as f32;
                }
                Some((fw, fb))
            }
            _ => None,
        };
        let (fw, fb) = folded.unzip();
        let mut c = w.pp(conv);
        Ok(Conv {
            weight: c.weight_or_placeholder("weight", &dims, fw)?,
            bias: Some(c.weight_or_placeholder("bias", &[out_channels], fb)?),
            options,
            scope: c.name().to_string(),
        })
    }

    /// `act(conv(x))` (ReLU fused).
    ///
    /// # Shapes
    /// See [`Graph::convolution`].
    pub fn forward(&self, g: &mut Graph, x: Value, act: UnaryOp) -> Result<Value, GraphError> {
        g.scoped(&self.scope, |g| {
            g.convolution(x, self.weight, self.bias, &self.options, act)
        })
    }

    /// A 1×1 (×1) convolution as the [`Linear`] over channel rows it is (PointNet++'s shared
    /// MLPs run on `(.., C)` rows): the weight viewed as `(out, in)`, the same bias and scope.
    ///
    /// # Errors
    /// [`GraphError::Shape`] for a kernel larger than 1 or a grouped convolution.
    pub fn pointwise(&self, g: &mut Graph) -> Result<Linear, GraphError> {
        let dims = g.shape(self.weight).to_vec();
        if self.options.groups > 1 || dims[2..].iter().any(|&k| k != 1) {
            return Err(GraphError::Shape {
                node: self.scope.clone(),
                what: "pointwise convolution weight".into(),
                expected: "(out, in, 1, 1) or (out, in, 1, 1, 1), ungrouped".into(),
                found: format!("{dims:?}, groups {}", self.options.groups),
            });
        }
        let weight = g.reshape(self.weight, &[dims[0] as isize, dims[1] as isize])?;
        Ok(Linear::from_values(weight, self.bias, &self.scope))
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
    /// Loads `weight` `(in, out / groups, kernel…)` and, if `bias`, `bias` of the module `w`
    /// is at.
    pub fn load(
        mut w: WeightScope<'_, '_>,
        in_channels: usize,
        out_channels: usize,
        kernel: &[usize],
        options: ConvOptions,
        bias: bool,
    ) -> Result<Self, GraphError> {
        let dims = conv_weight_dims(in_channels, out_channels / options.groups.max(1), kernel);
        let (weight, bias) = weight_and_bias(&mut w, &dims, out_channels, bias)?;
        Ok(ConvTranspose {
            weight,
            bias,
            options,
            scope: w.name().to_string(),
        })
    }

    /// `act(conv_transpose(x))`.
    ///
    /// # Shapes
    /// See [`Graph::conv_transpose`].
    pub fn forward(&self, g: &mut Graph, x: Value, act: UnaryOp) -> Result<Value, GraphError> {
        g.scoped(&self.scope, |g| {
            g.conv_transpose(x, self.weight, self.bias, &self.options, act)
        })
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
    /// Loads `fc1.{weight,bias}` and `fc2.{weight,bias}` of the module `w` is at.
    pub fn load(mut w: WeightScope<'_, '_>, channels: usize, hidden: usize) -> Result<Self, GraphError> {
        let fc1 = {
            let mut fc1 = w.pp("fc1");
            (fc1.get("weight", &[hidden, channels])?, fc1.get("bias", &[hidden])?)
        };
        let fc2 = {
            let mut fc2 = w.pp("fc2");
            (fc2.get("weight", &[channels, hidden])?, fc2.get("bias", &[channels])?)
        };
        Ok(SqueezeExcitation {
            fc1,
            fc2,
            scope: w.name().to_string(),
        })
    }

    /// # Shapes
    /// `(B, C, ...)` → unchanged.
    pub fn forward(&self, g: &mut Graph, x: Value) -> Result<Value, GraphError> {
        g.scoped(&self.scope, |g| {
            g.squeeze_excitation(x, self.fc1.0, self.fc1.1, self.fc2.0, self.fc2.1)
        })
    }
}
