//! The WGSL kernel registry: which file and entry point implement each kernel, its bindings,
//! and the specialisation (pipeline-overridable constants) a pipeline is cached under.

/// Every `.wgsl` file of the engine, as written (library files included).
pub const SHADER_FILES: &[(&str, &str)] = &[
    ("activation.wgsl", include_str!("../../shaders/activation.wgsl")),
    ("attention.wgsl", include_str!("../../shaders/attention.wgsl")),
    ("copy.wgsl", include_str!("../../shaders/copy.wgsl")),
    ("elementwise.wgsl", include_str!("../../shaders/elementwise.wgsl")),
    ("gather.wgsl", include_str!("../../shaders/gather.wgsl")),
    ("im2col.wgsl", include_str!("../../shaders/im2col.wgsl")),
    ("layer_norm.wgsl", include_str!("../../shaders/layer_norm.wgsl")),
    ("matmul.wgsl", include_str!("../../shaders/matmul.wgsl")),
    (
        "matmul_subgroups.wgsl",
        include_str!("../../shaders/matmul_subgroups.wgsl"),
    ),
    ("reduce.wgsl", include_str!("../../shaders/reduce.wgsl")),
    ("softmax.wgsl", include_str!("../../shaders/softmax.wgsl")),
];

/// The source the engine compiles for `file`: the file itself with the libraries named on its
/// `// requires: a.wgsl, b.wgsl` line appended after it, so line numbers of the kernel's own
/// code are unchanged in compiler messages.
pub fn shader_source(file: &str) -> String {
    let own = SHADER_FILES
        .iter()
        .find(|(n, _)| *n == file)
        .map(|(_, s)| *s)
        .unwrap_or("");
    let mut out = own.to_string();
    for line in own.lines() {
        if let Some(list) = line.trim().strip_prefix("// requires:") {
            for lib in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
                if let Some((_, src)) = SHADER_FILES.iter().find(|(n, _)| *n == lib) {
                    out.push('\n');
                    out.push_str(src);
                }
            }
        }
    }
    out
}

#[derive(Clone, Copy, Debug)]
pub(crate) enum BindingKind {
    Uniform,
    Read,
    Write,
}

pub(crate) struct Kernel {
    pub file: &'static str,
    pub entry: &'static str,
    /// (binding index, kind); binding 0 is always the uniform parameter block.
    pub bindings: &'static [(u32, BindingKind)],
    /// Workgroup memory the entry point declares, checked against the device limit.
    pub workgroup_bytes: u32,
}

use BindingKind::{Read, Uniform, Write};

const U_R_W: &[(u32, BindingKind)] = &[(0, Uniform), (1, Read), (2, Write)];
const U_RR_W: &[(u32, BindingKind)] = &[(0, Uniform), (1, Read), (2, Read), (3, Write)];
const U_RRRR_W: &[(u32, BindingKind)] = &[(0, Uniform), (1, Read), (2, Read), (3, Read), (4, Read), (5, Write)];
const U_RRR_W: &[(u32, BindingKind)] = &[(0, Uniform), (1, Read), (2, Read), (3, Read), (4, Write)];

/// Kernel entry points.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) enum KernelId {
    Unary,
    Binary,
    StridedCopy,
    Gather,
    Reduce,
    Argmax,
    Softmax,
    LayerNorm,
    Matmul,
    Im2col,
    FlashAttention,
    SoftmaxRows,
    MatmulTailRows,
    MatmulSubgroups,
    MatmulSharedB,
}

