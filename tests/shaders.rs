//! Every `.wgsl` file parses and validates with naga (as the engine composes it), so a shader
//! error fails here with file and line before any pipeline is built.

use posefuse::engine::kernels::{shader_source, SHADER_FILES};

fn validate(name: &str, source: &str) -> Result<(), String> {
    let module = naga::front::wgsl::parse_str(source)
        .map_err(|e| format!("{name}: {}", e.emit_to_string_with_path(source, name)))?;
    naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
        .validate(&module)
        .map_err(|e| format!("{name}: {}", e.emit_to_string_with_path(source, name)))?;
    Ok(())
}

#[test]
fn every_shader_file_is_registered_and_valid() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut errors = Vec::new();
    let mut on_disk: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".wgsl"))
        .collect();
    on_disk.sort();
    for name in &on_disk {
        let own = std::fs::read_to_string(dir.join(name)).unwrap();
        if let Err(e) = validate(name, &own) {
            // Kernels that need a library validate only once it is appended.
            if !own.contains("// requires:") {
                errors.push(e);
            }
        }
    }
    for (name, _) in SHADER_FILES {
        if let Err(e) = validate(name, &shader_source(name)) {
            errors.push(e);
        }
    }
    let registered: Vec<&str> = SHADER_FILES.iter().map(|(n, _)| *n).collect();
    for name in &on_disk {
        if name != "fma_ceiling.wgsl" {
            assert!(
                registered.contains(&name.as_str()),
                "{name} is in shaders/ but not in kernels::SHADER_FILES"
            );
        }
    }
    assert!(errors.is_empty(), "{}", errors.join("\n"));
}
