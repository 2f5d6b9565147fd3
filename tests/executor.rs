//! Executor behaviour on the real adapter: buffer reuse, repeated runs, non-blocking runs,
//! embedding on a caller's device, limits and typed errors.

mod common;

use std::collections::HashMap;
use std::sync::Arc;

use posefuse::engine::{
    CompileOptions, CompiledGraph, ExecError, Gpu, Graph, GraphError, Tensor, TensorError, Weights,
};
use posefuse::models;

fn vit_graph(depth: usize) -> Graph {
    let config = serde_json::json!({"img_size": [64, 48], "patch_size": 16, "embed_dim": 32, "depth": depth, "num_heads": 4, "mlp_ratio": 4.0, "qkv_bias": true, "class_token": true});
    let inputs = HashMap::from([("image".to_string(), vec![1, 3, 64, 48])]);
    let specs = models::expected_weights("vit", &config, &inputs, None).unwrap();
    let weights = Weights::seeded(&specs, 1).unwrap();
    models::build("vit", &config, &weights, &inputs).unwrap()
}

fn image() -> Vec<f32> {
    (0..3 * 64 * 48)
        .map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0)
        .collect()
}

#[test]
fn buffer_reuse_strictly_lowers_peak_memory_of_a_12_block_vit() {
    let gpu = common::gpu();
    let c = CompiledGraph::compile(&gpu, &vit_graph(12)).unwrap();
    let r = c.report();
    println!("{r}");
    assert!(
        r.peak_intermediate_bytes < r.intermediate_bytes_without_reuse / 4,
        "{r}"
    );
    assert!(r.intermediate_buffers < r.nodes / 4, "{r}");
    assert!(r.dispatches >= r.nodes);
    assert!(r.weight_bytes > 0);
}

#[test]
fn repeated_runs_are_identical_and_reuse_the_pipeline_cache() {
    let gpu = common::gpu();
    let g = vit_graph(2);
    let mut a = CompiledGraph::compile(&gpu, &g).unwrap();
    let pipelines = gpu.cached_pipelines();
    let mut b = CompiledGraph::compile(&gpu, &g).unwrap();
    assert_eq!(
        gpu.cached_pipelines(),
        pipelines,
        "a second compile of the same graph created pipelines"
    );
    let img = image();
    a.set_input("image", &img).unwrap();
    a.run().unwrap();
    let first = a.read_output("tokens").unwrap();
    a.run().unwrap();
    assert_eq!(a.read_output("tokens").unwrap(), first);
    b.run_with(&[("image", &img)]).unwrap();
    assert_eq!(b.read_output("tokens").unwrap(), first);
    assert!(first.iter().all(|v| v.is_finite()));
}

#[test]
fn non_blocking_submit_polls_until_ready_and_blocks_reruns_while_pending() {
    let gpu = common::gpu();
    let mut c = CompiledGraph::compile(&gpu, &vit_graph(2)).unwrap();
    c.set_input("image", &image()).unwrap();
    c.run().unwrap();
    let want = c.read_output("tokens").unwrap();
    let mut pending = c.submit(&["tokens"]).unwrap();
    assert!(matches!(c.run(), Err(ExecError::Busy)));
    let outputs = loop {
        match pending.try_take() {
            Ok(result) => break result.unwrap(),
            Err(p) => {
                pending = p;
                std::thread::yield_now();
            }
        }
    };
    assert_eq!(outputs.f32("tokens").unwrap(), want);
    c.run().unwrap();
    // Dropping an unfinished run releases the graph too.
    drop(c.submit(&["tokens"]).unwrap());
    c.run().unwrap();
    assert_eq!(c.read_output("tokens").unwrap(), want);
}

#[test]
fn compiled_graph_is_send_and_runs_on_another_thread() {
    fn assert_send<T: Send>() {}
    assert_send::<CompiledGraph>();
    assert_send::<Gpu>();
    let gpu = common::gpu();
    let mut c = CompiledGraph::compile(&gpu, &vit_graph(1)).unwrap();
    let img = image();
    let handle = std::thread::spawn(move || {
        c.run_with(&[("image", &img)]).unwrap();
        c.read_output("tokens").unwrap().len()
    });
    assert_eq!(handle.join().unwrap(), 13 * 32);
}

