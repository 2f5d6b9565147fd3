//! Reports: the JSON records (each with a `schema`), the profile as text, JSON and a Chrome
//! trace, timing statistics, the adapter and the memory report.

use std::time::Instant;

use posefuse::engine::{stage_times, CompileOptions, CompiledGraph, Gpu, MemoryReport, NodeTiming};
use posefuse::output::OutputSet;
use serde_json::{json, Value};

use super::args::ProfileArgs;
use super::error::{CliError, Result};

/// A record of kind `kind` (`run`, `eval`, ...): `{"schema": "posefuse.KIND/1"}`, to which
/// the command adds its fields. The version changes when a field changes meaning or goes
/// away; added fields keep it.
pub fn record(kind: &str) -> Value {
    json!({ "schema": format!("posefuse.{kind}/1") })
}

/// The adapter a command ran on.
pub fn adapter_json(gpu: &Gpu) -> Value {
    let a = gpu.adapter();
    json!({
        "name": a.name,
        "driver": a.driver,
        "backend": a.backend,
        "device_type": a.device_type,
        "subgroup_size": a.subgroup_size.map(|(lo, hi)| vec![lo, hi]),
        "timestamps": gpu.supports_timestamps(),
    })
}

/// `adapter: NAME (BACKEND)`.
pub fn adapter_line(gpu: &Gpu) -> String {
    format!("adapter: {} ({})", gpu.adapter().name, gpu.adapter().backend)
}

/// The executor's memory report, in bytes.
pub fn memory_json(m: &MemoryReport) -> Value {
    json!({
        "nodes": m.nodes,
        "dispatches": m.dispatches,
        "intermediate_bytes_without_reuse": m.intermediate_bytes_without_reuse,
        "peak_intermediate_bytes": m.peak_intermediate_bytes,
        "intermediate_buffers": m.intermediate_buffers,
        "weight_bytes": m.weight_bytes,
        "input_bytes": m.input_bytes,
        "output_bytes": m.output_bytes,
    })
}

/// Milliseconds since `t`.
pub fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Wall times of repeated runs, in milliseconds.
pub struct Timings(pub Vec<f64>);

impl Timings {
    fn sorted(&self) -> Vec<f64> {
        let mut v = self.0.clone();
        v.sort_by(f64::total_cmp);
        v
    }

    /// The median (the upper one of an even count); NaN without runs.
    pub fn median(&self) -> f64 {
        let v = self.sorted();
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    }

    /// The fastest run; NaN without runs.
    pub fn min(&self) -> f64 {
        self.sorted().first().copied().unwrap_or(f64::NAN)
    }

    /// `{"runs", "median_ms", "min_ms", "max_ms", "mean_ms", "times_ms"}`.
    pub fn to_json(&self) -> Value {
        let v = self.sorted();
        let n = v.len();
        json!({
            "runs": n,
            "median_ms": v.get(n / 2),
            "min_ms": v.first(),
            "max_ms": v.last(),
            "mean_ms": (n > 0).then(|| v.iter().sum::<f64>() / n as f64),
            "times_ms": self.0,
        })
    }
}

/// Per-node GPU times of one warm run.
pub struct Profile {
    /// Nodes with dispatches, in dispatch order.
    pub nodes: Vec<NodeTiming>,
}

/// How many of the slowest nodes the reports list.
const SLOWEST: usize = 30;

impl Profile {
    /// The timings of the last run of `c` (compiled with profiling); `None` when the adapter
    /// has no timestamp queries.
    pub fn read(c: &mut CompiledGraph) -> Result<Option<Profile>> {
        Ok(c.timings()?.map(|nodes| Profile { nodes }))
    }

    fn total(&self) -> f64 {
        self.nodes.iter().map(|n| n.micros).sum()
    }

    /// (op, microseconds, nodes), slowest first.
    fn by_op(&self) -> Vec<(&'static str, f64, usize)> {
        let mut by_op: Vec<(&str, f64, usize)> = Vec::new();
        for n in &self.nodes {
            match by_op.iter_mut().find(|(op, _, _)| *op == n.op) {
                Some(e) => {
                    e.1 += n.micros;
                    e.2 += 1;
                }
                None => by_op.push((n.op, n.micros, 1)),
            }
        }
        by_op.sort_by(|a, b| b.1.total_cmp(&a.1));
        by_op
    }

    fn slowest(&self) -> Vec<&NodeTiming> {
        let mut t: Vec<&NodeTiming> = self.nodes.iter().collect();
        t.sort_by(|a, b| b.micros.total_cmp(&a.micros));
        t.truncate(SLOWEST);
        t
    }

