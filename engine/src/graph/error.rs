//! The graph builder's error.

use crate::tensor::{DType, TensorError};

/// Errors raised while building a graph: each names the node and the shapes involved.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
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
