//! The graph builder: models describe computation as op nodes over tensor values; shapes are
//! inferred and checked as each node is added.
//!
//! Values are contiguous row-major tensors. `reshape` and leading-dimension `narrow` are views
//! (no kernel); every other op is one or more WGSL dispatches, planned by
//! [`crate::executor::CompiledGraph`].

use std::collections::HashMap;
use std::sync::Arc;

use crate::tensor::{DType, Shape, TensorError};

mod convolution;
mod geometry;
mod rgbd;
pub(crate) use convolution::ConvGeometry;
pub use convolution::ConvOptions;
pub(crate) use geometry::RotationKind;
pub use geometry::{gaussian_radius, gaussian_taps, invert_affine, Rot6dLayout, FPS_RESIDENT_POINTS};
pub(crate) use rgbd::{RgbdSpec, RgbdStage};
pub use rgbd::{VoxelGrid, ROOT_SEARCH_MAX_RADIUS};

/// Errors raised while building a graph: each names the node and the shapes involved.
#[derive(Debug, thiserror::Error)]
pub enum GraphError {
    /// Operand shapes are incompatible.
    #[error("node {node}: {what}: expected {expected}, found {found}")]
    Shape {
        /// The node (scope path and op).
        node: String,
        /// What was checked.
        what: String,
        /// What the op needs (a shape or a rule).
        expected: String,
        /// What it got.
        found: String,
    },
    /// A parameter value is out of its domain (a non-positive epsilon, a non-finite scale).
    #[error("node {node}: {what}: expected {expected}, found {found}")]
    Value {
        /// The node (scope path and op).
        node: String,
        /// The parameter.
        what: String,
        /// Its domain.
        expected: String,
        /// What it got.
        found: String,
    },
    /// An operand has the wrong element type.
    #[error("node {node}: operand {operand} must be {expected:?}, found {found:?}")]
    DType {
        /// The node.
        node: String,
        /// Which operand.
        operand: String,
        /// Needed type.
        expected: DType,
        /// Given type.
        found: DType,
    },
    /// A dimension argument is out of range.
    #[error("node {node}: dimension {dim} is out of range for rank {rank}")]
    Dim {
        /// The node.
        node: String,
        /// The dimension given.
        dim: isize,
        /// The operand's rank.
        rank: usize,
    },
    /// A name used twice (two inputs, two outputs).
    #[error("{kind} name {name:?} is used twice")]
    DuplicateName {
        /// "input" or "output".
        kind: &'static str,
        /// The name.
        name: String,
    },
    /// Bad data for a weight or constant.
    #[error("node {node}: {source}")]
    Tensor {
        /// The node.
        node: String,
        /// The tensor error.
        #[source]
        source: TensorError,
    },
    /// A value from another graph.
    #[error("value #{0} does not belong to this graph")]
    ForeignValue(usize),
}

/// Handle to a tensor value in a [`Graph`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Value(pub(crate) usize);

/// Activation functions, applied elementwise or fused into a matmul epilogue.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Activation {
    /// Identity.
    None,
    /// `max(x, 0)`.
    Relu,
    /// Exact GELU, `0.5 x (1 + erf(x / √2))` (PyTorch `approximate='none'`).
    Gelu,
    /// Tanh GELU (PyTorch `approximate='tanh'`).
    GeluTanh,
    /// `x · sigmoid(x)`.
    Silu,
    /// `x` if `x ≥ 0`, else `slope · x`.
    LeakyRelu(f32),
    /// `1 / (1 + e^-x)`.
    Sigmoid,
    /// Hyperbolic tangent.
    Tanh,
    /// `e^x`.
    Exp,
    /// `-x`.
    Neg,
    /// `√x`.
    Sqrt,
    /// `1 / √x`.
    Rsqrt,
    /// `|x|`.
    Abs,
    /// `c · x`.
    Scale(f32),
    /// `x + c`.
    AddScalar(f32),
}

impl Activation {
    /// (code in elementwise_activation.wgsl, parameter).
    pub(crate) fn code(self) -> (u32, f32) {
        match self {
            Activation::None => (0, 0.0),
            Activation::Relu => (1, 0.0),
            Activation::Gelu => (2, 0.0),
            Activation::GeluTanh => (3, 0.0),
            Activation::Silu => (4, 0.0),
            Activation::LeakyRelu(s) => (5, s),
            Activation::Sigmoid => (6, 0.0),
            Activation::Tanh => (7, 0.0),
            Activation::Exp => (8, 0.0),
            Activation::Neg => (9, 0.0),
            Activation::Sqrt => (10, 0.0),
            Activation::Rsqrt => (11, 0.0),
            Activation::Abs => (12, 0.0),
            Activation::Scale(c) => (13, c),
            Activation::AddScalar(c) => (14, c),
        }
    }
}

/// Elementwise binary operations (NumPy broadcasting).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BinaryOp {
    /// `a + b`.
    Add,
    /// `a - b`.
    Sub,
    /// `a * b`.
    Mul,
    /// `a / b`.
    Div,
    /// `max(a, b)`.
    Maximum,
    /// `min(a, b)`.
    Minimum,
    /// `a ^ b`.
    Pow,
}

/// Reductions along one dimension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReduceOp {
    /// Sum.
    Sum,
    /// Arithmetic mean.
    Mean,
    /// Maximum (NaN propagates).
    Max,
    /// Minimum (NaN propagates).
    Min,
}

/// One operand of a matmul as the kernel reads it: element offset, row stride and two
/// batch strides (0 broadcasts).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct MatOperand {
    pub value: Value,
    pub offset: usize,
    pub ld: usize,
    pub stride0: usize,
    pub stride1: usize,
}

#[derive(Clone, Debug)]
pub(crate) struct CopyPiece {
    /// Index into the node's inputs.
    pub input: usize,
    pub shape: Vec<usize>,
    pub src_offset: usize,
    pub src_strides: Vec<usize>,
    pub dst_offset: usize,
    pub dst_strides: Vec<usize>,
}

