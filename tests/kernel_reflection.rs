//! Every kernel's Rust side against its WGSL, read by naga: the entry point exists, the
//! workgroup size and memory the engine reads from the WGSL (`kernels/reflect.rs`, the one
//! place they are stated) are what this independent reading finds, every binding the entry point uses is
//! declared with the same kind (uniform / read-only / read-write storage) and every other
//! declared binding exists in the module with that kind, and the parameter block (binding 0) has the
//! Rust struct's name, size and field names, offsets and sizes. A mismatch fails here rather
//! than as wrong numbers.

use naga::valid::{Capabilities, ValidationFlags, Validator};
use naga::{AddressSpace, Expression, Literal, StorageAccess, TypeInner};
use posefuse::engine::kernels::{kernel_specs, shader_source, BindingKind, KernelSpec, ParamField};

/// The binding kind of a global: its address space, and for handles (textures) its type.
fn kind_of(module: &naga::Module, var: &naga::GlobalVariable) -> Option<BindingKind> {
    match var.space {
        AddressSpace::Uniform => Some(BindingKind::Uniform),
        AddressSpace::Storage { access } if access.contains(StorageAccess::STORE) => Some(BindingKind::Write),
        AddressSpace::Storage { .. } => Some(BindingKind::Read),
        AddressSpace::Handle => match module.types[var.ty].inner {
            TypeInner::Image {
                dim: naga::ImageDimension::D2,
                arrayed: false,
                class:
                    naga::ImageClass::Sampled {
                        kind: naga::ScalarKind::Float,
                        multi: false,
                    },
            } => Some(BindingKind::Texture),
            _ => None,
        },
        _ => None,
    }
}

/// The problems of one kernel, empty when it matches.
fn check(spec: &KernelSpec) -> Vec<String> {
    let who = format!("{:?} ({}::{})", spec.id, spec.file, spec.entry);
    let source = shader_source(spec.file);
    let module = match naga::front::wgsl::parse_str(&source) {
        Ok(m) => m,
        Err(e) => return vec![format!("{who}: {}", e.emit_to_string(&source))],
    };
    let info = match Validator::new(ValidationFlags::all(), Capabilities::all()).validate(&module) {
        Ok(i) => i,
        Err(e) => return vec![format!("{who}: {}", e.emit_to_string(&source))],
    };
    let Some(index) = module.entry_points.iter().position(|e| e.name == spec.entry) else {
        return vec![format!("{who}: no such entry point")];
    };
    let ep = &module.entry_points[index];
    let mut problems = Vec::new();

    // Workgroup size: a literal, or an override whose default the engine dispatches with.
    let x = match ep.workgroup_size_overrides.and_then(|o| o[0]) {
        None => ep.workgroup_size[0],
        Some(e) => match module.global_expressions[e] {
            Expression::Override(o) => match module.overrides[o].init.map(|i| &module.global_expressions[i]) {
                Some(Expression::Literal(Literal::U32(v))) => *v,
                other => {
                    problems.push(format!(
                        "{who}: workgroup size override without a u32 default ({other:?})"
                    ));
                    0
                }
            },
            ref other => {
                problems.push(format!("{who}: unsupported workgroup size expression {other:?}"));
                0
            }
        },
    };
    if [x, ep.workgroup_size[1], ep.workgroup_size[2]] != [spec.workgroup_size, 1, 1] {
        problems.push(format!(
            "{who}: WGSL workgroup size ({x}, {}, {}), engine dispatches ({}, 1, 1)",
            ep.workgroup_size[1], ep.workgroup_size[2], spec.workgroup_size
        ));
    }

    let uses = info.get_entry_point(index);
    let wg_bytes: u32 = module
        .global_variables
        .iter()
        .filter(|(h, v)| v.space == AddressSpace::WorkGroup && !uses[*h].is_empty())
        .map(|(_, v)| module.types[v.ty].inner.size(module.to_ctx()))
        .sum();
    if wg_bytes != spec.workgroup_bytes {
        problems.push(format!(
            "{who}: uses {wg_bytes} bytes of workgroup memory, the engine checks {}",
            spec.workgroup_bytes
        ));
    }

    // Bindings. Entry points of one module may reuse a binding index for different globals,
    // so the globals that matter are the ones this entry point uses.
    let mut params_ty = None;
    let mut used_bindings = Vec::new();
    for (handle, var) in module.global_variables.iter() {
        let Some(binding) = &var.binding else { continue };
        if uses[handle].is_empty() {
            continue;
        }
        used_bindings.push(binding.binding);
        let kind = kind_of(&module, var);
        if binding.binding == 0 {
            params_ty = Some(var.ty);
        }
        match spec.bindings.iter().find(|(b, _)| *b == binding.binding) {
            Some((_, k)) if Some(*k) != kind => problems.push(format!(
                "{who}: binding {} ({:?}) is {kind:?} in WGSL, {k:?} in the engine",
                binding.binding, var.name
            )),
            None => problems.push(format!(
                "{who}: uses binding {} ({:?}) which the engine does not bind",
                binding.binding, var.name
            )),
            _ => {}
        }
    }
    // A declared binding the entry point does not use must still exist with its kind.
    for (b, k) in spec.bindings.iter().filter(|(b, _)| !used_bindings.contains(b)) {
        let present = module
            .global_variables
            .iter()
            .any(|(_, v)| v.binding.as_ref().is_some_and(|r| r.binding == *b) && kind_of(&module, v) == Some(*k));
        if !present {
            problems.push(format!(
                "{who}: the engine binds {b} as {k:?}, the module has no such binding"
            ));
        }
    }

    // The parameter block.
    let Some(ty) = params_ty else {
        problems.push(format!("{who}: no uniform parameter block at binding 0"));
        return problems;
    };
    let t = &module.types[ty];
    let TypeInner::Struct { members, span } = &t.inner else {
        problems.push(format!("{who}: binding 0 is not a struct"));
        return problems;
    };
    let p = &spec.params;
    if t.name.as_deref() != Some(p.name) {
        problems.push(format!("{who}: WGSL block {:?}, Rust {}", t.name, p.name));
    }
    if *span as usize != p.size {
        problems.push(format!("{who}: WGSL {} is {span} bytes, Rust {} bytes", p.name, p.size));
    }
    let wgsl: Vec<ParamField> = members
        .iter()
        .map(|m| ParamField {
            name: m.name.clone().map_or("", |n| Box::leak(n.into_boxed_str())),
            offset: m.offset as usize,
            size: module.types[m.ty].inner.size(module.to_ctx()) as usize,
        })
        .collect();
    if wgsl != p.fields {
        problems.push(format!("{who}: fields differ\n  WGSL {wgsl:?}\n  Rust {:?}", p.fields));
    }
    problems
}

#[test]
fn every_kernel_matches_its_wgsl() {
    let specs = kernel_specs();
    assert!(specs.len() >= 40, "{} kernels", specs.len());
    let problems: Vec<String> = specs.iter().flat_map(check).collect();
    assert!(
        problems.is_empty(),
        "{} problems:\n{}",
        problems.len(),
        problems.join("\n")
    );
}
