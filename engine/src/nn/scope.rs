//! [`WeightScope`]: a [`WeightReader`] and a [`Graph`] positioned at one module of a
//! checkpoint, as candle's `VarBuilder::pp`.

use std::fmt::Display;

use crate::graph::{Graph, GraphError, Value};
use crate::weights::WeightReader;

/// `prefix.name`, or `name` alone under the empty prefix (and `prefix` for an empty name).
pub(crate) fn join(prefix: &str, name: &str) -> String {
    match (prefix.is_empty(), name.is_empty()) {
        (true, _) => name.to_string(),
        (false, true) => prefix.to_string(),
        (false, false) => format!("{prefix}.{name}"),
    }
}

/// A [`WeightReader`] and a [`Graph`] positioned at one module of a checkpoint: parameters
/// are read by names relative to the module's key prefix, and while the scope lives the
/// graph's naming scope (see [`Graph::push_scope`]) follows the same path, so errors raised
/// while loading name the module.
///
/// [`WeightScope::pp`] enters a child module: its key prefix is extended by the name and the
/// name is pushed as a graph scope, which the child leaves when it is dropped, on every path
/// (an early `?` return included). Layers take the scope already positioned at them, by
/// value, so a child can be made and handed over in one expression:
///
/// ```
/// use posefuse_engine::nn::{LayerNorm, Linear, WeightScope};
/// use posefuse_engine::{Graph, WeightReader, Weights};
///
/// let weights = Weights::from_f32(vec![
///     ("blocks.0.norm1.weight".into(), vec![4], vec![1.0; 4]),
///     ("blocks.0.norm1.bias".into(), vec![4], vec![0.0; 4]),
///     ("blocks.0.attn.qkv.weight".into(), vec![12, 4], vec![0.5; 48]),
/// ])?;
/// let mut g = Graph::new();
/// let mut r = WeightReader::new(&weights, "example");
/// let mut w = WeightScope::new(&mut r, &mut g);
/// let i = 0;
/// let mut block = w.pp(format_args!("blocks.{i}"));
/// let norm = LayerNorm::load(block.pp("norm1"), 4, 1e-6)?;
/// let qkv = Linear::load(block.pp("attn").pp("qkv"), 4, 12, false)?;
/// assert_eq!(block.key("mlp.fc1"), "blocks.0.mlp.fc1");
/// drop(block);
/// drop(w);
/// r.finish()?; // every key read, none missing or left over
/// # let _ = (norm, qkv);
/// # Ok::<(), posefuse_engine::Error>(())
/// ```
///
/// An empty name adds nothing (a model whose checkpoint prefix may be `""`); a dotted name
/// (`"to_out.0"`, `format_args!("blocks.{i}")`) enters several components at once. A chain
/// `w.pp("a").pp("b")` lives as long as the statement it is in (each child borrows its
/// parent): hand it to a loader there, or bind each level, or use one dotted name.
///
/// Keys missing, unexpected or mis-shaped are all collected by the reader, as with
/// [`WeightReader::read`]: a missing parameter becomes a placeholder and loading goes on, so
/// [`WeightReader::finish`] reports every problem at once.
pub struct WeightScope<'a, 'r> {
    reader: &'a mut WeightReader<'r>,
    graph: &'a mut Graph,
    prefix: String,
    /// The graph's scope depth to return to when dropped; `None` if this scope pushed none.
    restore: Option<usize>,
}

impl<'a, 'r> WeightScope<'a, 'r> {
    /// The root scope: the empty key prefix, the graph's naming scope as it is.
    pub fn new(reader: &'a mut WeightReader<'r>, graph: &'a mut Graph) -> Self {
        WeightScope {
            reader,
            graph,
            prefix: String::new(),
            restore: None,
        }
    }

    /// The child module `name`: key prefix `prefix.name`, and `name` pushed as the graph's
    /// naming scope until the child is dropped. An empty name gives a scope at the same
    /// prefix that pushes nothing.
    pub fn pp(&mut self, name: impl Display) -> WeightScope<'_, 'r> {
        let name = name.to_string();
        let restore = (!name.is_empty()).then(|| {
            let depth = self.graph.scope_depth();
            self.graph.push_scope(&name);
            depth
        });
        WeightScope {
            prefix: join(&self.prefix, &name),
            reader: &mut *self.reader,
            graph: &mut *self.graph,
            restore,
        }
    }

    /// This module again, for a loader that takes the scope by value while the caller goes on
    /// using it (the same as `pp("")`: same prefix, no graph scope pushed).
    pub fn by_ref(&mut self) -> WeightScope<'_, 'r> {
        self.pp("")
    }