#[derive(Clone, Debug)]
pub(crate) enum Op {
    Unary {
        act: Activation,
    },
    Binary {
        op: BinaryOp,
        shape: Vec<usize>,
        a_strides: Vec<usize>,
        b_strides: Vec<usize>,
        contiguous: bool,
    },
    Matmul {
        m: usize,
        n: usize,
        k: usize,
        batch0: usize,
        batch1: usize,
        a: MatOperand,
        b: MatOperand,
        c_ld: usize,
        c_stride0: usize,
        c_stride1: usize,
        trans_b: bool,
        alpha: f32,
        act: Activation,
        bias: Option<Value>,
    },
    Softmax {
        rows: usize,
        len: usize,
        scale: f32,
        mask: Option<MaskLayout>,
    },
    LayerNorm {
        rows: usize,
        len: usize,
        eps: f32,
        affine: Option<(Value, Value)>,
    },
    Copy {
        pieces: Vec<CopyPiece>,
    },
    Gather {
        outer: usize,
        src_len: usize,
        index_count: usize,
        inner: usize,
    },
    Reduce {
        op: ReduceOp,
        outer: usize,
        len: usize,
        inner: usize,
    },
    Argmax {
        outer: usize,
        len: usize,
        inner: usize,
    },
    Im2col {
        channels: usize,
        height: usize,
        width: usize,
        kernel: [usize; 2],
        stride: [usize; 2],
        padding: [usize; 2],
        out_hw: [usize; 2],
    },
    FlashAttention {
        rows: usize,
        nq: usize,
        nk: usize,
        head_dim: usize,
        value_dim: usize,
        scale: f32,
        mask: Option<MaskLayout>,
    },
    /// Uninitialised memory a later node of the same op uses as a work area.
    Scratch,
    FarthestPointSample {
        batch: usize,
        n: usize,
        npoint: usize,
        resident: bool,
    },
    BallQuery {
        n: usize,
        npoint: usize,
        nsample: usize,
        radius_squared: f32,
    },
    GroupPoints {
        n: usize,
        npoint: usize,
        nsample: usize,
        feature_channels: usize,
        xyz_first: bool,
    },
    GroupProjected {
        n: usize,
        npoint: usize,
        nsample: usize,
        channels: usize,
        relu: bool,
    },
    GatherRows {
        n: usize,
        rows: usize,
        channels: usize,
    },
    Rotation {
        kind: RotationKind,
        count: usize,
    },
    RigidTransform {
        batch: usize,
        joints: usize,
        /// 0: (J, B, 12) skinning-transform rows; 1: posed joints (B, J, 3).
        mode: u32,
    },
    WarpAffine {
        height: usize,
        width: usize,
        channels: usize,
        out_h: usize,
        out_w: usize,
        x_shift: usize,
    },
    Convolution {
        geometry: ConvGeometry,
        transpose: bool,
        relu: bool,
    },
    Pool {
        geometry: ConvGeometry,
        average: bool,
    },
    UpsampleBilinear {
        planes: usize,
        in_size: [usize; 2],
        out_size: [usize; 2],
        align_corners: bool,
    },
    Rgbd {
        spec: RgbdSpec,
    },
    ChannelMean {
        planes: usize,
        plane_len: usize,
    },
    ExciteScale {
        batch: usize,
        channels: usize,
        hidden: usize,
        plane_len: usize,
    },
    BlurAxis {
        height: usize,
        width: usize,
        channels: usize,
        radius: usize,
        /// 0: along rows (H), 1: along columns (W).
        axis: u32,
    },
    BlendShapeInput {
        batch: usize,
        betas: usize,
        joints: usize,
        width: usize,
    },
    ApplyBlendedTransforms {
        batch: usize,
        vertices: usize,
        translation: bool,
    },
}

impl Op {
    pub(crate) fn kind(&self) -> &'static str {
        match self {
            Op::Unary { .. } => "unary",
            Op::Binary { .. } => "binary",
            Op::Matmul { .. } => "matmul",
            Op::Softmax { .. } => "softmax",
            Op::LayerNorm { .. } => "layer_norm",
            Op::Copy { .. } => "copy",
            Op::Gather { .. } => "index_select",
            Op::Reduce { .. } => "reduce",
            Op::Argmax { .. } => "argmax",
            Op::Im2col { .. } => "im2col",
            Op::FlashAttention { .. } => "attention",
            Op::Scratch => "scratch",
            Op::FarthestPointSample { .. } => "farthest_point_sample",
            Op::BallQuery { .. } => "ball_query",
            Op::GroupPoints { .. } => "group_points",
            Op::GatherRows { .. } => "gather_rows",
            Op::GroupProjected { .. } => "group_projected",
            Op::Rotation { .. } => "rotation",
            Op::RigidTransform { .. } => "rigid_transform",
            Op::ApplyBlendedTransforms { .. } => "skin_vertices",
            Op::BlendShapeInput { .. } => "blend_shape_input",
            Op::WarpAffine { .. } => "warp_affine",
            Op::BlurAxis { .. } => "gaussian_blur",
            Op::Convolution { transpose: false, .. } => "convolution",
            Op::Convolution { transpose: true, .. } => "conv_transpose",
            Op::Pool { average: false, .. } => "max_pool",
            Op::Pool { average: true, .. } => "avg_pool",
            Op::ChannelMean { .. } => "channel_mean",
            Op::Rgbd { spec } => match spec.stage {
                RgbdStage::RootDepth => "root_depth",
                RgbdStage::Voxelize => "voxelize",
                RgbdStage::Decode => "decode_keypoints",
            },
            Op::UpsampleBilinear { .. } => "upsample_bilinear",
            Op::ExciteScale { .. } => "squeeze_excitation",
        }
    }
}

#[derive(Clone, Copy, Debug)]
pub(crate) struct MaskLayout {
    pub value: Value,
    pub dim1: usize,
    pub dim2: usize,
    pub strides: [usize; 3],
    pub col_stride: usize,
}

#[derive(Clone, Debug)]
pub(crate) struct Node {
    pub name: String,
    pub op: Op,
    /// Every value the node reads (bound read-only).
    pub inputs: Vec<Value>,
    pub output: Value,
}

#[derive(Clone, Debug)]
pub(crate) enum ValueKind {
    Input(String),
    Weight(Arc<Vec<u32>>),
    /// A weight whose key was missing or mis-shaped; compiling a graph holding one fails.
    MissingWeight(String),
    Node(usize),
    /// Shares the storage of `base` (never itself a view) starting `offset` elements in.
    View {
        base: Value,
        offset: usize,
    },
}

#[derive(Clone, Debug)]
pub(crate) struct ValueInfo {
    pub shape: Shape,
    pub dtype: DType,
    pub kind: ValueKind,
    pub name: String,
}

/// A computation graph under construction.
///
/// Ops are methods returning a new [`Value`]; each checks its operands and fails with a
/// [`GraphError`] naming the node (current scope plus op) and the shapes.
#[derive(Clone, Debug, Default)]
pub struct Graph {
    pub(crate) values: Vec<ValueInfo>,
    pub(crate) nodes: Vec<Node>,
    pub(crate) outputs: Vec<(String, Value)>,
    scope: Vec<String>,
    input_names: HashMap<String, Value>,
    attention_kernel: AttentionKernel,
}

/// Which implementation [`Graph::scaled_dot_product_attention`] uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum AttentionKernel {
    /// Two-pass while the score blocks of all heads take at most
    /// [`FLASH_ATTENTION_THRESHOLD_BYTES`], the fused online-softmax kernel beyond, and for
    /// at most [`FLASH_ATTENTION_MAX_KEYS_SHORT`] keys.
    #[default]
    Auto,
    /// Scores matmul, masked softmax, value matmul: fastest for short sequences (it uses the
    /// tuned matmul), materialises one (Nq × Nk) score block per head.
    TwoPass,
    /// Fused online-softmax kernel: no score matrix in memory at all.
    Flash,
}

/// Score bytes (B·H·Nq·Nk·4) above which [`AttentionKernel::Auto`] switches to the fused kernel.
pub const FLASH_ATTENTION_THRESHOLD_BYTES: usize = 32 << 20;

/// Up to this many keys [`AttentionKernel::Auto`] also uses the fused kernel: one dispatch
/// beats three when there is almost nothing to reduce (cross-attention to one LiDAR token:
/// 1.2 ms against 1.8 ms on lavapipe for 8 heads × 192 queries).
pub const FLASH_ATTENTION_MAX_KEYS_SHORT: usize = 2;

