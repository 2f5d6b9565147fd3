//! Elementwise ops: activations and broadcasting binary ops (`kernels/elementwise.rs`,
//! `shaders/elementwise*.wgsl`).

use super::{broadcast, dims_string, Graph, GraphError, Op, Value};
use crate::tensor::DType;

/// Unary elementwise operations (activations, negation, roots, scalar affine), applied on their
/// own ([`Graph::activation`]) or fused into a matmul or convolution epilogue.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum UnaryOp {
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
    /// `min(max(x, 0), c)`: ReLU capped at `c` (`F.relu6` for 6, `F.hardtanh(x, 0, c)`).
    ClampedRelu(f32),
}

impl UnaryOp {
    /// (code in elementwise_activation.wgsl, parameter).
    pub(crate) fn code(self) -> (u32, f32) {
        match self {
            UnaryOp::None => (0, 0.0),
            UnaryOp::Relu => (1, 0.0),
            UnaryOp::Gelu => (2, 0.0),
            UnaryOp::GeluTanh => (3, 0.0),
            UnaryOp::Silu => (4, 0.0),
            UnaryOp::LeakyRelu(s) => (5, s),
            UnaryOp::Sigmoid => (6, 0.0),
            UnaryOp::Tanh => (7, 0.0),
            UnaryOp::Exp => (8, 0.0),
            UnaryOp::Neg => (9, 0.0),
            UnaryOp::Sqrt => (10, 0.0),
            UnaryOp::Rsqrt => (11, 0.0),
            UnaryOp::Abs => (12, 0.0),
            UnaryOp::Scale(c) => (13, c),
            UnaryOp::AddScalar(c) => (14, c),
            UnaryOp::ClampedRelu(c) => (15, c),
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

impl Graph {
    /// A tensor of `dims` filled with `value` on the device (`torch.full`). Constants and
    /// padding are written by a dispatch, not uploaded as weights.
    ///
    /// # Shapes
    /// Exactly `dims`.
    pub fn full(&mut self, dims: &[usize], value: f32) -> Result<Value, GraphError> {
        self.require_finite("full", value)?;
        self.push_node("full", Op::Fill { value }, vec![], dims.to_vec(), DType::F32)
    }

    /// Applies an activation elementwise.
    ///
    /// # Shapes
    /// Output shape equals input shape.
    pub fn activation(&mut self, x: Value, act: UnaryOp) -> Result<Value, GraphError> {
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
        self.activation(x, UnaryOp::Relu)
    }

    /// Exact (erf) GELU.
    ///
    /// # Shapes
    /// Unchanged.
    pub fn gelu(&mut self, x: Value) -> Result<Value, GraphError> {
        self.activation(x, UnaryOp::Gelu)
    }

    /// Tanh-approximated GELU.
    ///
    /// # Shapes
    /// Unchanged.
    pub fn gelu_tanh(&mut self, x: Value) -> Result<Value, GraphError> {
        self.activation(x, UnaryOp::GeluTanh)
    }

    /// SiLU.
    ///
    /// # Shapes
    /// Unchanged.
    pub fn silu(&mut self, x: Value) -> Result<Value, GraphError> {
        self.activation(x, UnaryOp::Silu)
    }

    /// LeakyReLU with the given negative slope.
    ///
    /// # Shapes
    /// Unchanged.
    pub fn leaky_relu(&mut self, x: Value, slope: f32) -> Result<Value, GraphError> {
        self.activation(x, UnaryOp::LeakyRelu(slope))
    }

    /// Sigmoid.
    ///
    /// # Shapes
    /// Unchanged.
    pub fn sigmoid(&mut self, x: Value) -> Result<Value, GraphError> {
        self.activation(x, UnaryOp::Sigmoid)
    }

    /// Tanh.
    ///
    /// # Shapes
    /// Unchanged.
    pub fn tanh(&mut self, x: Value) -> Result<Value, GraphError> {
        self.activation(x, UnaryOp::Tanh)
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
}