#[test]
fn runs_on_a_device_the_application_owns_and_exposes_output_buffers() {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
    let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
        .expect("no adapter: GPU tests cannot run");
    let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor::default())).unwrap();
    let (device, queue) = (Arc::new(device), Arc::new(queue));
    assert_eq!(
        Gpu::from_adapter_device(&adapter, device.clone(), queue.clone())
            .adapter()
            .name,
        adapter.get_info().name
    );
    let gpu = Gpu::from_device(device, queue);
    let mut g = Graph::new();
    let x = g.input("x", &[4, 3]).unwrap();
    let y = g.relu(x).unwrap();
    let y = g.reshape(y, &[12]).unwrap();
    g.output("y", y).unwrap();
    let mut c = CompiledGraph::compile(&gpu, &g).unwrap();
    let data: Vec<f32> = (0..12).map(|i| i as f32 - 6.0).collect();
    c.run_with(&[("x", &data)]).unwrap();
    let t: Tensor = c.output("y").unwrap();
    assert!(t.buffer().usage().contains(wgpu::BufferUsages::VERTEX));
    assert_eq!((t.offset(), t.size()), (0, 48));
    let got = t.download_blocking(&gpu).unwrap();
    assert_eq!(got, data.iter().map(|v| v.max(0.0)).collect::<Vec<_>>());
    assert_eq!(pollster::block_on(t.download(&gpu)).unwrap(), got);
}

#[test]
fn dispatches_beyond_65535_workgroups_are_folded() {
    let gpu = common::gpu();
    let n = 65535 * 256 + 1000;
    let mut g = Graph::new();
    let x = g.input("x", &[n]).unwrap();
    let y = g.activation(x, posefuse::engine::UnaryOp::Neg).unwrap();
    g.output("y", y).unwrap();
    let mut c = CompiledGraph::compile(&gpu, &g).unwrap();
    let data: Vec<f32> = (0..n).map(|i| (i % 977) as f32).collect();
    c.run_with(&[("x", &data)]).unwrap();
    let got = c.read_output("y").unwrap();
    for i in [0, 1, 255, 256, 65535 * 256 - 1, 65535 * 256, n - 1] {
        assert_eq!(got[i], -data[i], "element {i}");
    }
}

#[test]
fn a_tensor_larger_than_the_binding_limit_is_a_typed_error() {
    let gpu = common::gpu();
    let limit = gpu
        .limits()
        .max_storage_buffer_binding_size
        .min(gpu.limits().max_buffer_size);
    let n = (limit / 4 + 1024) as usize;
    let mut g = Graph::new();
    let x = g.input("huge", &[n]).unwrap();
    let y = g.relu(x).unwrap();
    g.output("y", y).unwrap();
    match CompiledGraph::compile(&gpu, &g) {
        Err(ExecError::TooLarge {
            tensor,
            bytes,
            limit: l,
            ..
        }) => {
            assert!(tensor == "relu" || tensor == "huge", "{tensor}");
            assert_eq!((bytes, l), (n as u64 * 4, limit));
        }
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("compiled a graph whose tensor cannot be bound"),
    }
}