/// Largest head dimension the fused attention kernel holds in registers.
pub const FLASH_ATTENTION_MAX_HEAD_DIM: usize = 256;

fn dims_string(d: &[usize]) -> String {
    format!("{d:?}")
}

/// Broadcasts two shapes NumPy-style; returns the output shape and both operands' strides
/// over it (0 where broadcast).
fn broadcast(a: &[usize], b: &[usize]) -> Option<(Vec<usize>, Vec<usize>, Vec<usize>)> {
    let rank = a.len().max(b.len());
    let pad = |s: &[usize]| {
        let mut v = vec![1; rank - s.len()];
        v.extend_from_slice(s);
        v
    };
    let (pa, pb) = (pad(a), pad(b));
    let mut out = Vec::with_capacity(rank);
    for i in 0..rank {
        if pa[i] == pb[i] || pb[i] == 1 {
            out.push(pa[i]);
        } else if pa[i] == 1 {
            out.push(pb[i]);
        } else {
            return None;
        }
    }
    let strides = |p: &[usize]| {
        let full = Shape::from_vec_unchecked(p.to_vec()).strides();
        (0..rank)
            .map(|i| if p[i] == 1 && out[i] != 1 { 0 } else { full[i] })
            .collect::<Vec<_>>()
    };
    let (sa, sb) = (strides(&pa), strides(&pb));
    Some((out, sa, sb))
}

impl Graph {
    /// An empty graph.
    pub fn new() -> Self {
        Self::default()
    }

    /// Chooses the attention implementation for nodes added from now on.
    pub fn set_attention_kernel(&mut self, kernel: AttentionKernel) {
        self.attention_kernel = kernel;
    }

    /// Enters a naming scope (e.g. `blocks.3.attn`): node names in errors and profiles are
    /// prefixed with the scope path. Pair with [`Graph::pop_scope`].
    pub fn push_scope(&mut self, name: &str) {
        self.scope.push(name.to_string());
    }

    /// Leaves the innermost scope.
    pub fn pop_scope(&mut self) {
        self.scope.pop();
    }

    fn node_name(&self, op: &str) -> String {
        if self.scope.is_empty() {
            op.to_string()
        } else {
            format!("{}.{}", self.scope.join("."), op)
        }
    }

    /// Shape of a value.
    pub fn shape(&self, v: Value) -> &[usize] {
        self.values[v.0].shape.dims()
    }

    /// Element type of a value.
    pub fn dtype(&self, v: Value) -> DType {
        self.values[v.0].dtype
    }

    /// Number of op nodes so far.
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    fn check(&self, v: Value) -> Result<&ValueInfo, GraphError> {
        self.values.get(v.0).ok_or(GraphError::ForeignValue(v.0))
    }

    fn shape_err(&self, op: &str, what: &str, expected: impl Into<String>, found: impl Into<String>) -> GraphError {
        GraphError::Shape {
            node: self.node_name(op),
            what: what.to_string(),
            expected: expected.into(),
            found: found.into(),
        }
    }

    /// Refuses an epsilon that is not a positive finite number (a negative one takes a square
    /// root of a negative variance).
    pub(crate) fn require_eps(&self, op: &str, eps: f32) -> Result<(), GraphError> {
        if eps.is_finite() && eps > 0.0 {
            return Ok(());
        }
        Err(GraphError::Value {
            node: self.node_name(op),
            what: "eps".into(),
            expected: "a positive finite number".into(),
            found: eps.to_string(),
        })
    }

    fn new_shape(&self, op: &str, dims: Vec<usize>) -> Result<Shape, GraphError> {
        Shape::new(&dims, op).map_err(|source| GraphError::Tensor {
            node: self.node_name(op),
            source,
        })
    }

    fn push_value(&mut self, shape: Shape, dtype: DType, kind: ValueKind, name: String) -> Value {
        self.values.push(ValueInfo {
            shape,
            dtype,
            kind,
            name,
        });
        Value(self.values.len() - 1)
    }

    fn push_node(
        &mut self,
        op_name: &str,
        op: Op,
        inputs: Vec<Value>,
        shape: Vec<usize>,
        dtype: DType,
    ) -> Result<Value, GraphError> {
        let shape = self.new_shape(op_name, shape)?;
        let name = self.node_name(op_name);
        let id = self.nodes.len();
        let output = self.push_value(shape, dtype, ValueKind::Node(id), name.clone());
        self.nodes.push(Node {
            name,
            op,
            inputs,
            output,
        });
        Ok(output)
    }

    fn require_f32(&self, op: &str, operand: &str, v: Value) -> Result<(), GraphError> {
        let found = self.check(v)?.dtype;
        if found != DType::F32 {
            return Err(GraphError::DType {
                node: self.node_name(op),
                operand: operand.into(),
                expected: DType::F32,
                found,
            });
        }
        Ok(())
    }

    fn resolve_dim(&self, op: &str, dim: isize, rank: usize) -> Result<usize, GraphError> {
        let d = if dim < 0 { dim + rank as isize } else { dim };
        if d < 0 || d as usize >= rank {
            return Err(GraphError::Dim {
                node: self.node_name(op),
                dim,
                rank,
            });
        }
        Ok(d as usize)
    }

    /// (storage root, element offset) of a value.
    pub(crate) fn storage_of(&self, v: Value) -> (Value, usize) {
        match self.values[v.0].kind {
            ValueKind::View { base, offset } => (base, offset),
            _ => (v, 0),
        }
    }

    // ---- values -------------------------------------------------------------------------

    /// Declares a named f32 graph input.
    ///
    /// # Shapes
    /// Exactly `dims`; data given at run time must match.
    pub fn input(&mut self, name: &str, dims: &[usize]) -> Result<Value, GraphError> {
        self.input_typed(name, dims, DType::F32)
    }

    /// Declares a named i32 graph input (indices).
    ///
    /// # Shapes
    /// Exactly `dims`.
    pub fn input_i32(&mut self, name: &str, dims: &[usize]) -> Result<Value, GraphError> {
        self.input_typed(name, dims, DType::I32)
    }

    fn input_typed(&mut self, name: &str, dims: &[usize], dtype: DType) -> Result<Value, GraphError> {
        if self.input_names.contains_key(name) {
            return Err(GraphError::DuplicateName {
                kind: "input",
                name: name.into(),
            });
        }
        let shape = self.new_shape(name, dims.to_vec())?;
        let v = self.push_value(shape, dtype, ValueKind::Input(name.into()), name.into());
        self.input_names.insert(name.into(), v);
        Ok(v)
    }

    /// Adds a constant f32 tensor (a weight), uploaded once when the graph is compiled.
    ///
    /// # Shapes
    /// `data.len()` must equal the product of `dims`.
    pub fn weight(&mut self, name: &str, dims: &[usize], data: Vec<f32>) -> Result<Value, GraphError> {
        self.constant(name, dims, bytemuck::cast_vec(data), DType::F32)
    }

    /// Adds a constant i32 tensor (index tables).
    ///
    /// # Shapes
    /// `data.len()` must equal the product of `dims`.
    pub fn constant_i32(&mut self, name: &str, dims: &[usize], data: Vec<i32>) -> Result<Value, GraphError> {
        self.constant(name, dims, bytemuck::cast_vec(data), DType::I32)
    }

