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
    ("matmul_common.wgsl", include_str!("../../shaders/matmul_common.wgsl")),
    (
        "matmul_few_rows.wgsl",
        include_str!("../../shaders/matmul_few_rows.wgsl"),
    ),
    (
        "matmul_subgroups.wgsl",
        include_str!("../../shaders/matmul_subgroups.wgsl"),
    ),
    ("point_cloud.wgsl", include_str!("../../shaders/point_cloud.wgsl")),
    ("reduce.wgsl", include_str!("../../shaders/reduce.wgsl")),
    ("rotation.wgsl", include_str!("../../shaders/rotation.wgsl")),
    ("skinning.wgsl", include_str!("../../shaders/skinning.wgsl")),
    ("softmax.wgsl", include_str!("../../shaders/softmax.wgsl")),
    ("image.wgsl", include_str!("../../shaders/image.wgsl")),
    ("convolution.wgsl", include_str!("../../shaders/convolution.wgsl")),
    (
        "convolution_subgroups.wgsl",
        include_str!("../../shaders/convolution_subgroups.wgsl"),
    ),
    ("pooling.wgsl", include_str!("../../shaders/pooling.wgsl")),
    ("rgbd.wgsl", include_str!("../../shaders/rgbd.wgsl")),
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
/// Matmul: A, B, bias, C, then A and B again as scalar arrays (matmul_common.wgsl).
const MATMUL_BINDINGS: &[(u32, BindingKind)] = &[
    (0, Uniform),
    (1, Read),
    (2, Read),
    (3, Read),
    (4, Write),
    (5, Read),
    (6, Read),
];
/// Fused attention: q, k, v, mask, output, then the (max, sum) carried between key ranges.
const ATTENTION_BINDINGS: &[(u32, BindingKind)] = &[
    (0, Uniform),
    (1, Read),
    (2, Read),
    (3, Read),
    (4, Read),
    (5, Write),
    (6, Write),
];
/// Squeeze-excitation: features, means, fc1 weight and bias, fc2 weight and bias, output.
const EXCITE_BINDINGS: &[(u32, BindingKind)] = &[
    (0, Uniform),
    (1, Read),
    (2, Read),
    (3, Read),
    (4, Read),
    (5, Read),
    (6, Read),
    (7, Write),
];
/// RGB-D stages: depth (or score volumes), keypoints, intrinsics, roots, result.
const RGBD_BINDINGS: &[(u32, BindingKind)] = &[(0, Uniform), (1, Read), (2, Read), (3, Read), (4, Read), (5, Write)];
const U_R_W_W: &[(u32, BindingKind)] = &[(0, Uniform), (1, Read), (2, Write), (3, Write)];
const U_RR_W_W: &[(u32, BindingKind)] = &[(0, Uniform), (1, Read), (2, Read), (3, Write), (4, Write)];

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
    MatmulSharedB,
    MatmulFewRows,
    WarpAffine,
    BlurAxis,
    Convolution,
    ConvTranspose,
    ConvolutionShared,
    ConvTransposeShared,
    Pool,
    RootDepth,
    OccupancyClear,
    OccupancyScatter,
    KeypointScoremaps,
    DecodeKeypoints,
    UpsampleBilinear,
    ChannelMean,
    ExciteScale,
    BlendShapeInput,
    GatherRows,
    FarthestPointSample,
    BallQuery,
    GroupPoints,
    GroupProjected,
    AxisAngleToMatrix,
    Rot6dToMatrix,
    RigidTransform,
    ApplyBlendedTransforms,
}