    /// The report for people: per op, per stage, the slowest nodes.
    pub fn text(&self) -> String {
        let total = self.total();
        let share = |us: f64| 100.0 * us / total.max(1e-9);
        let mut s = format!(
            "profile: {} nodes, {:.3} ms GPU total\n",
            self.nodes.len(),
            total / 1000.0
        );
        for (op, us, count) in self.by_op() {
            s += &format!(
                "  {op:<12} {count:>4} nodes {:>10.3} ms  {:>5.1}%\n",
                us / 1000.0,
                share(us)
            );
        }
        s += "  by stage:\n";
        for (stage, us, count) in stage_times(&self.nodes) {
            s += &format!(
                "  {stage:<20} {count:>4} nodes {:>10.3} ms  {:>5.1}%\n",
                us / 1000.0,
                share(us)
            );
        }
        s += "  slowest nodes:\n";
        for n in self.slowest() {
            s += &format!(
                "  {:>10.1} us  {:>5.1}%  {:<12} {}\n",
                n.micros,
                share(n.micros),
                n.op,
                n.name
            );
        }
        s
    }

    /// The same as a JSON object (times in microseconds).
    pub fn to_json(&self) -> Value {
        json!({
            "nodes": self.nodes.len(),
            "gpu_total_us": self.total(),
            "by_op": self.by_op().iter().map(|(op, us, n)| json!({"op": op, "us": us, "nodes": n})).collect::<Vec<_>>(),
            "by_stage": stage_times(&self.nodes)
                .iter()
                .map(|(stage, us, n)| json!({"stage": stage, "us": us, "nodes": n}))
                .collect::<Vec<_>>(),
            "slowest": self
                .slowest()
                .iter()
                .map(|n| json!({"name": n.name, "op": n.op, "us": n.micros}))
                .collect::<Vec<_>>(),
        })
    }

    /// A Chrome trace (the trace-event JSON format of chrome://tracing and Perfetto): one
    /// complete (`"ph": "X"`) event per node on thread 2 at the GPU time it began and for as
    /// long as it ran (timestamp queries around each node's pass, relative to the first
    /// node's start, so the gaps between dispatches show), and one per stage on thread 1
    /// spanning each run of consecutive nodes of that stage, from its first node's start to its
    /// last node's end (the stage is the first component of the node's scope path, as
    /// `posefuse::engine::stage_times` sums them). Times in microseconds.
    pub fn chrome_trace(&self, command: &str, adapter: &str) -> Value {
        let totals = stage_times(&self.nodes);
        let mut events = Vec::with_capacity(self.nodes.len() + totals.len());
        // (stage, start, end, nodes) of each run of consecutive nodes of one stage.
        let mut runs: Vec<(&str, f64, f64, usize)> = Vec::new();
        let mut end = 0f64;
        for (i, n) in self.nodes.iter().enumerate() {
            let stage = n.name.split('.').next().unwrap_or("");
            let (ts, node_end) = (n.start_micros, n.start_micros + n.micros);
            events.push(json!({
                "name": n.name, "cat": "node", "ph": "X", "ts": ts, "dur": n.micros, "pid": 1, "tid": 2,
                "args": {"op": n.op, "stage": stage, "index": i},
            }));
            match runs.last_mut() {
                Some(r) if r.0 == stage => {
                    r.2 = r.2.max(node_end);
                    r.3 += 1;
                }
                _ => runs.push((stage, ts, node_end, 1)),
            }
            end = end.max(node_end);
        }
        for (stage, start, stop, nodes) in runs {
            let dur = stop - start;
            let (_, total, count) = totals
                .iter()
                .find(|(s, _, _)| s == stage)
                .expect("every stage is summed");
            events.push(json!({
                "name": stage, "cat": "stage", "ph": "X", "ts": start, "dur": dur, "pid": 1, "tid": 1,
                "args": {"nodes": nodes, "stage_nodes": count, "stage_total_us": total},
            }));
        }
        json!({
            "traceEvents": events,
            "displayTimeUnit": "ms",
            "otherData": {
                "schema": "posefuse.trace/1",
                "command": command,
                "adapter": adapter,
                "gpu_total_us": self.total(),
                "gpu_span_us": end,
                "threads": {"1": "stages", "2": "nodes"},
                "clock": "GPU timestamps around each node, relative to the first node's start",
            },
        })
    }
}

impl ProfileArgs {
    /// The compile options these flags ask for on `gpu`; `--trace` needs timestamp queries
    /// (exit 69 before anything compiles when the adapter has none).
    pub fn compile_options(&self, gpu: &Gpu) -> Result<CompileOptions> {
        if self.trace.is_some() && !gpu.supports_timestamps() {
            return Err(CliError::Adapter {
                adapter: gpu.adapter().name.clone(),
                problem: "has no timestamp queries, which --trace needs".into(),
            });
        }
        Ok(CompileOptions {
            profile: self.enabled(),
            ..Default::default()
        })
    }