    fn constant(&mut self, name: &str, dims: &[usize], words: Vec<u32>, dtype: DType) -> Result<Value, GraphError> {
        let shape = self.new_shape(name, dims.to_vec())?;
        if shape.numel() != words.len() {
            let source = TensorError::Length {
                what: name.into(),
                shape: dims.to_vec(),
                expected: shape.numel(),
                found: words.len(),
            };
            return Err(GraphError::Tensor {
                node: name.into(),
                source,
            });
        }
        Ok(self.push_value(shape, dtype, ValueKind::Weight(Arc::new(words)), name.into()))
    }

    /// A weight of the given shape, or a placeholder if `data` is `None` (the key was missing
    /// or mis-shaped: the [`crate::weights::WeightReader`] reports it). Compiling a graph that
    /// still holds a placeholder fails.
    pub fn weight_or_placeholder(
        &mut self,
        name: &str,
        dims: &[usize],
        data: Option<Vec<f32>>,
    ) -> Result<Value, GraphError> {
        match data {
            Some(d) => self.weight(name, dims, d),
            None => {
                let shape = self.new_shape(name, dims.to_vec())?;
                Ok(self.push_value(shape, DType::F32, ValueKind::MissingWeight(name.into()), name.into()))
            }
        }
    }

    /// Marks a value as a named graph output (kept in its own buffer, readable after a run).
    pub fn output(&mut self, name: &str, v: Value) -> Result<(), GraphError> {
        self.check(v)?;
        if self.outputs.iter().any(|(n, _)| n == name) {
            return Err(GraphError::DuplicateName {
                kind: "output",
                name: name.into(),
            });
        }
        self.outputs.push((name.into(), v));
        Ok(())
    }

    // ---- views and data movement ---------------------------------------------------------

    /// Reshape (a view: no kernel, no copy). One dimension may be `-1` (inferred).
    ///
    /// # Shapes
    /// The element count is unchanged.
    pub fn reshape(&mut self, x: Value, dims: &[isize]) -> Result<Value, GraphError> {
        let info = self.check(x)?.clone();
        let numel = info.shape.numel();
        let known: usize = dims.iter().filter(|&&d| d >= 0).map(|&d| d as usize).product();
        let holes = dims.iter().filter(|&&d| d < 0).count();
        let mut out: Vec<usize> = Vec::with_capacity(dims.len());
        for &d in dims {
            if d >= 0 {
                out.push(d as usize);
            } else if holes == 1 && known > 0 && numel % known == 0 {
                out.push(numel / known);
            } else {
                return Err(self.shape_err(
                    "reshape",
                    "target shape",
                    format!("{numel} elements"),
                    format!("{dims:?}"),
                ));
            }
        }
        if out.iter().product::<usize>() != numel {
            return Err(self.shape_err(
                "reshape",
                "element count",
                dims_string(info.shape.dims()),
                format!("{out:?}"),
            ));
        }
        let shape = self.new_shape("reshape", out)?;
        let (base, offset) = self.storage_of(x);
        let name = self.node_name("reshape");
        Ok(self.push_value(shape, info.dtype, ValueKind::View { base, offset }, name))
    }

    /// Permutes dimensions (`torch.permute`), materialised contiguously.
    ///
    /// # Shapes
    /// `dims` is a permutation of `0..rank`; output dim `i` is input dim `dims[i]`.
    pub fn permute(&mut self, x: Value, dims: &[usize]) -> Result<Value, GraphError> {
        let info = self.check(x)?.clone();
        let rank = info.shape.rank();
        let mut seen = vec![false; rank];
        if dims.len() != rank || dims.iter().any(|&d| d >= rank || std::mem::replace(&mut seen[d], true)) {
            return Err(self.shape_err(
                "permute",
                "permutation",
                format!("a permutation of 0..{rank}"),
                format!("{dims:?}"),
            ));
        }
        let in_strides = info.shape.strides();
        let out_dims: Vec<usize> = dims.iter().map(|&d| info.shape.dims()[d]).collect();
        let src_strides: Vec<usize> = dims.iter().map(|&d| in_strides[d]).collect();
        let dst_strides = Shape::from_vec_unchecked(out_dims.clone()).strides();
        let piece = CopyPiece {
            input: 0,
            shape: out_dims.clone(),
            src_offset: 0,
            src_strides,
            dst_offset: 0,
            dst_strides,
        };
        self.push_node(
            "permute",
            Op::Copy { pieces: vec![piece] },
            vec![x],
            out_dims,
            info.dtype,
        )
    }

    /// Swaps two dimensions (`torch.transpose`), materialised contiguously.
    ///
    /// # Shapes
    /// Same as the input with `d0` and `d1` exchanged.
    pub fn transpose(&mut self, x: Value, d0: isize, d1: isize) -> Result<Value, GraphError> {
        let rank = self.check(x)?.shape.rank();
        let a = self.resolve_dim("transpose", d0, rank)?;
        let b = self.resolve_dim("transpose", d1, rank)?;
        let mut perm: Vec<usize> = (0..rank).collect();
        perm.swap(a, b);
        self.permute(x, &perm)
    }

    /// `torch.expand` materialised: size-1 dimensions repeated to `dims` (leading dims may be
    /// added).
    ///
    /// # Shapes
    /// `x` must broadcast to `dims`.
    pub fn expand(&mut self, x: Value, dims: &[usize]) -> Result<Value, GraphError> {
        let info = self.check(x)?.clone();
        match broadcast(info.shape.dims(), dims) {
            Some((out, src_strides, _)) if out == dims => {
                let dst_strides = Shape::from_vec_unchecked(out.clone()).strides();
                let piece = CopyPiece {
                    input: 0,
                    shape: out.clone(),
                    src_offset: 0,
                    src_strides,
                    dst_offset: 0,
                    dst_strides,
                };
                self.push_node("expand", Op::Copy { pieces: vec![piece] }, vec![x], out, info.dtype)
            }
            _ => Err(self.shape_err(
                "expand",
                "target",
                format!("a shape {:?} broadcasts to", info.shape.dims()),
                dims_string(dims),
            )),
        }
    }

    /// `torch.narrow`: `length` entries of `dim` starting at `start`. A view when the result is
    /// contiguous (every dim before `dim` has size 1), otherwise a copy.
    ///
    /// # Shapes
    /// Input `(.., D, ..)` → `(.., length, ..)` with `start + length ≤ D`.
    pub fn narrow(&mut self, x: Value, dim: isize, start: usize, length: usize) -> Result<Value, GraphError> {
        let info = self.check(x)?.clone();
        let dims = info.shape.dims().to_vec();
        let d = self.resolve_dim("narrow", dim, dims.len())?;
        if length == 0 || start + length > dims[d] {
            return Err(self.shape_err(
                "narrow",
                &format!("range {start}..{} of dim {d}", start + length),
                format!("within 0..{}", dims[d]),
                dims_string(&dims),
            ));
        }
        let strides = info.shape.strides();
        let mut out = dims.clone();
        out[d] = length;
        let offset = start * strides[d];
        if dims[..d].iter().all(|&s| s == 1) {
            let shape = self.new_shape("narrow", out)?;
            let (base, base_off) = self.storage_of(x);
            let name = self.node_name("narrow");
            return Ok(self.push_value(
                shape,
                info.dtype,
                ValueKind::View {
                    base,
                    offset: base_off + offset,
                },
                name,
            ));
        }
        let dst_strides = Shape::from_vec_unchecked(out.clone()).strides();
        let piece = CopyPiece {
            input: 0,
            shape: out.clone(),
            src_offset: offset,
            src_strides: strides,
            dst_offset: 0,
            dst_strides,
        };
        self.push_node("narrow", Op::Copy { pieces: vec![piece] }, vec![x], out, info.dtype)
    }

