//! Planning a graph's memory without a device: which nodes run (those some output depends on,
//! in builder order, which is topological), which values they touch, and which intermediate
//! buffer each node's output lives in. An intermediate buffer freed after its last reader is
//! reused by a later value of the same or smaller size (best fit); a node's output is placed
//! before its inputs are released, so no dispatch binds one buffer read-only and read-write.

use crate::graph::{Graph, Value, ValueKind};

use super::ExecError;

/// Where every value of a graph lives.
#[derive(Debug, Default)]
pub(crate) struct Plan {
    /// Scheduled nodes, in order.
    pub schedule: Vec<usize>,
    /// Storage roots the outputs depend on (inputs, weights and node outputs).
    pub used: Vec<bool>,
    /// Sizes in bytes of the pooled intermediate buffers.
    pub pool: Vec<u64>,
    /// The pooled buffer of each node output that is not a graph output.
    pub pool_of: Vec<Option<usize>>,
    /// Bytes the pooled values would take with a buffer each.
    pub bytes_without_reuse: u64,
}

/// Bytes of `v` (its own shape, not its storage root's).
pub(crate) fn bytes_of(graph: &Graph, v: Value) -> u64 {
    let info = &graph.values[v.0];
    (info.shape.numel() * info.dtype.size()) as u64
}