static KERNELS: &[Kernel] = &[
    Kernel {
        file: "elementwise.wgsl",
        entry: "unary",
        bindings: U_RR_W,
        workgroup_bytes: 0,
    },
    Kernel {
        file: "elementwise.wgsl",
        entry: "binary",
        bindings: U_RR_W,
        workgroup_bytes: 0,
    },
    Kernel {
        file: "copy.wgsl",
        entry: "strided_copy",
        bindings: U_R_W,
        workgroup_bytes: 0,
    },
    Kernel {
        file: "gather.wgsl",
        entry: "gather",
        bindings: U_RR_W,
        workgroup_bytes: 0,
    },
    Kernel {
        file: "reduce.wgsl",
        entry: "reduce",
        bindings: U_R_W,
        workgroup_bytes: 0,
    },
    Kernel {
        file: "reduce.wgsl",
        entry: "argmax",
        bindings: &[(0, Uniform), (1, Read), (3, Write)],
        workgroup_bytes: 0,
    },
    Kernel {
        file: "softmax.wgsl",
        entry: "softmax",
        bindings: U_RR_W,
        workgroup_bytes: 64 * 4,
    },
    Kernel {
        file: "layer_norm.wgsl",
        entry: "layer_norm",
        bindings: U_RRR_W,
        workgroup_bytes: 64 * 4,
    },
    Kernel {
        file: "matmul.wgsl",
        entry: "matmul",
        bindings: U_RRR_W,
        workgroup_bytes: 0,
    },
    Kernel {
        file: "im2col.wgsl",
        entry: "im2col",
        bindings: U_R_W,
        workgroup_bytes: 0,
    },
    Kernel {
        file: "attention.wgsl",
        entry: "flash_attention",
        bindings: U_RRRR_W,
        workgroup_bytes: 0,
    },
    Kernel {
        file: "softmax.wgsl",
        entry: "softmax_rows",
        bindings: U_RR_W,
        workgroup_bytes: 64 * 4,
    },
    Kernel {
        file: "matmul.wgsl",
        entry: "matmul_tail_rows",
        bindings: U_RRR_W,
        workgroup_bytes: 0,
    },
    Kernel {
        file: "matmul_subgroups.wgsl",
        entry: "matmul_subgroups",
        bindings: U_RRR_W,
        workgroup_bytes: 0,
    },
    Kernel {
        file: "matmul_subgroups.wgsl",
        entry: "matmul_bt_shared_b",
        bindings: U_RRR_W,
        workgroup_bytes: 0,
    },
];

impl KernelId {
    pub(crate) fn info(self) -> &'static Kernel {
        &KERNELS[self as usize]
    }

    /// Invocations per workgroup along x (all kernels are 1-D).
    pub(crate) fn workgroup_size(self) -> u32 {
        match self {
            KernelId::Softmax
            | KernelId::SoftmaxRows
            | KernelId::LayerNorm
            | KernelId::Matmul
            | KernelId::MatmulTailRows
            | KernelId::MatmulSubgroups
            | KernelId::MatmulSharedB
            | KernelId::FlashAttention => 64,
            _ => 256,
        }
    }
}

/// Pipeline cache key: the kernel plus its specialisation constants.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub(crate) struct KernelKey {
    pub kernel: KernelId,
    pub spec: Vec<(&'static str, u32)>,
}

impl KernelKey {
    pub(crate) fn new(kernel: KernelId) -> Self {
        Self {
            kernel,
            spec: Vec::new(),
        }
    }

    pub(crate) fn with(mut self, name: &'static str, value: u32) -> Self {
        self.spec.push((name, value));
        self
    }

    pub(crate) fn constants(&self) -> Vec<(&'static str, f64)> {
        self.spec.iter().map(|&(n, v)| (n, v as f64)).collect()
    }
}

/// Builds a kernel's uniform block word by word, in the field order of its WGSL struct.
#[derive(Default, Clone, Debug)]
pub(crate) struct Params(pub Vec<u32>);

impl Params {
    pub(crate) fn u(mut self, v: usize) -> Self {
        self.0.push(v as u32);
        self
    }
    pub(crate) fn f(mut self, v: f32) -> Self {
        self.0.push(v.to_bits());
        self
    }
    /// An `array<vec4<u32>, 2>` field holding up to 8 dimensions or strides.
    pub(crate) fn dims8(mut self, v: &[usize]) -> Self {
        let mut w = [0u32; 8];
        for (i, x) in v.iter().enumerate() {
            w[i] = *x as u32;
        }
        self.0.extend_from_slice(&w);
        self
    }
}