    /// Concatenates along `dim` (`torch.cat`).
    ///
    /// # Shapes
    /// All inputs share every dimension but `dim`; the output's `dim` is their sum.
    pub fn concat(&mut self, xs: &[Value], dim: isize) -> Result<Value, GraphError> {
        let Some(&first) = xs.first() else {
            return Err(self.shape_err("concat", "inputs", "at least one", "none"));
        };
        let info = self.check(first)?.clone();
        let rank = info.shape.rank();
        let d = self.resolve_dim("concat", dim, rank)?;
        let mut total = 0;
        for &x in xs {
            let s = self.check(x)?.shape.dims().to_vec();
            let ok = s.len() == rank && (0..rank).all(|i| i == d || s[i] == info.shape.dims()[i]);
            if !ok || self.dtype(x) != info.dtype {
                return Err(self.shape_err(
                    "concat",
                    &format!("operand along dim {d}"),
                    dims_string(info.shape.dims()),
                    dims_string(&s),
                ));
            }
            total += s[d];
        }
        let mut out = info.shape.dims().to_vec();
        out[d] = total;
        let dst_strides = Shape::from_vec_unchecked(out.clone()).strides();
        let mut pieces = Vec::new();
        let mut at = 0;
        for (i, &x) in xs.iter().enumerate() {
            let s = self.shape(x).to_vec();
            let src_strides = Shape::from_vec_unchecked(s.clone()).strides();
            pieces.push(CopyPiece {
                input: i,
                shape: s.clone(),
                src_offset: 0,
                src_strides,
                dst_offset: at * dst_strides[d],
                dst_strides: dst_strides.clone(),
            });
            at += s[d];
        }
        self.push_node("concat", Op::Copy { pieces }, xs.to_vec(), out, info.dtype)
    }

    /// `torch.index_select`: picks entries of `dim` by an i32 index vector. Indices outside
    /// `[0, D)` yield zeros (PyTorch raises; a shader cannot).
    ///
    /// # Shapes
    /// `x (.., D, ..)`, `index (K,)` → `(.., K, ..)`.
    pub fn index_select(&mut self, x: Value, dim: isize, index: Value) -> Result<Value, GraphError> {
        self.require_f32("index_select", "x", x)?;
        let dims = self.check(x)?.shape.dims().to_vec();
        let idx = self.check(index)?.clone();
        if idx.dtype != DType::I32 {
            return Err(GraphError::DType {
                node: self.node_name("index_select"),
                operand: "index".into(),
                expected: DType::I32,
                found: idx.dtype,
            });
        }
        if idx.shape.rank() != 1 {
            return Err(self.shape_err("index_select", "index", "a 1-D tensor", dims_string(idx.shape.dims())));
        }
        let d = self.resolve_dim("index_select", dim, dims.len())?;
        let count = idx.shape.dims()[0];
        let outer = dims[..d].iter().product();
        let inner = dims[d + 1..].iter().product();
        let mut out = dims.clone();
        out[d] = count;
        self.push_node(
            "index_select",
            Op::Gather {
                outer,
                src_len: dims[d],
                index_count: count,
                inner,
            },
            vec![x, index],
            out,
            DType::F32,
        )
    }

    // ---- elementwise ----------------------------------------------------------------------

    /// Applies an activation elementwise.
    ///
    /// # Shapes
    /// Output shape equals input shape.
    pub fn activation(&mut self, x: Value, act: Activation) -> Result<Value, GraphError> {
        self.require_f32("activation", "x", x)?;
        let dims = self.shape(x).to_vec();
        self.push_node(
            &format!("{act:?}").to_lowercase(),
            Op::Unary { act },
            vec![x],
            dims,
            DType::F32,
        )
    }

    /// ReLU.
    ///
    /// # Shapes
    /// Unchanged.
    pub fn relu(&mut self, x: Value) -> Result<Value, GraphError> {
        self.activation(x, Activation::Relu)
    }

    /// Exact (erf) GELU.
    ///
    /// # Shapes
    /// Unchanged.
    pub fn gelu(&mut self, x: Value) -> Result<Value, GraphError> {
        self.activation(x, Activation::Gelu)
    }

    /// Tanh-approximated GELU.
    ///
    /// # Shapes
    /// Unchanged.
    pub fn gelu_tanh(&mut self, x: Value) -> Result<Value, GraphError> {
        self.activation(x, Activation::GeluTanh)
    }

    /// SiLU.
    ///
    /// # Shapes
    /// Unchanged.
    pub fn silu(&mut self, x: Value) -> Result<Value, GraphError> {
        self.activation(x, Activation::Silu)
    }

    /// LeakyReLU with the given negative slope.
    ///
    /// # Shapes
    /// Unchanged.
    pub fn leaky_relu(&mut self, x: Value, slope: f32) -> Result<Value, GraphError> {
        self.activation(x, Activation::LeakyRelu(slope))
    }

    /// Sigmoid.
    ///
    /// # Shapes
    /// Unchanged.
    pub fn sigmoid(&mut self, x: Value) -> Result<Value, GraphError> {
        self.activation(x, Activation::Sigmoid)
    }

    /// Tanh.
    ///
    /// # Shapes
    /// Unchanged.
    pub fn tanh(&mut self, x: Value) -> Result<Value, GraphError> {
        self.activation(x, Activation::Tanh)
    }

    /// Elementwise binary op with NumPy broadcasting.
    ///
    /// # Shapes
    /// Shapes are aligned from the right; each dimension pair must be equal or contain a 1.
    pub fn binary(&mut self, op: BinaryOp, a: Value, b: Value) -> Result<Value, GraphError> {
        let name = format!("{op:?}").to_lowercase();
        self.require_f32(&name, "a", a)?;
        self.require_f32(&name, "b", b)?;
        let (sa, sb) = (self.shape(a).to_vec(), self.shape(b).to_vec());
        let Some((out, a_strides, b_strides)) = broadcast(&sa, &sb) else {
            return Err(self.shape_err(&name, "broadcast", dims_string(&sa), dims_string(&sb)));
        };
        let contiguous = sa == out && sb == out;
        self.push_node(
            &name,
            Op::Binary {
                op,
                shape: out.clone(),
                a_strides,
                b_strides,
                contiguous,
            },
            vec![a, b],
            out,
            DType::F32,
        )
    }

    /// `a + b` with broadcasting.
    ///
    /// # Shapes
    /// See [`Graph::binary`].
    pub fn add(&mut self, a: Value, b: Value) -> Result<Value, GraphError> {
        self.binary(BinaryOp::Add, a, b)
    }