    /// The key prefix of this module (`""` at the root).
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The last component of the key prefix (`qkv` in `blocks.0.attn.qkv`, `0` in
    /// `to_out.0`): a layer's scope name in the forward graph.
    pub fn name(&self) -> &str {
        self.prefix.rsplit('.').next().unwrap_or("")
    }

    /// The checkpoint key of `name` in this module: `prefix.name` (`name` at the root).
    pub fn key(&self, name: impl Display) -> String {
        join(&self.prefix, &name.to_string())
    }

    /// Reads parameter `name` with the given shape into a graph weight named by its key (a
    /// placeholder if the key is absent or mis-shaped: the reader records it).
    pub fn get(&mut self, name: &str, dims: &[usize]) -> Result<Value, GraphError> {
        let key = self.key(name);
        let data = self.reader.read(&key, dims);
        self.graph.weight_or_placeholder(&key, dims, data)
    }

    /// Reads parameter `name` as raw data, for parameters folded or rearranged at load
    /// ([`WeightReader::read`]: `None`, with the problem recorded, if absent or mis-shaped).
    pub fn read(&mut self, name: &str, dims: &[usize]) -> Option<Vec<f32>> {
        let key = self.key(name);
        self.reader.read(&key, dims)
    }

    /// A graph weight named by the key of `name` from data computed at load (a placeholder
    /// for `None`, see [`Graph::weight_or_placeholder`]).
    pub fn weight_or_placeholder(
        &mut self,
        name: &str,
        dims: &[usize],
        data: Option<Vec<f32>>,
    ) -> Result<Value, GraphError> {
        let key = self.key(name);
        self.graph.weight_or_placeholder(&key, dims, data)
    }

    /// Marks the keys that start with [`key(start)`](Self::key) as deliberately unused
    /// (`"head."` in module `backbone`: every `backbone.head.…`, a classifier); see
    /// [`WeightReader::ignore_prefix`].
    pub fn ignore_prefix(&mut self, start: &str) {
        let start = self.key(start);
        self.reader.ignore_prefix(&start);
    }

    /// Marks every key ending in `suffix`, in any module, as deliberately unused (e.g. batch
    /// norm's `num_batches_tracked`); see [`WeightReader::ignore_suffix`].
    pub fn ignore_suffix(&mut self, suffix: &str) {
        self.reader.ignore_suffix(suffix);
    }

    /// The graph, to add nodes while loading (named under this scope).
    pub fn graph(&mut self) -> &mut Graph {
        &mut *self.graph
    }

    /// The reader, for what the scope does not wrap (keys given in full).
    pub fn reader(&mut self) -> &mut WeightReader<'r> {
        &mut *self.reader
    }

    /// The reader and the graph at once, for loaders that take both.
    pub fn parts(&mut self) -> (&mut WeightReader<'r>, &mut Graph) {
        (&mut *self.reader, &mut *self.graph)
    }
}