#[test]
fn bad_inputs_and_names_are_typed_errors() {
    let gpu = common::gpu();
    let mut g = Graph::new();
    let x = g.input("x", &[2, 3]).unwrap();
    let y = g.relu(x).unwrap();
    g.output("y", y).unwrap();
    let mut c = CompiledGraph::compile(&gpu, &g).unwrap();
    assert!(matches!(c.run(), Err(ExecError::InputNotSet { .. })));
    assert!(matches!(
        c.set_input("x", &[1.0; 5]),
        Err(ExecError::InputMismatch { .. })
    ));
    assert!(matches!(
        c.set_input("nope", &[1.0; 6]),
        Err(ExecError::UnknownInput { .. })
    ));
    assert!(matches!(
        c.set_input_i32("x", &[1; 6]),
        Err(ExecError::InputMismatch { .. })
    ));
    c.set_input("x", &[f32::NAN, f32::INFINITY, -1.0, 0.0, 2.0, f32::NEG_INFINITY])
        .unwrap();
    c.run().unwrap();
    let got = c.read_output("y").unwrap();
    assert_eq!(&got[1..], &[f32::INFINITY, 0.0, 0.0, 2.0, 0.0]);
    assert!(matches!(c.read_output("z"), Err(ExecError::UnknownOutput { .. })));
    assert!(matches!(c.read_output_i32("y"), Err(ExecError::InputMismatch { .. })));
    assert!(matches!(
        CompiledGraph::compile(&gpu, &Graph::new()),
        Err(ExecError::NoOutputs)
    ));
}

#[test]
fn shape_errors_name_the_node_and_both_shapes() {
    let mut g = Graph::new();
    let a = g.input("a", &[2, 3]).unwrap();
    let b = g.input("b", &[4, 5]).unwrap();
    g.push_scope("blocks.0.mlp");
    let err = g.matmul(a, b).unwrap_err();
    assert!(
        matches!(&err, GraphError::Shape { node, what, expected, found }
            if node == "blocks.0.mlp.matmul" && what == "inner dimensions"
                && expected == "[2, 3] and a matching K" && found == "[4, 5]"),
        "{err:?}"
    );
    let err = g.add(a, b).unwrap_err();
    assert!(
        matches!(&err, GraphError::Shape { node, what, expected, found }
            if node == "blocks.0.mlp.add" && what == "broadcast" && expected == "[2, 3]" && found == "[4, 5]"),
        "{err:?}"
    );
    assert!(matches!(g.input("a", &[1]), Err(GraphError::DuplicateName { name, .. }) if name == "a"));
    assert!(matches!(
        g.input("z", &[1, 0]),
        Err(GraphError::Tensor {
            source: TensorError::Empty { .. },
            ..
        })
    ));
    assert!(matches!(
        g.input("z", &[1; 9]),
        Err(GraphError::Tensor {
            source: TensorError::Rank { found: 9, .. },
            ..
        })
    ));
    assert!(matches!(
        g.input("z", &[1 << 20, 1 << 20]),
        Err(GraphError::Tensor {
            source: TensorError::TooManyElements { .. },
            ..
        })
    ));
}

#[test]
fn missing_weights_cannot_be_compiled() {
    let gpu = common::gpu();
    let mut g = Graph::new();
    let x = g.input("x", &[2, 3]).unwrap();
    let w = g.weight_or_placeholder("fc.weight", &[4, 3], None).unwrap();
    let y = g.linear(x, w, None, posefuse::engine::UnaryOp::None).unwrap();
    g.output("y", y).unwrap();
    match CompiledGraph::compile(&gpu, &g) {
        Err(ExecError::MissingWeights(names)) => assert_eq!(names, vec!["fc.weight".to_string()]),
        other => panic!("expected MissingWeights, got {:?}", other.err()),
    }
}

#[test]
fn profiling_reports_a_time_per_node() {
    let gpu = common::gpu();
    let g = vit_graph(1);
    let mut c = CompiledGraph::compile_with(
        &gpu,
        &g,
        CompileOptions {
            profile: true,
            ..Default::default()
        },
    )
    .unwrap();
    c.run_with(&[("image", &image())]).unwrap();
    let timings = c.timings().unwrap();
    if gpu.supports_timestamps() {
        let t = timings.expect("timestamps supported but none recorded");
        assert_eq!(t.len(), c.report().nodes);
        assert!(t.iter().all(|n| !n.name.is_empty() && !n.op.is_empty()), "{t:?}");
        // Timestamps that advance: a run of a ViT block takes GPU time (a saturating
        // difference of broken timestamps would give 0 everywhere).
        let total: f64 = t.iter().map(|n| n.micros).sum();
        assert!(total > 0.0, "{t:?}");
    } else {
        assert!(timings.is_none());
    }
}