    /// `a - b` with broadcasting.
    ///
    /// # Shapes
    /// See [`Graph::binary`].
    pub fn sub(&mut self, a: Value, b: Value) -> Result<Value, GraphError> {
        self.binary(BinaryOp::Sub, a, b)
    }

    /// `a * b` with broadcasting.
    ///
    /// # Shapes
    /// See [`Graph::binary`].
    pub fn mul(&mut self, a: Value, b: Value) -> Result<Value, GraphError> {
        self.binary(BinaryOp::Mul, a, b)
    }

    /// `a / b` with broadcasting.
    ///
    /// # Shapes
    /// See [`Graph::binary`].
    pub fn div(&mut self, a: Value, b: Value) -> Result<Value, GraphError> {
        self.binary(BinaryOp::Div, a, b)
    }

    // ---- matmul family --------------------------------------------------------------------

    /// `torch.matmul` for operands of rank ≥ 2 with broadcast batch dimensions.
    ///
    /// # Shapes
    /// `a (..., M, K)`, `b (..., K, N)` → `(broadcast(...), M, N)`.
    pub fn matmul(&mut self, a: Value, b: Value) -> Result<Value, GraphError> {
        self.matmul_general("matmul", a, b, false, 1.0)
    }

    /// `alpha · a · bᵀ` (attention scores): `a (..., M, K)`, `b (..., N, K)` → `(..., M, N)`.
    ///
    /// # Shapes
    /// Batch dimensions broadcast as in [`Graph::matmul`].
    pub fn matmul_transposed(&mut self, a: Value, b: Value, alpha: f32) -> Result<Value, GraphError> {
        self.matmul_general("matmul_nt", a, b, true, alpha)
    }

    fn matmul_general(&mut self, op: &str, a: Value, b: Value, trans_b: bool, alpha: f32) -> Result<Value, GraphError> {
        self.require_f32(op, "a", a)?;
        self.require_f32(op, "b", b)?;
        let (sa, sb) = (self.shape(a).to_vec(), self.shape(b).to_vec());
        if sa.len() < 2 || sb.len() < 2 {
            return Err(self.shape_err(op, "operand rank", "rank ≥ 2", format!("{sa:?} and {sb:?}")));
        }
        let (m, k) = (sa[sa.len() - 2], sa[sa.len() - 1]);
        let (kb, n) = if trans_b {
            (sb[sb.len() - 1], sb[sb.len() - 2])
        } else {
            (sb[sb.len() - 2], sb[sb.len() - 1])
        };
        if k != kb {
            return Err(self.shape_err(
                op,
                "inner dimensions",
                format!("{sa:?} and a matching K"),
                format!("{sb:?}"),
            ));
        }
        let (ba, bb) = (&sa[..sa.len() - 2], &sb[..sb.len() - 2]);
        let Some((batch, a_bs, b_bs)) = broadcast(ba, bb) else {
            return Err(self.shape_err(op, "batch broadcast", dims_string(ba), dims_string(bb)));
        };
        // Batch strides in elements: broadcast() gave strides over the batch shape in units of
        // batch items; scale by the matrix size.
        let a_mat = m * k;
        let b_mat = sb[sb.len() - 2] * sb[sb.len() - 1];
        let c_mat = m * n;
        let c_bs = Shape::from_vec_unchecked(batch.clone()).strides();
        let mut groups: Vec<(usize, usize, usize, usize)> = Vec::new(); // (size, a, b, c) strides
        for i in 0..batch.len() {
            if batch[i] == 1 {
                continue;
            }
            let g = (batch[i], a_bs[i] * a_mat, b_bs[i] * b_mat, c_bs[i] * c_mat);
            if let Some(last) = groups.last_mut() {
                if last.1 == g.1 * g.0 && last.2 == g.2 * g.0 && last.3 == g.3 * g.0 {
                    *last = (last.0 * g.0, g.1, g.2, g.3);
                    continue;
                }
            }
            groups.push(g);
        }
        if groups.len() > 2 {
            return Err(self.shape_err(
                op,
                "batch layout",
                "batch dims that collapse to at most two broadcast groups",
                format!("{sa:?} and {sb:?}"),
            ));
        }
        while groups.len() < 2 {
            groups.insert(0, (1, 0, 0, 0));
        }
        let (g0, g1) = (groups[0], groups[1]);
        let (_, oa) = self.storage_of(a);
        let (_, ob) = self.storage_of(b);
        let mut out = batch.clone();
        out.extend_from_slice(&[m, n]);
        let op_desc = Op::Matmul {
            m,
            n,
            k,
            batch0: g0.0,
            batch1: g1.0,
            a: MatOperand {
                value: a,
                offset: oa,
                ld: k,
                stride0: g0.1,
                stride1: g1.1,
            },
            b: MatOperand {
                value: b,
                offset: ob,
                ld: sb[sb.len() - 1],
                stride0: g0.2,
                stride1: g1.2,
            },
            c_ld: n,
            c_stride0: g0.3,
            c_stride1: g1.3,
            trans_b,
            alpha,
            act: Activation::None,
            bias: None,
        };
        self.push_node(op, op_desc, vec![a, b], out, DType::F32)
    }

    /// `nn.Linear`: `x · Wᵀ + b`, then an optional fused activation.
    ///
    /// # Shapes
    /// `x (..., K)`, `weight (N, K)`, `bias (N,)` → `(..., N)`.
    pub fn linear(
        &mut self,
        x: Value,
        weight: Value,
        bias: Option<Value>,
        act: Activation,
    ) -> Result<Value, GraphError> {
        self.require_f32("linear", "x", x)?;
        self.require_f32("linear", "weight", weight)?;
        let (sx, sw) = (self.shape(x).to_vec(), self.shape(weight).to_vec());
        let k = *sx.last().unwrap_or(&0);
        if sw.len() != 2 || sw[1] != k {
            return Err(self.shape_err("linear", "weight", format!("(N, {k})"), dims_string(&sw)));
        }
        let n = sw[0];
        if let Some(bv) = bias {
            let sbias = self.check(bv)?.shape.dims().to_vec();
            if sbias != [n] {
                return Err(self.shape_err("linear", "bias", format!("[{n}]"), dims_string(&sbias)));
            }
        }
        let m = sx.iter().product::<usize>() / k;
        let (_, ox) = self.storage_of(x);
        let (_, ow) = self.storage_of(weight);
        let mut out = sx.clone();
        *out.last_mut().unwrap_or(&mut 0) = n;
        let mut inputs = vec![x, weight];
        inputs.extend(bias);
        let op = Op::Matmul {
            m,
            n,
            k,
            batch0: 1,
            batch1: 1,
            a: MatOperand {
                value: x,
                offset: ox,
                ld: k,
                stride0: 0,
                stride1: 0,
            },
            b: MatOperand {
                value: weight,
                offset: ow,
                ld: k,
                stride0: 0,
                stride1: 0,
            },
            c_ld: n,
            c_stride0: 0,
            c_stride1: 0,
            trans_b: true,
            alpha: 1.0,
            act,
            bias,
        };
        self.push_node("linear", op, inputs, out, DType::F32)
    }

