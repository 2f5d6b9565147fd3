//! Elementwise ops: activations and broadcasting binary ops (`kernels/elementwise.rs`,
//! `shaders/elementwise*.wgsl`).

use super::{broadcast, dims_string, Graph, GraphError, Op, Value};
use crate::tensor::DType;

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

impl Graph {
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
}