impl Drop for WeightScope<'_, '_> {
    /// Leaves the graph scope [`WeightScope::pp`] entered (and any a caller left inside it).
    fn drop(&mut self) {
        if let Some(depth) = self.restore {
            self.graph.truncate_scope(depth);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{Linear, Mlp, MultiheadAttention, MultiheadAttentionConfig};
    use crate::weights::{WeightError, Weights};
    use crate::UnaryOp;

    /// Runs `f` on a root scope over `weights`; returns the reader's verdict.
    fn load_from(weights: &Weights, f: impl FnOnce(WeightScope<'_, '_>)) -> Result<(), WeightError> {
        let mut r = WeightReader::new(weights, "t");
        let mut g = Graph::new();
        f(WeightScope::new(&mut r, &mut g));
        r.finish()
    }

    /// The keys `f` asked for, against empty weights.
    fn keys_read(f: impl FnOnce(WeightScope<'_, '_>)) -> Vec<String> {
        match load_from(&Weights::from_f32(Vec::new()).unwrap(), f) {
            Ok(()) => Vec::new(),
            Err(WeightError::Mismatch { missing, .. }) => missing,
            Err(other) => panic!("expected a mismatch, got {other:?}"),
        }
    }

    /// The node name a shape error gets at the graph's current scope.
    fn node_here(g: &mut Graph) -> String {
        let a = g.input(&format!("probe{}", g.values.len()), &[2, 3]).unwrap();
        match g.matmul(a, a) {
            Err(GraphError::Shape { node, .. }) => node,
            other => panic!("expected a shape error, got {other:?}"),
        }
    }

    #[test]
    fn nested_names_build_keys() {
        let keys = keys_read(|mut w| {
            assert_eq!((w.prefix(), w.name(), w.key("w")), ("", "", "w".to_string()));
            let mut blocks = w.pp("blocks");
            let mut b3 = blocks.pp(3);
            assert_eq!(b3.key("norm1.weight"), "blocks.3.norm1.weight");
            let same = b3.pp("");
            assert_eq!((same.prefix(), same.name()), ("blocks.3", "3"));
            drop(same);
            let mut attn = b3.pp("attn");
            let mut out = attn.pp("to_out.0");
            assert_eq!((out.prefix(), out.name()), ("blocks.3.attn.to_out.0", "0"));
            assert_eq!(out.key(""), "blocks.3.attn.to_out.0");
            let v = out.get("weight", &[4, 2]).unwrap();
            assert_eq!(out.graph().shape(v), &[4, 2]);
            drop(out);
            drop(attn);
            drop(b3);
            drop(blocks);
            assert_eq!(w.pp("").pp(0).key(7), "0.7");
        });
        assert_eq!(keys, ["blocks.3.attn.to_out.0.weight"]);
    }

    #[test]
    fn the_graph_scope_follows_the_keys_and_is_left_on_drop() {
        keys_read(|mut w| {
            w.graph().push_scope("outer");
            // A scope at the same module (as the root) leaves the caller's own scope alone.
            let mut here = w.by_ref();
            assert_eq!(node_here(here.graph()), "outer.matmul");
            let mut blocks = here.pp("blocks");
            let mut b = blocks.pp(3);
            assert_eq!(node_here(b.graph()), "outer.blocks.3.matmul");
            {
                let mut c = b.pp("to_out.0");
                // Left unbalanced inside the child: dropping the child leaves it too.
                c.graph().push_scope("stray");
                assert_eq!(node_here(c.graph()), "outer.blocks.3.to_out.0.stray.matmul");
            }
            assert_eq!(node_here(b.graph()), "outer.blocks.3.matmul");
            let mut empty_name = b.pp("");
            assert_eq!(node_here(empty_name.graph()), "outer.blocks.3.matmul");
            drop(empty_name);
            drop(b);
            assert_eq!(node_here(blocks.graph()), "outer.blocks.matmul");
            drop(blocks);
            drop(here);
            assert_eq!(w.graph().scope_depth(), 1);
        });
    }

    #[test]
    fn a_loader_failing_inside_a_child_leaves_the_scope_balanced() {
        keys_read(|mut w| {
            let cfg = MultiheadAttentionConfig::new(6, 4);
            let err = MultiheadAttention::load(w.pp("fusion").pp("attn"), cfg).unwrap_err();
            assert!(
                matches!(&err, GraphError::Shape { node, .. } if node == "fusion.attn.MultiheadAttention"),
                "{err}"
            );
            assert_eq!(w.graph().scope_depth(), 0);
        });
    }

    #[test]
    fn scoped_is_balanced_after_an_error() {
        let mut g = Graph::new();
        let a = g.input("a", &[2, 3]).unwrap();
        let result: Result<Value, GraphError> = g.scoped("blocks.0", |g| {
            g.push_scope("left_open");
            let y = g.scoped("mlp", |g| g.matmul(a, a))?;
            Ok(y)
        });
        assert!(matches!(result, Err(GraphError::Shape { ref node, .. }) if node == "blocks.0.left_open.mlp.matmul"));
        assert_eq!(g.scope_depth(), 0);
        let y = g.scoped(format_args!("layer{}", 1), |g| g.relu(a)).unwrap();
        assert_eq!(g.shape(y), &[2, 3]);
        assert_eq!(g.scoped("", |g| g.scope_depth()), 0);
        assert_eq!(node_here(&mut g), "matmul");
    }

    #[test]
    fn a_weight_error_names_the_key_once() {
        keys_read(|mut w| {
            let mut blocks = w.pp("backbone.blocks");
            let mut b = blocks.pp(0);
            let huge = [1 << 20, 1 << 20];
            let node = |e: GraphError| match e {
                GraphError::Tensor { node, .. } => node,
                other => panic!("expected a tensor error, got {other:?}"),
            };
            assert_eq!(node(b.get("weight", &huge).unwrap_err()), "backbone.blocks.0.weight");
            // A constant whose name does not carry the path is named under it.
            let padding = b.graph().weight_or_placeholder("padding", &huge, None).unwrap_err();
            assert_eq!(node(padding), "backbone.blocks.0.padding");
            let other = b.graph().weight_or_placeholder("backbone.blocksx", &huge, None);
            assert_eq!(node(other.unwrap_err()), "backbone.blocks.0.backbone.blocksx");
        });
    }

    #[test]
    fn every_missing_unexpected_and_mis_shaped_key_is_reported() {
        let weights = Weights::from_f32(vec![
            ("enc.fc1.weight".into(), vec![8, 4], vec![0.0; 32]),
            ("enc.fc2.weight".into(), vec![4, 9], vec![0.0; 36]),
            ("enc.fc2.bias".into(), vec![4], vec![0.0; 4]),
            ("enc.extra".into(), vec![1], vec![0.0]),
        ])
        .unwrap();
        let verdict = load_from(&weights, |mut w| {
            let mut enc = w.pp("enc");
            Mlp::load(enc.by_ref(), 4, 8, UnaryOp::Gelu).unwrap();
            Linear::load(enc.pp("head"), 4, 2, true).unwrap();
        });
        let Err(WeightError::Mismatch {
            missing,
            unexpected,
            shapes,
            ..
        }) = verdict
        else {
            panic!("expected a mismatch, got {verdict:?}");
        };
        assert_eq!(missing, ["enc.fc1.bias", "enc.head.weight", "enc.head.bias"]);
        assert_eq!(unexpected, ["enc.extra"]);
        assert_eq!(shapes.len(), 1);
        assert_eq!(
            (shapes[0].name.as_str(), &shapes[0].found[..]),
            ("enc.fc2.weight", &[4, 9][..])
        );
    }
}