    /// 2-D convolution with stride and padding: [`Graph::convolution`] with
    /// [`ConvOptions::conv2d`] (dilation and groups there).
    ///
    /// # Shapes
    /// `x (B, C, H, W)`, `weight (O, C, KH, KW)`, `bias (O,)` → `(B, O, OH, OW)` with
    /// `OH = (H + 2·pad_h − KH) / stride_h + 1`.
    pub fn conv2d(
        &mut self,
        x: Value,
        weight: Value,
        bias: Option<Value>,
        stride: [usize; 2],
        padding: [usize; 2],
    ) -> Result<Value, GraphError> {
        self.convolution(x, weight, bias, &ConvOptions::conv2d(stride, padding), Activation::None)
    }

    /// The convolution of [`Graph::conv2d`] laid out channels-last, `(B, OH, OW, O)`: the token
    /// layout a ViT patch embedding wants (`flatten(2).transpose(1, 2)` without the copy).
    ///
    /// # Shapes
    /// `x (B, C, H, W)`, `weight (O, C, KH, KW)`, `bias (O,)` → `(B, OH, OW, O)`.
    pub fn conv2d_tokens(
        &mut self,
        x: Value,
        weight: Value,
        bias: Option<Value>,
        stride: [usize; 2],
        padding: [usize; 2],
    ) -> Result<Value, GraphError> {
        self.require_f32("conv2d", "x", x)?;
        let sx = self.check(x)?.shape.dims().to_vec();
        let sw = self.check(weight)?.shape.dims().to_vec();
        if sx.len() != 4 || sw.len() != 4 || sx[1] != sw[1] {
            return Err(self.shape_err(
                "conv2d",
                "input and weight",
                "x (B, C, H, W) and weight (O, C, KH, KW)",
                format!("{sx:?} and {sw:?}"),
            ));
        }
        if stride.contains(&0) {
            return Err(self.shape_err("conv2d", "stride", "non-zero", format!("{stride:?}")));
        }
        let (b, c, h, w) = (sx[0], sx[1], sx[2], sx[3]);
        let (o, kh, kw) = (sw[0], sw[2], sw[3]);
        if h + 2 * padding[0] < kh || w + 2 * padding[1] < kw {
            return Err(self.shape_err(
                "conv2d",
                "padded input",
                format!("at least the kernel {kh}x{kw}"),
                format!("{sx:?} with padding {padding:?}"),
            ));
        }
        let oh = (h + 2 * padding[0] - kh) / stride[0] + 1;
        let ow = (w + 2 * padding[1] - kw) / stride[1] + 1;
        let cols = self.push_node(
            "im2col",
            Op::Im2col {
                channels: c,
                height: h,
                width: w,
                kernel: [kh, kw],
                stride,
                padding,
                out_hw: [oh, ow],
            },
            vec![x],
            vec![b, oh, ow, c * kh * kw],
            DType::F32,
        )?;
        let w2 = self.reshape(weight, &[o as isize, (c * kh * kw) as isize])?;
        self.linear(cols, w2, bias, Activation::None)
    }

    // ---- normalisation and softmax --------------------------------------------------------

    /// Softmax over the last dimension (max-subtracted: stable for large logits).
    ///
    /// # Shapes
    /// Output shape equals input shape.
    pub fn softmax(&mut self, x: Value) -> Result<Value, GraphError> {
        self.softmax_scaled(x, 1.0, None)
    }

    /// `softmax(scale · x + mask)` over the last dimension; `mask` broadcasts against `x`
    /// (at most 4-D after broadcasting, last dimension of size 1 or full).
    ///
    /// # Shapes
    /// `x (..., L)` (rank ≤ 4 with a mask) → same shape; `mask` broadcasts to `x`.
    pub fn softmax_scaled(&mut self, x: Value, scale: f32, mask: Option<Value>) -> Result<Value, GraphError> {
        self.require_f32("softmax", "x", x)?;
        let dims = self.shape(x).to_vec();
        let len = *dims.last().unwrap_or(&1);
        let rows = dims.iter().product::<usize>() / len;
        let mask_layout = self.mask_layout("softmax", &dims, mask)?;
        let mut inputs = vec![x];
        inputs.extend(mask);
        self.push_node(
            "softmax",
            Op::Softmax {
                rows,
                len,
                scale,
                mask: mask_layout,
            },
            inputs,
            dims,
            DType::F32,
        )
    }

    /// How an additive mask broadcasts over logits of shape `dims` (rank ≤ 4, viewed as
    /// (i0, i1, i2, column)).
    fn mask_layout(&self, op: &str, dims: &[usize], mask: Option<Value>) -> Result<Option<MaskLayout>, GraphError> {
        let Some(mv) = mask else { return Ok(None) };
        self.require_f32(op, "mask", mv)?;
        let sm = self.shape(mv).to_vec();
        let strides = match broadcast(dims, &sm) {
            Some((o, _, ms)) if o == dims && dims.len() <= 4 => ms,
            _ => {
                return Err(self.shape_err(
                    op,
                    "mask",
                    format!("broadcastable to {dims:?} (rank ≤ 4)"),
                    dims_string(&sm),
                ))
            }
        };
        let mut pd = vec![1; 4 - dims.len()];
        pd.extend_from_slice(dims);
        let mut ps = vec![0; 4 - strides.len()];
        ps.extend_from_slice(&strides);
        Ok(Some(MaskLayout {
            value: mv,
            dim1: pd[1],
            dim2: pd[2],
            strides: [ps[0], ps[1], ps[2]],
            col_stride: ps[3],
        }))
    }

    /// LayerNorm over the last dimension (biased variance, like PyTorch).
    ///
    /// # Shapes
    /// `x (..., C)`, `weight (C,)`, `bias (C,)` → `(..., C)`.
    pub fn layer_norm(
        &mut self,
        x: Value,
        weight: Option<Value>,
        bias: Option<Value>,
        eps: f32,
    ) -> Result<Value, GraphError> {
        self.require_f32("layer_norm", "x", x)?;
        self.require_eps("layer_norm", eps)?;
        let dims = self.shape(x).to_vec();
        let len = *dims.last().unwrap_or(&1);
        let rows = dims.iter().product::<usize>() / len;
        let mut inputs = vec![x];
        let affine = match (weight, bias) {
            (Some(w), Some(b)) => {
                for (what, v) in [("weight", w), ("bias", b)] {
                    let s = self.check(v)?.shape.dims().to_vec();
                    if s != [len] {
                        return Err(self.shape_err("layer_norm", what, format!("[{len}]"), dims_string(&s)));
                    }
                }
                inputs.extend([w, b]);
                Some((w, b))
            }
            (None, None) => None,
            _ => {
                return Err(self.shape_err(
                    "layer_norm",
                    "affine parameters",
                    "both weight and bias, or neither",
                    "only one",
                ))
            }
        };
        self.push_node(
            "layer_norm",
            Op::LayerNorm { rows, len, eps, affine },
            inputs,
            dims,
            DType::F32,
        )
    }

    // ---- reductions -----------------------------------------------------------------------