impl KernelId {
    /// File, entry point, bindings and workgroup memory (an exhaustive match, so adding a
    /// variant without its entry does not compile).
    pub(crate) fn info(self) -> &'static Kernel {
        const fn k(
            file: &'static str,
            entry: &'static str,
            bindings: &'static [(u32, BindingKind)],
            workgroup_bytes: u32,
        ) -> Kernel {
            Kernel {
                file,
                entry,
                bindings,
                workgroup_bytes,
            }
        }
        static UNARY: Kernel = k("elementwise.wgsl", "unary", U_RR_W, 0);
        static BINARY: Kernel = k("elementwise.wgsl", "binary", U_RR_W, 0);
        static STRIDED_COPY: Kernel = k("copy.wgsl", "strided_copy", U_R_W, 0);
        static GATHER: Kernel = k("gather.wgsl", "gather", U_RR_W, 0);
        static REDUCE: Kernel = k("reduce.wgsl", "reduce", U_R_W, 0);
        static ARGMAX: Kernel = k(
            "reduce.wgsl",
            "argmax",
            &[(0, Uniform), (1, Read), (2, Write), (3, Write), (4, Read)],
            0,
        );
        static SOFTMAX: Kernel = k("softmax.wgsl", "softmax", U_RR_W, 64 * 4);
        static SOFTMAX_ROWS: Kernel = k("softmax.wgsl", "softmax_rows", U_RR_W, 64 * 4);
        static LAYER_NORM: Kernel = k("layer_norm.wgsl", "layer_norm", U_RRR_W, 64 * 4);
        static MATMUL: Kernel = k("matmul.wgsl", "matmul", MATMUL_BINDINGS, 0);
        static MATMUL_TAIL_ROWS: Kernel = k("matmul.wgsl", "matmul_tail_rows", MATMUL_BINDINGS, 0);
        static MATMUL_SHARED_B: Kernel = k("matmul_subgroups.wgsl", "matmul_shared_b", MATMUL_BINDINGS, 0);
        static IM2COL: Kernel = k("im2col.wgsl", "im2col", U_R_W, 0);
        static FLASH_ATTENTION: Kernel = k("attention.wgsl", "flash_attention", ATTENTION_BINDINGS, 0);
        static MATMUL_FEW_ROWS: Kernel = k("matmul_few_rows.wgsl", "matmul_few_rows", MATMUL_BINDINGS, 0);
        static WARP_AFFINE: Kernel = k("image.wgsl", "warp_affine", U_RRR_W, 0);
        static BLUR_AXIS: Kernel = k("image.wgsl", "blur_axis", U_RR_W, 0);
        static CONVOLUTION: Kernel = k("convolution.wgsl", "convolution", U_RRR_W, 0);
        static CONV_TRANSPOSE: Kernel = k("convolution.wgsl", "conv_transpose", U_RRR_W, 0);
        static CONVOLUTION_SHARED: Kernel = k("convolution_subgroups.wgsl", "convolution_shared", U_RRR_W, 0);
        static CONV_TRANSPOSE_SHARED: Kernel = k("convolution_subgroups.wgsl", "conv_transpose_shared", U_RRR_W, 0);
        static POOL: Kernel = k("pooling.wgsl", "pool", U_R_W, 0);
        static ROOT_DEPTH: Kernel = k("rgbd.wgsl", "root_depth", RGBD_BINDINGS, 256 * 8);
        static OCCUPANCY_CLEAR: Kernel = k("rgbd.wgsl", "occupancy_clear", RGBD_BINDINGS, 0);
        static OCCUPANCY_SCATTER: Kernel = k("rgbd.wgsl", "occupancy_scatter", RGBD_BINDINGS, 0);
        static KEYPOINT_SCOREMAPS: Kernel = k("rgbd.wgsl", "keypoint_scoremaps", RGBD_BINDINGS, 0);
        static DECODE_KEYPOINTS: Kernel = k("rgbd.wgsl", "decode_keypoints", RGBD_BINDINGS, 256 * 8);
        static UPSAMPLE: Kernel = k("image.wgsl", "upsample_bilinear", U_R_W, 0);
        static CHANNEL_MEAN: Kernel = k("pooling.wgsl", "channel_mean", U_R_W, 256 * 4);
        static EXCITE_SCALE: Kernel = k("pooling.wgsl", "excite_scale", EXCITE_BINDINGS, 256 * 4);
        static BLEND_INPUT: Kernel = k("rotation.wgsl", "blend_shape_input", U_RR_W, 0);
        static GATHER_ROWS: Kernel = k("gather.wgsl", "gather_rows", U_RR_W, 0);
        // Resident distances + the (distance, index) reduction arrays.
        static FPS: Kernel = k(
            "point_cloud.wgsl",
            "farthest_point_sample",
            U_R_W_W,
            (3072 + 2 * 256) * 4,
        );
        static BALL_QUERY: Kernel = k("point_cloud.wgsl", "ball_query", U_RR_W_W, 0);
        static GROUP_POINTS: Kernel = k("point_cloud.wgsl", "group_points", U_RRRR_W, 0);
        static GROUP_PROJECTED: Kernel = k("point_cloud.wgsl", "group_projected", U_RRRR_W, 0);
        static AXIS_ANGLE: Kernel = k("rotation.wgsl", "axis_angle_to_matrix", U_R_W, 0);
        static ROT6D: Kernel = k("rotation.wgsl", "rot6d_to_matrix", U_R_W, 0);
        static RIGID: Kernel = k("skinning.wgsl", "rigid_transform", U_RRR_W, 0);
        static APPLY_SKIN: Kernel = k("skinning.wgsl", "apply_blended_transforms", U_RRR_W, 0);
        match self {
            KernelId::MatmulFewRows => &MATMUL_FEW_ROWS,
            KernelId::BlendShapeInput => &BLEND_INPUT,
            KernelId::WarpAffine => &WARP_AFFINE,
            KernelId::BlurAxis => &BLUR_AXIS,
            KernelId::Convolution => &CONVOLUTION,
            KernelId::ConvTranspose => &CONV_TRANSPOSE,
            KernelId::ConvolutionShared => &CONVOLUTION_SHARED,
            KernelId::ConvTransposeShared => &CONV_TRANSPOSE_SHARED,
            KernelId::Pool => &POOL,
            KernelId::RootDepth => &ROOT_DEPTH,
            KernelId::OccupancyClear => &OCCUPANCY_CLEAR,
            KernelId::OccupancyScatter => &OCCUPANCY_SCATTER,
            KernelId::KeypointScoremaps => &KEYPOINT_SCOREMAPS,
            KernelId::DecodeKeypoints => &DECODE_KEYPOINTS,
            KernelId::UpsampleBilinear => &UPSAMPLE,
            KernelId::ChannelMean => &CHANNEL_MEAN,
            KernelId::ExciteScale => &EXCITE_SCALE,
            KernelId::GatherRows => &GATHER_ROWS,
            KernelId::FarthestPointSample => &FPS,
            KernelId::BallQuery => &BALL_QUERY,
            KernelId::GroupPoints => &GROUP_POINTS,
            KernelId::GroupProjected => &GROUP_PROJECTED,
            KernelId::AxisAngleToMatrix => &AXIS_ANGLE,
            KernelId::Rot6dToMatrix => &ROT6D,
            KernelId::RigidTransform => &RIGID,
            KernelId::ApplyBlendedTransforms => &APPLY_SKIN,
            KernelId::Unary => &UNARY,
            KernelId::Binary => &BINARY,
            KernelId::StridedCopy => &STRIDED_COPY,
            KernelId::Gather => &GATHER,
            KernelId::Reduce => &REDUCE,
            KernelId::Argmax => &ARGMAX,
            KernelId::Softmax => &SOFTMAX,
            KernelId::SoftmaxRows => &SOFTMAX_ROWS,
            KernelId::LayerNorm => &LAYER_NORM,
            KernelId::Matmul => &MATMUL,
            KernelId::MatmulTailRows => &MATMUL_TAIL_ROWS,
            KernelId::MatmulSharedB => &MATMUL_SHARED_B,
            KernelId::Im2col => &IM2COL,
            KernelId::FlashAttention => &FLASH_ATTENTION,
        }
    }

    /// Invocations per workgroup along x (all kernels are 1-D).
    pub(crate) fn workgroup_size(self) -> u32 {
        match self {
            KernelId::Softmax
            | KernelId::SoftmaxRows
            | KernelId::LayerNorm
            | KernelId::Matmul
            | KernelId::MatmulTailRows
            | KernelId::MatmulSharedB
            | KernelId::MatmulFewRows
            | KernelId::FlashAttention
            | KernelId::BallQuery
            | KernelId::GroupProjected
            | KernelId::RigidTransform
            | KernelId::Convolution
            | KernelId::ConvTranspose
            | KernelId::ConvolutionShared
            | KernelId::ConvTransposeShared => 64,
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

/// Builds a kernel's uniform block word by word, in the field order of its WGSL struct. A value
/// that does not fit its 32-bit field is recorded (the first one), never truncated: compiling
/// refuses the dispatch.
#[derive(Default, Clone, Debug)]
pub(crate) struct Params {
    pub words: Vec<u32>,
    pub overflow: Option<usize>,
}

impl Params {
    pub(crate) fn u(mut self, v: usize) -> Self {
        let w = u32::try_from(v).unwrap_or_else(|_| {
            self.overflow.get_or_insert(v);
            0
        });
        self.words.push(w);
        self
    }
    pub(crate) fn f(mut self, v: f32) -> Self {
        self.words.push(v.to_bits());
        self
    }
    /// An `array<vec4<u32>, 2>` field holding up to 8 dimensions or strides.
    pub(crate) fn dims8(mut self, v: &[usize]) -> Self {
        for i in 0..8 {
            self = self.u(v.get(i).copied().unwrap_or(0));
        }
        self
    }
}
