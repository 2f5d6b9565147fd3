//! What the WGSL itself states about an entry point (its workgroup size and the workgroup
//! memory it uses), read once per process with naga, so the Rust side never restates it and a
//! shader edit cannot leave a stale copy behind.

use std::collections::HashMap;
use std::sync::OnceLock;

use naga::valid::{Capabilities, ValidationFlags, Validator};
use naga::{AddressSpace, Expression, Literal};

use super::{shader_source, SHADER_FILES};

/// One entry point's facts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct EntryFacts {
    /// Invocations per workgroup along x: the `@workgroup_size` literal, or the default of the
    /// override it names (a pipeline constant may replace it, as farthest-point sampling's
    /// `WG` does).
    pub workgroup_size: u32,
    /// Bytes of the `var<workgroup>` globals this entry point uses.
    pub workgroup_bytes: u32,
}

/// The facts of `entry` in `file`.
///
/// # Panics
/// If the engine's own shader does not parse or has no such entry point: a build defect that
/// `tests/shaders.rs` and `tests/kernel_reflection.rs` catch for every kernel.
pub(crate) fn entry_facts(file: &'static str, entry: &'static str) -> EntryFacts {
    static FACTS: OnceLock<HashMap<(&'static str, String), EntryFacts>> = OnceLock::new();
    let facts = FACTS.get_or_init(|| SHADER_FILES.iter().flat_map(|(name, _)| file_facts(name)).collect());
    *facts
        .get(&(file, entry.to_string()))
        .unwrap_or_else(|| panic!("{file} has no entry point {entry} (see tests/kernel_reflection.rs)"))
}

fn file_facts(file: &'static str) -> Vec<((&'static str, String), EntryFacts)> {
    let source = shader_source(file);
    let module =
        naga::front::wgsl::parse_str(&source).unwrap_or_else(|e| panic!("{file}: {}", e.emit_to_string(&source)));
    if module.entry_points.is_empty() {
        return Vec::new(); // a library (common.wgsl): only ever appended to kernels
    }
    let info = Validator::new(ValidationFlags::all(), Capabilities::all())
        .validate(&module)
        .unwrap_or_else(|e| panic!("{file}: {}", e.emit_to_string(&source)));
    let gctx = module.to_ctx();
    module
        .entry_points
        .iter()
        .enumerate()
        .map(|(i, ep)| {
            let workgroup_size = match ep.workgroup_size_overrides.and_then(|o| o[0]) {
                None => ep.workgroup_size[0],
                Some(e) => override_default(&module, e)
                    .unwrap_or_else(|| panic!("{file}:{}: a workgroup size override needs a u32 default", ep.name)),
            };
            let uses = info.get_entry_point(i);
            let workgroup_bytes = module
                .global_variables
                .iter()
                .filter(|(h, v)| v.space == AddressSpace::WorkGroup && !uses[*h].is_empty())
                .map(|(_, v)| module.types[v.ty].inner.size(gctx))
                .sum();
            (
                (file, ep.name.clone()),
                EntryFacts {
                    workgroup_size,
                    workgroup_bytes,
                },
            )
        })
        .collect()
}

fn override_default(module: &naga::Module, e: naga::Handle<Expression>) -> Option<u32> {
    let Expression::Override(o) = module.global_expressions[e] else {
        return None;
    };
    match module.overrides[o].init.map(|i| &module.global_expressions[i]) {
        Some(Expression::Literal(Literal::U32(v))) => Some(*v),
        _ => None,
    }
}