    /// Reduces along `dim` (sum, mean, max, min).
    ///
    /// # Shapes
    /// `(.., D, ..)` → `(.., 1, ..)` if `keepdim`, else the dim is removed (a rank-1 input
    /// reduces to shape `(1,)`).
    pub fn reduce(&mut self, op: ReduceOp, x: Value, dim: isize, keepdim: bool) -> Result<Value, GraphError> {
        let name = format!("{op:?}").to_lowercase();
        self.require_f32(&name, "x", x)?;
        let (outer, len, inner, out) = self.reduce_layout(&name, x, dim, keepdim)?;
        let mut inputs = vec![x];
        // Past one invocation's bound the dimension is reduced in chunks, then over them.
        if len > crate::bounds::REDUCE_CHUNK {
            let chunks = len.div_ceil(crate::bounds::REDUCE_CHUNK);
            inputs.push(self.push_node(
                "reduce_chunks",
                Op::Scratch,
                vec![],
                vec![outer, chunks, inner],
                DType::F32,
            )?);
        }
        self.push_node(&name, Op::Reduce { op, outer, len, inner }, inputs, out, DType::F32)
    }

    /// Mean along `dim`.
    ///
    /// # Shapes
    /// See [`Graph::reduce`].
    pub fn mean(&mut self, x: Value, dim: isize, keepdim: bool) -> Result<Value, GraphError> {
        self.reduce(ReduceOp::Mean, x, dim, keepdim)
    }

    /// Max along `dim`.
    ///
    /// # Shapes
    /// See [`Graph::reduce`].
    pub fn max(&mut self, x: Value, dim: isize, keepdim: bool) -> Result<Value, GraphError> {
        self.reduce(ReduceOp::Max, x, dim, keepdim)
    }

    /// Index of the maximum along `dim` (first one on ties), as i32.
    ///
    /// # Shapes
    /// See [`Graph::reduce`].
    pub fn argmax(&mut self, x: Value, dim: isize, keepdim: bool) -> Result<Value, GraphError> {
        self.require_f32("argmax", "x", x)?;
        let (outer, len, inner, out) = self.reduce_layout("argmax", x, dim, keepdim)?;
        let mut inputs = vec![x];
        if len > crate::bounds::REDUCE_CHUNK {
            let partial = vec![outer, len.div_ceil(crate::bounds::REDUCE_CHUNK), inner];
            inputs.push(self.push_node("argmax_values", Op::Scratch, vec![], partial.clone(), DType::F32)?);
            inputs.push(self.push_node("argmax_indices", Op::Scratch, vec![], partial, DType::I32)?);
        }
        self.push_node("argmax", Op::Argmax { outer, len, inner }, inputs, out, DType::I32)
    }

    fn reduce_layout(
        &self,
        op: &str,
        x: Value,
        dim: isize,
        keepdim: bool,
    ) -> Result<(usize, usize, usize, Vec<usize>), GraphError> {
        let dims = self.check(x)?.shape.dims().to_vec();
        let d = self.resolve_dim(op, dim, dims.len())?;
        let outer = dims[..d].iter().product();
        let inner = dims[d + 1..].iter().product();
        let mut out = dims.clone();
        if keepdim {
            out[d] = 1;
        } else {
            out.remove(d);
            if out.is_empty() {
                out.push(1);
            }
        }
        Ok((outer, dims[d], inner, out))
    }

    // ---- attention ------------------------------------------------------------------------

    /// `F.scaled_dot_product_attention(q, k, v, attn_mask)`: `softmax(q kᵀ · scale + mask) v`.
    /// `scale` defaults to `1/√d`. `mask` is additive (use `-inf` to exclude) and broadcasts
    /// to `(B, H, Nq, Nk)`.
    ///
    /// Runs as two passes (scores matmul, masked softmax, value matmul): one (Nq × Nk) score
    /// block per head is materialised at a time.
    ///
    /// # Shapes
    /// `q (B, H, Nq, d)`, `k (B, H, Nk, d)`, `v (B, H, Nk, dv)` → `(B, H, Nq, dv)`; any
    /// leading batch dims that broadcast, `Nq ≠ Nk` and `Nk = 1` allowed.
    pub fn scaled_dot_product_attention(
        &mut self,
        q: Value,
        k: Value,
        v: Value,
        mask: Option<Value>,
        scale: Option<f32>,
    ) -> Result<Value, GraphError> {
        let sq = self.check(q)?.shape.dims().to_vec();
        let sk = self.check(k)?.shape.dims().to_vec();
        let sv = self.check(v)?.shape.dims().to_vec();
        if sq.len() < 2 || sk.len() != sq.len() || sv.len() != sq.len() || sk[sk.len() - 2] != sv[sv.len() - 2] {
            return Err(self.shape_err(
                "attention",
                "q, k, v",
                "q (.., Nq, d), k (.., Nk, d), v (.., Nk, dv)",
                format!("{sq:?}, {sk:?}, {sv:?}"),
            ));
        }
        let d = *sq.last().unwrap_or(&1);
        let scale = scale.unwrap_or(1.0 / (d as f32).sqrt());
        let rank = sq.len();
        let (nq, nk, dv) = (sq[rank - 2], sk[rank - 2], sv[rank - 1]);
        let batch = &sq[..rank - 2];
        let same_batch = sk[..rank - 2] == *batch && sv[..rank - 2] == *batch;
        let score_bytes = batch.iter().product::<usize>() * nq * nk * 4;
        let fits = d <= FLASH_ATTENTION_MAX_HEAD_DIM && dv <= FLASH_ATTENTION_MAX_HEAD_DIM && sk[rank - 1] == d;
        let flash = same_batch
            && fits
            && match self.attention_kernel {
                AttentionKernel::Flash => true,
                AttentionKernel::TwoPass => false,
                AttentionKernel::Auto => {
                    nk <= FLASH_ATTENTION_MAX_KEYS_SHORT || score_bytes > FLASH_ATTENTION_THRESHOLD_BYTES
                }
            };
        if flash {
            let mut logits = batch.to_vec();
            logits.extend_from_slice(&[nq, nk]);
            let mask_layout = self.mask_layout("attention", &logits, mask)?;
            for (what, v) in [("q", q), ("k", k), ("v", v)] {
                self.require_f32("attention", what, v)?;
            }
            let rows = batch.iter().product::<usize>() * nq;
            let mut out = batch.to_vec();
            out.extend_from_slice(&[nq, dv]);
            let mut inputs = vec![q, k, v];
            inputs.extend(mask);
            // Keys past one dispatch's bound carry (running max, sum) per row between dispatches.
            if nk > crate::bounds::flash_keys_per_dispatch(d, dv) {
                inputs.push(self.push_node("attention_state", Op::Scratch, vec![], vec![rows, 2], DType::F32)?);
            }
            let op = Op::FlashAttention {
                rows,
                nq,
                nk,
                head_dim: d,
                value_dim: dv,
                scale,
                mask: mask_layout,
            };
            return self.push_node("attention", op, inputs, out, DType::F32);
        }
        self.push_scope("attention");
        let result = (|| {
            let scores = self.matmul_transposed(q, k, 1.0)?;
            let probs = self.softmax_scaled(scores, scale, mask)?;
            self.matmul(probs, v)
        })();
        self.pop_scope();
        result
    }
}

impl Graph {
    /// Looks up a declared input by name.
    pub fn input_value(&self, name: &str) -> Option<Value> {
        self.input_names.get(name).copied()
    }
}
