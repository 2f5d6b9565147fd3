use super::*;

/// A graph of one 3 × 3 convolution on a (1, 6, 5, 2) input, `op` for its operator.
fn graph(op: &str) -> serde_json::Value {
    serde_json::json!({
        "format": FORMAT,
        "inputs": [0],
        "outputs": [3],
        "tensors": [
            {"index": 0, "name": "input_1", "shape": [1, 6, 5, 2], "dtype": "float32"},
            {"index": 1, "name": "w", "shape": [4, 3, 3, 2], "dtype": "float32", "constant": true},
            {"index": 2, "name": "b", "shape": [4], "dtype": "float32", "constant": true},
            {"index": 3, "name": "Identity", "shape": [1, 3, 3, 4], "dtype": "float32"},
        ],
        "operators": [{"index": 0, "op": op, "inputs": [0, 1, 2], "outputs": [3],
                       "options": {"padding": "SAME", "stride_h": 2, "stride_w": 2,
                                   "fused_activation_function": "RELU6"}}],
    })
}

#[test]
fn unsupported_operators_are_named_with_their_indices() {
    let mut g = graph("CONV_2D");
    g["operators"].as_array_mut().unwrap().push(serde_json::json!(
        {"index": 1, "op": "CUSTOM", "custom_code": "Landmarks2TransformMatrix", "inputs": [3], "outputs": [3]}));
    g["operators"].as_array_mut().unwrap().push(serde_json::json!(
        {"index": 2, "op": "GATHER_ND", "inputs": [3], "outputs": [3]}));
    match Config::from_json(&g) {
        Err(ModelError::Unsupported {
            model: "tflite",
            what,
            found,
            ..
        }) => {
            assert_eq!(what, "operators");
            assert_eq!(
                found,
                [
                    "CUSTOM \"Landmarks2TransformMatrix\" (operator 1)",
                    "GATHER_ND (operator 2)"
                ]
            );
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn graphs_are_checked_before_building() {
    assert!(Config::from_json(&graph("CONV_2D")).is_ok());
    let mut g = graph("CONV_2D");
    g["format"] = "posefuse.tflite/0".into();
    assert!(matches!(Config::from_json(&g), Err(ModelError::Config { what, .. }) if what == "format"));
    // An operator reading a tensor nothing wrote.
    let mut g = graph("CONV_2D");
    g["operators"][0]["inputs"][0] = 3.into();
    assert!(matches!(Config::from_json(&g), Err(ModelError::Config { what, .. }) if what.contains("input")));
    // An output written twice.
    let mut g = graph("CONV_2D");
    g["operators"][0]["outputs"][0] = 0.into();
    assert!(matches!(Config::from_json(&g), Err(ModelError::Config { what, .. }) if what.contains("output")));
    let cfg = Config::from_json(&graph("CONV_2D")).unwrap();
    assert_eq!(
        cfg.expected_weights(),
        [
            ("tensors.1".to_string(), vec![4, 3, 3, 2]),
            ("tensors.2".to_string(), vec![4])
        ]
    );
}

#[test]
fn a_wrong_input_shape_is_an_input_error() {
    let cfg = Config::from_json(&graph("CONV_2D")).unwrap();
    let w = Weights::seeded(&cfg.expected_weights(), 1).unwrap();
    let inputs = HashMap::from([("input_1".to_string(), vec![1, 6, 5, 3])]);
    match build_graph(&cfg, &w, &inputs, MemoryBudget::PORTABLE) {
        Err(ModelError::Input { name, found, .. }) => {
            assert_eq!((name.as_str(), found.as_str()), ("input_1", "[1, 6, 5, 3]"))
        }
        other => panic!("{:?}", other.err()),
    }
    let inputs = HashMap::from([("input_1".to_string(), vec![1, 6, 5, 2])]);
    build_graph(&cfg, &w, &inputs, MemoryBudget::PORTABLE).unwrap();
}