/// Plans `graph` for a device that binds at most `bind_limit` bytes per buffer (`limit_name`
/// names that limit in the error).
pub(crate) fn plan(graph: &Graph, bind_limit: u64, limit_name: &'static str) -> Result<Plan, ExecError> {
    if graph.outputs.is_empty() {
        return Err(ExecError::NoOutputs);
    }
    let nv = graph.values.len();
    let root = |v: Value| graph.storage_of(v).0;

    let mut needed = vec![false; graph.nodes.len()];
    let mut stack: Vec<Value> = graph.outputs.iter().map(|(_, v)| *v).collect();
    let mut used = vec![false; nv];
    while let Some(v) = stack.pop() {
        let r = root(v);
        if std::mem::replace(&mut used[r.0], true) {
            continue;
        }
        if let ValueKind::Node(id) = graph.values[r.0].kind {
            needed[id] = true;
            stack.extend(graph.nodes[id].inputs.iter().copied());
        }
    }
    let schedule: Vec<usize> = (0..graph.nodes.len()).filter(|&i| needed[i]).collect();

    let missing: Vec<String> = (0..nv)
        .filter(|&i| used[i])
        .filter_map(|i| match &graph.values[i].kind {
            ValueKind::MissingWeight(n) => Some(n.clone()),
            _ => None,
        })
        .collect();
    if !missing.is_empty() {
        return Err(ExecError::MissingWeights(missing));
    }
    for i in (0..nv).filter(|&i| used[i]) {
        let bytes = bytes_of(graph, Value(i));
        if bytes > bind_limit {
            return Err(ExecError::TooLarge {
                tensor: graph.values[i].name.clone(),
                bytes,
                limit: bind_limit,
                limit_name,
            });
        }
    }

    // Liveness of intermediate roots: the last schedule position that reads each.
    let mut last_use = vec![0usize; nv];
    for (pos, &n) in schedule.iter().enumerate() {
        for &inp in &graph.nodes[n].inputs {
            let r = root(inp);
            last_use[r.0] = last_use[r.0].max(pos);
        }
    }
    let mut is_output = vec![false; nv];
    for (_, v) in &graph.outputs {
        is_output[root(*v).0] = true;
    }
    let mut plan = Plan {
        schedule,
        used,
        pool_of: vec![None; nv],
        ..Default::default()
    };
    let mut free: Vec<usize> = Vec::new();
    let mut release_at: Vec<Vec<usize>> = vec![Vec::new(); plan.schedule.len()];
    for (pos, &n) in plan.schedule.iter().enumerate() {
        let out = graph.nodes[n].output;
        if !is_output[out.0] {
            let bytes = bytes_of(graph, out);
            plan.bytes_without_reuse += bytes;
            // Best fit among free buffers at least this large.
            let pick = free
                .iter()
                .enumerate()
                .filter(|(_, &p)| plan.pool[p] >= bytes)
                .min_by_key(|(_, &p)| plan.pool[p])
                .map(|(i, _)| i);
            let p = match pick {
                Some(i) => free.swap_remove(i),
                None => {
                    plan.pool.push(bytes);
                    plan.pool.len() - 1
                }
            };
            plan.pool_of[out.0] = Some(p);
            // A value nobody reads (kept only for its views' sake) dies right after its node.
            release_at[last_use[out.0].max(pos)].push(out.0);
        }
        for &v in &release_at[pos] {
            if let Some(p) = plan.pool_of[v] {
                free.push(p);
            }
        }
    }
    Ok(plan)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::UnaryOp;

    const LIMIT: u64 = 1 << 20;

    fn chain(g: &mut Graph, x: Value, n: usize) -> Value {
        (0..n).fold(x, |v, _| g.activation(v, UnaryOp::Relu).unwrap())
    }

    #[test]
    fn unused_nodes_are_dropped_and_order_kept() {
        let mut g = Graph::new();
        let x = g.input("x", &[4]).unwrap();
        let a = g.relu(x).unwrap();
        let _dead = g.gelu(x).unwrap();
        let b = g.relu(a).unwrap();
        g.output("b", b).unwrap();
        let p = plan(&g, LIMIT, "limit").unwrap();
        assert_eq!(p.schedule, vec![0, 2]);
        assert!(p.used[x.0] && !p.used[_dead.0]);
    }

    #[test]
    fn a_chain_reuses_two_buffers() {
        let mut g = Graph::new();
        let x = g.input("x", &[256]).unwrap();
        let y = chain(&mut g, x, 10);
        g.output("y", y).unwrap();
        let p = plan(&g, LIMIT, "limit").unwrap();
        // Nine pooled intermediates (the last is the output) ping-pong between two buffers.
        assert_eq!(p.pool, vec![1024, 1024]);
        assert_eq!(p.bytes_without_reuse, 9 * 1024);
        assert!(p.pool_of[y.0].is_none());
        // No node writes the buffer it reads.
        for &n in &p.schedule {
            let node = &g.nodes[n];
            if let Some(o) = p.pool_of[node.output.0] {
                assert!(node.inputs.iter().all(|i| p.pool_of[i.0] != Some(o)));
            }
        }
    }

    #[test]
    fn a_smaller_value_takes_a_freed_larger_buffer() {
        let mut g = Graph::new();
        let x = g.input("x", &[64]).unwrap();
        let big = g.expand(x, &[4, 64]).unwrap();
        let big = g.relu(big).unwrap();
        let s = g.reduce(crate::graph::ReduceOp::Sum, big, 0, false).unwrap();
        let s = g.relu(s).unwrap();
        let s = g.relu(s).unwrap();
        g.output("s", s).unwrap();
        let p = plan(&g, LIMIT, "limit").unwrap();
        let total: u64 = p.pool.iter().sum();
        assert!(
            total < p.bytes_without_reuse,
            "{:?} vs {}",
            p.pool,
            p.bytes_without_reuse
        );
    }

    #[test]
    fn sizes_and_missing_weights_are_refused() {
        let mut g = Graph::new();
        let x = g.input("x", &[1024]).unwrap();
        let y = g.relu(x).unwrap();
        g.output("y", y).unwrap();
        assert!(matches!(
            plan(&g, 1000, "max_storage_buffer_binding_size"),
            Err(ExecError::TooLarge {
                bytes: 4096,
                limit: 1000,
                ..
            })
        ));
        let mut g = Graph::new();
        assert!(matches!(plan(&g, LIMIT, "limit"), Err(ExecError::NoOutputs)));
        let x = g.input("x", &[2]).unwrap();
        let w = g.weight_or_placeholder("w", &[2], None).unwrap();
        let y = g.add(x, w).unwrap();
        g.output("y", y).unwrap();
        match plan(&g, LIMIT, "limit") {
            Err(ExecError::MissingWeights(names)) => assert_eq!(names, vec!["w".to_string()]),
            other => panic!("{other:?}"),
        }
    }
}