    /// Stages the `--trace` file of `profile` (written with the command's other outputs).
    pub fn stage_trace(
        &self,
        files: &mut OutputSet,
        profile: Option<&Profile>,
        command: &str,
        gpu: &Gpu,
    ) -> Result<()> {
        if let (Some(path), Some(p)) = (&self.trace, profile) {
            files.stage(path, &trace_bytes(&p.chrome_trace(command, &gpu.adapter().name)))?;
        }
        Ok(())
    }

    /// The profile's lines of a text report, and the trace file written.
    pub fn text(&self, profile: Option<&Profile>) -> String {
        let mut s = match (profile, self.enabled()) {
            (Some(p), _) => p.text(),
            (None, true) => "profile: this adapter has no timestamp queries\n".into(),
            (None, false) => String::new(),
        };
        if let Some(t) = &self.trace {
            s += &format!("trace: {}\n", t.display());
        }
        s
    }

    /// The `profile` and `trace` fields of a JSON record.
    pub fn add_to(&self, record: &mut Value, profile: Option<&Profile>) {
        record["profile"] = profile.map(Profile::to_json).into();
        record["trace"] = self.trace.as_ref().map(|t| t.display().to_string()).into();
    }
}

/// Bytes of a Chrome trace file.
fn trace_bytes(trace: &Value) -> Vec<u8> {
    let mut bytes = serde_json::to_vec(trace).expect("a serde_json::Value always serialises");
    bytes.push(b'\n');
    bytes
}

/// The limits as a JSON object of numbers (every field of `wgpu::Limits`, read from its
/// `Debug` form so that none is left out).
pub fn limits_json(limits: &posefuse::engine::wgpu::Limits) -> Value {
    let text = format!("{limits:?}");
    let body = text
        .trim_start_matches("Limits")
        .trim()
        .trim_start_matches('{')
        .trim_end_matches('}');
    let mut out = serde_json::Map::new();
    for field in body.split(',') {
        if let Some((k, v)) = field.split_once(':') {
            let v = v.trim();
            let value = v.parse::<u64>().map(Value::from).unwrap_or_else(|_| Value::from(v));
            out.insert(k.trim().to_string(), value);
        }
    }
    Value::Object(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn node(name: &str, op: &'static str, start_micros: f64, micros: f64) -> NodeTiming {
        NodeTiming {
            name: name.into(),
            op,
            micros,
            start_micros,
        }
    }

    #[test]
    fn the_trace_has_one_event_per_node_and_per_stage_run() {
        let p = Profile {
            nodes: vec![
                node("backbone.a.matmul", "matmul", 0.0, 10.0),
                node("backbone.b.gelu", "gelu", 12.0, 5.0),
                node("head.fc.linear", "linear", 18.0, 2.0),
                node("backbone.c.add", "add", 21.0, 1.0),
            ],
        };
        let t = p.chrome_trace("run vit", "llvmpipe");
        let events = t["traceEvents"].as_array().unwrap();
        let of = |cat: &str| events.iter().filter(|e| e["cat"] == cat).collect::<Vec<_>>();
        let nodes = of("node");
        assert_eq!(nodes.len(), 4);
        assert_eq!(nodes[2]["ts"], 18.0);
        assert_eq!(nodes[2]["dur"], 2.0);
        let stages = of("stage");
        assert_eq!(stages.len(), 3, "backbone, head, backbone again");
        // From the first node's start to the last one's end, the 2 µs gap included.
        assert_eq!(
            (stages[0]["ts"].as_f64(), stages[0]["dur"].as_f64()),
            (Some(0.0), Some(17.0))
        );
        assert_eq!(t["otherData"]["gpu_total_us"], 18.0);
        assert_eq!(t["otherData"]["gpu_span_us"], 22.0);
        assert_eq!(stages[2]["args"]["stage_total_us"], 16.0);
        assert!(events.iter().all(|e| e["ph"] == "X" && e["pid"] == 1));
        assert_eq!(t["otherData"]["schema"], "posefuse.trace/1");
    }

    #[test]
    fn timings_statistics() {
        let t = Timings(vec![3.0, 1.0, 2.0, 10.0]);
        assert_eq!(t.median(), 3.0);
        assert_eq!(t.min(), 1.0);
        assert_eq!(t.to_json()["mean_ms"], 4.0);
        assert!(Timings(vec![]).median().is_nan());
    }

    #[test]
    fn limits_are_numbers() {
        let l = limits_json(&posefuse::engine::wgpu::Limits::default());
        assert!(l["max_storage_buffer_binding_size"].is_u64(), "{l}");
        assert!(l["max_compute_workgroups_per_dimension"].is_u64(), "{l}");
    }
}