#[test]
fn long_sequences_switch_to_the_fused_attention_kernel() {
    let gpu = common::gpu();
    let build = |kernel: posefuse::engine::AttentionKernel| {
        let mut g = Graph::new();
        g.set_attention_kernel(kernel);
        let q = g.input("q", &[1, 8, 4096, 64]).unwrap();
        let k = g.input("k", &[1, 8, 4096, 64]).unwrap();
        let v = g.input("v", &[1, 8, 4096, 64]).unwrap();
        let o = g.scaled_dot_product_attention(q, k, v, None, None).unwrap();
        g.output("o", o).unwrap();
        CompiledGraph::compile(&gpu, &g)
    };
    // 8 heads x 4096 x 4096 scores = 512 MiB: beyond one binding on most devices.
    let auto = build(posefuse::engine::AttentionKernel::Auto).unwrap();
    // One dispatch per range of keys the loop bound allows (bounds.rs).
    let per_dispatch = posefuse::engine::bounds::flash_keys_per_dispatch(64, 64);
    assert_eq!(auto.report().dispatches, 4096usize.div_ceil(per_dispatch));
    // Only the (max, sum) carried per query row: O(N), never the O(N²) scores.
    assert_eq!(
        auto.report().peak_intermediate_bytes,
        8 * 4096 * 2 * 4,
        "the fused kernel must not materialise scores"
    );
    if gpu.limits().max_storage_buffer_binding_size < 512 << 20 {
        assert!(matches!(
            build(posefuse::engine::AttentionKernel::TwoPass),
            Err(ExecError::TooLarge { .. })
        ));
    }
    let mut short = Graph::new();
    let q = short.input("q", &[1, 8, 192, 64]).unwrap();
    let o = short.scaled_dot_product_attention(q, q, q, None, None).unwrap();
    short.output("o", o).unwrap();
    assert_eq!(
        CompiledGraph::compile(&gpu, &short).unwrap().report().dispatches,
        3,
        "short sequences use the two-pass path"
    );
    let mut one_key = Graph::new();
    let q = one_key.input("q", &[1, 8, 192, 64]).unwrap();
    let kv = one_key.input("kv", &[1, 8, 1, 64]).unwrap();
    let o = one_key.scaled_dot_product_attention(q, kv, kv, None, None).unwrap();
    one_key.output("o", o).unwrap();
    assert_eq!(
        CompiledGraph::compile(&gpu, &one_key).unwrap().report().dispatches,
        1,
        "one key uses the fused kernel"
    );
}

/// `Gpu::downloads` counts every host read-back started through the device (what the viewer
/// checks its frame path against): one per output read, none for a run that reads nothing.
#[test]
fn host_downloads_are_counted() {
    let gpu = Gpu::new().expect("no GPU adapter");
    let mut g = Graph::new();
    let x = g.input("x", &[4]).unwrap();
    let y = g.relu(x).unwrap();
    let z = g.sigmoid(x).unwrap();
    g.output("y", y).unwrap();
    g.output("z", z).unwrap();
    let mut c = CompiledGraph::compile(&gpu, &g).unwrap();
    c.set_input("x", &[-1.0, 0.0, 1.0, 2.0]).unwrap();
    assert_eq!(gpu.downloads(), 0);
    c.run().unwrap();
    assert_eq!(gpu.downloads(), 0, "a run reads nothing back");
    assert_eq!(c.read_output("y").unwrap(), vec![0.0, 0.0, 1.0, 2.0]);
    assert_eq!(gpu.downloads(), 1);
    c.run_and_read(&["y", "z"]).unwrap();
    assert_eq!(gpu.downloads(), 3, "one per output read");
    assert_eq!(gpu.clone().downloads(), 3, "clones share the count");
}
