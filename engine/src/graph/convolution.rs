//! Convolutions, pooling and squeeze-and-excitation over `NC(D)HW` tensors, with PyTorch's
//! semantics. 2-D ops are the 3-D kernels with D = 1.

use super::{dims_string, BinaryOp, Graph, GraphError, MatOperand, Op, UnaryOp, Value};
use crate::tensor::DType;

/// Convolution geometry, per spatial axis in the order (D, H, W). The 2-D constructors take
/// `[H, W]` and set the depth axis to the identity (stride 1, padding 0).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvOptions {
    /// Stride per axis.
    pub stride: [usize; 3],
    /// Zero padding per axis (both sides).
    pub padding: [usize; 3],
    /// Dilation per axis (transposed convolutions support 1 only).
    pub dilation: [usize; 3],
    /// Channel groups (`groups = C_in = C_out` is depthwise).
    pub groups: usize,
    /// Transposed convolutions: extra output rows on the far side (< stride).
    pub output_padding: [usize; 3],
    /// Convolutions: extra zero padding after the far end of each axis, on top of `padding`
    /// (TensorFlow's `SAME` padding puts the odd row and column there); the output grows by
    /// it, the kernels read nothing more.
    pub padding_end: [usize; 3],
}

impl Default for ConvOptions {
    fn default() -> Self {
        ConvOptions {
            stride: [1; 3],
            padding: [0; 3],
            dilation: [1; 3],
            groups: 1,
            output_padding: [0; 3],
            padding_end: [0; 3],
        }
    }
}

impl ConvOptions {
    /// 2-D stride and padding (`[H, W]`).
    pub fn conv2d(stride: [usize; 2], padding: [usize; 2]) -> Self {
        ConvOptions {
            stride: [1, stride[0], stride[1]],
            padding: [0, padding[0], padding[1]],
            ..Default::default()
        }
    }

    /// 3-D stride and padding (`[D, H, W]`).
    pub fn conv3d(stride: [usize; 3], padding: [usize; 3]) -> Self {
        ConvOptions {
            stride,
            padding,
            ..Default::default()
        }
    }

    /// With 2-D dilation.
    pub fn dilation2d(mut self, dilation: [usize; 2]) -> Self {
        self.dilation = [1, dilation[0], dilation[1]];
        self
    }

    /// With channel groups.
    pub fn groups(mut self, groups: usize) -> Self {
        self.groups = groups;
        self
    }

    /// With 2-D extra padding after the far end (`[H, W]`, convolutions).
    pub fn padding_end2d(mut self, padding_end: [usize; 2]) -> Self {
        self.padding_end = [0, padding_end[0], padding_end[1]];
        self
    }

    /// With a 2-D output padding (transposed convolutions).
    pub fn output_padding2d(mut self, output_padding: [usize; 2]) -> Self {
        self.output_padding = [0, output_padding[0], output_padding[1]];
        self
    }
}

/// Everything a convolution or pooling dispatch needs, spatial axes as (D, H, W).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct ConvGeometry {
    pub batch: usize,
    pub in_channels: usize,
    pub out_channels: usize,
    pub groups: usize,
    pub in_size: [usize; 3],
    pub out_size: [usize; 3],
    pub kernel: [usize; 3],
    pub stride: [usize; 3],
    pub padding: [usize; 3],
    pub dilation: [usize; 3],
}

impl ConvGeometry {
    /// One input channel per output channel, 2-D: the `depthwise_conv` kernel's.
    pub(crate) fn is_depthwise_2d(&self) -> bool {
        self.groups == self.in_channels
            && self.groups == self.out_channels
            && self.in_size[0] == 1
            && self.kernel[0] == 1
    }

    /// `counts` = (batch, in channels, out channels, groups).
    fn new(counts: [usize; 4], in_size: [usize; 3], out_size: [usize; 3], kernel: [usize; 3], o: &ConvOptions) -> Self {
        ConvGeometry {
            batch: counts[0],
            in_channels: counts[1],
            out_channels: counts[2],
            groups: counts[3],
            in_size,
            out_size,
            kernel,
            stride: o.stride,
            padding: o.padding,
            dilation: o.dilation,
        }
    }
}

/// (batch, channels, (D, H, W), spatial rank) of an NCHW or NCDHW tensor.
type Spatial = (usize, usize, [usize; 3], usize);

impl Graph {
    /// 2-D convolution with stride and padding: [`Graph::convolution`] with
    /// [`ConvOptions::conv2d`] (dilation and groups there).
    ///
    /// # Shapes
    /// `x (B, C, H, W)`, `weight (O, C, KH, KW)`, `bias (O,)` → `(B, O, OH, OW)` with
    /// `OH = (H + 2·pad_h − KH) / stride_h + 1`.
    pub fn conv2d(
        &mut self,
        x: Value,
        weight: Value,
        bias: Option<Value>,
        stride: [usize; 2],
        padding: [usize; 2],
    ) -> Result<Value, GraphError> {
        self.convolution(x, weight, bias, &ConvOptions::conv2d(stride, padding), UnaryOp::None)
    }

    /// The convolution of [`Graph::conv2d`] laid out channels-last, `(B, OH, OW, O)`: the token
    /// layout a ViT patch embedding wants (`flatten(2).transpose(1, 2)` without the copy).
    ///
    /// # Shapes
    /// `x (B, C, H, W)`, `weight (O, C, KH, KW)`, `bias (O,)` → `(B, OH, OW, O)`.
    pub fn conv2d_tokens(
        &mut self,
        x: Value,
        weight: Value,
        bias: Option<Value>,
        stride: [usize; 2],
        padding: [usize; 2],
    ) -> Result<Value, GraphError> {
        self.require_f32("conv2d", "x", x)?;
        let sx = self.check(x)?.shape.dims().to_vec();
        let sw = self.check(weight)?.shape.dims().to_vec();
        if sx.len() != 4 || sw.len() != 4 || sx[1] != sw[1] {
            return Err(self.shape_err(
                "conv2d",
                "input and weight",
                "x (B, C, H, W) and weight (O, C, KH, KW)",
                format!("{sx:?} and {sw:?}"),
            ));
        }
        if stride.contains(&0) {
            return Err(self.shape_err("conv2d", "stride", "non-zero", format!("{stride:?}")));
        }
        let (b, c, h, w) = (sx[0], sx[1], sx[2], sx[3]);
        let (o, kh, kw) = (sw[0], sw[2], sw[3]);
        if h + 2 * padding[0] < kh || w + 2 * padding[1] < kw {
            return Err(self.shape_err(
                "conv2d",
                "padded input",
                format!("at least the kernel {kh}x{kw}"),
                format!("{sx:?} with padding {padding:?}"),
            ));
        }
        let oh = (h + 2 * padding[0] - kh) / stride[0] + 1;
        let ow = (w + 2 * padding[1] - kw) / stride[1] + 1;
        let cols = self.push_node(
            "im2col",
            Op::Im2col {
                channels: c,
                height: h,
                width: w,
                kernel: [kh, kw],
                stride,
                padding,
                out_hw: [oh, ow],
            },
            vec![x],
            vec![b, oh, ow, c * kh * kw],
            DType::F32,
        )?;
        let w2 = self.reshape(weight, &[o as isize, (c * kh * kw) as isize])?;
        self.linear(cols, w2, bias, UnaryOp::None)
    }

    fn spatial(&self, op: &str, x: Value) -> Result<Spatial, GraphError> {
        self.require_f32(op, "x", x)?;
        let d = self.check(x)?.shape.dims().to_vec();
        match d.len() {
            4 if !d.contains(&0) => Ok((d[0], d[1], [1, d[2], d[3]], 2)),
            5 if !d.contains(&0) => Ok((d[0], d[1], [d[2], d[3], d[4]], 3)),
            _ => Err(self.shape_err(
                op,
                "x",
                "(B, C, H, W) or (B, C, D, H, W), all positive",
                dims_string(&d),
            )),
        }
    }

    fn output_dims(&self, b: usize, c: usize, size: [usize; 3], rank: usize) -> Vec<usize> {
        let mut out = vec![b, c];
        out.extend_from_slice(&size[3 - rank..]);
        out
    }

    fn kernel_of(&self, op: &str, weight: Value, rank: usize) -> Result<(Vec<usize>, [usize; 3]), GraphError> {
        self.require_f32(op, "weight", weight)?;
        let w = self.check(weight)?.shape.dims().to_vec();
        if w.len() != rank + 2 || w.contains(&0) {
            let want = if rank == 2 {
                "(O, C/groups, KH, KW)"
            } else {
                "(O, C/groups, KD, KH, KW)"
            };
            return Err(self.shape_err(op, "weight", want, dims_string(&w)));
        }
        let kernel = if rank == 2 { [1, w[2], w[3]] } else { [w[2], w[3], w[4]] };
        Ok((w, kernel))
    }

    fn check_bias(&self, op: &str, bias: Option<Value>, channels: usize) -> Result<(), GraphError> {
        if let Some(b) = bias {
            self.require_f32(op, "bias", b)?;
            if self.check(b)?.shape.dims() != [channels] {
                return Err(self.shape_err(op, "bias", format!("({channels},)"), dims_string(self.shape(b))));
            }
        }
        Ok(())
    }

    fn check_options(&self, op: &str, o: &ConvOptions, rank: usize) -> Result<(), GraphError> {
        let axes = 3 - rank..3;
        if o.groups == 0 || axes.clone().any(|a| o.stride[a] == 0 || o.dilation[a] == 0) {
            return Err(self.shape_err(op, "options", "stride, dilation and groups ≥ 1", format!("{o:?}")));
        }
        if rank == 2
            && (o.stride[0] != 1
                || o.padding[0] != 0
                || o.dilation[0] != 1
                || o.output_padding[0] != 0
                || o.padding_end[0] != 0)
        {
            return Err(self.shape_err(
                op,
                "options",
                "no depth-axis settings for a 2-D input",
                format!("{o:?}"),
            ));
        }
        Ok(())
    }

    /// Convolution (`F.conv2d` / `F.conv3d`): stride, zero padding, dilation, groups,
    /// optional bias; `act` ReLU is fused (other activations follow as their own node). An
    /// implicit GEMM: no im2col buffer is built, so any volume whose input and output fit a
    /// binding runs.
    ///
    /// # Shapes
    /// `x (B, C, H, W)`, `weight (O, C/groups, KH, KW)` → `(B, O, OH, OW)`;
    /// `x (B, C, D, H, W)`, `weight (O, C/groups, KD, KH, KW)` → `(B, O, OD, OH, OW)`;
    /// `bias (O,)`; `OH = (H + 2 pad + pad_end − dil (KH − 1) − 1) / stride + 1`, likewise per
    /// axis.
    pub fn convolution(
        &mut self,
        x: Value,
        weight: Value,
        bias: Option<Value>,
        options: &ConvOptions,
        act: UnaryOp,
    ) -> Result<Value, GraphError> {
        let op = "convolution";
        let (b, c, size, rank) = self.spatial(op, x)?;
        let (w, kernel) = self.kernel_of(op, weight, rank)?;
        self.check_options(op, options, rank)?;
        let o = w[0];
        let g = options.groups;
        if c % g != 0 || o % g != 0 || w[1] != c / g {
            return Err(self.shape_err(
                op,
                "weight",
                format!(
                    "(O, C/groups = {}, ..) with C = {c} and O divisible by groups = {g}",
                    c / g.max(1)
                ),
                dims_string(&w),
            ));
        }
        self.check_bias(op, bias, o)?;
        let mut out_size = [0; 3];
        for a in 0..3 {
            let span = options.dilation[a] * (kernel[a] - 1) + 1;
            let padded = size[a] + 2 * options.padding[a] + options.padding_end[a];
            // A far-end padding past the kernel would give output rows that read no input.
            if padded < span || options.padding_end[a] >= span {
                return Err(self.shape_err(
                    op,
                    "padded input",
                    format!("at least the dilated kernel {span} on axis {a}, padding_end below it"),
                    match options.padding_end[a] {
                        0 => format!("{} with padding {}", size[a], options.padding[a]),
                        end => format!("{} with padding {} and padding_end {end}", size[a], options.padding[a]),
                    },
                ));
            }
            out_size[a] = (padded - span) / options.stride[a] + 1;
        }
        let geometry = ConvGeometry::new([b, c, o, g], size, out_size, kernel, options);
        self.push_conv(op, geometry, false, x, weight, bias, act, rank)
    }

    /// Transposed convolution (`F.conv_transpose2d` / `F.conv_transpose3d`), dilation 1:
    /// stride, padding, output padding, groups, optional bias; ReLU fused as for
    /// [`Graph::convolution`].
    ///
    /// # Shapes
    /// `x (B, C, [D,] H, W)`, `weight (C, O/groups, [KD,] KH, KW)`, `bias (O,)` →
    /// `(B, O, [OD,] OH, OW)` with `OH = (H − 1) stride − 2 pad + KH + output_padding`.
    pub fn conv_transpose(
        &mut self,
        x: Value,
        weight: Value,
        bias: Option<Value>,
        options: &ConvOptions,
        act: UnaryOp,
    ) -> Result<Value, GraphError> {
        let op = "conv_transpose";
        let (b, c, size, rank) = self.spatial(op, x)?;
        let (w, kernel) = self.kernel_of(op, weight, rank)?;
        self.check_options(op, options, rank)?;
        let g = options.groups;
        if options.dilation != [1; 3] {
            return Err(self.shape_err(op, "dilation", "1", format!("{:?}", options.dilation)));
        }
        if options.padding_end != [0; 3] {
            return Err(self.shape_err(
                op,
                "padding_end",
                "0 (output_padding is the transposed form)",
                format!("{:?}", options.padding_end),
            ));
        }
        if c % g != 0 || w[0] != c {
            return Err(self.shape_err(
                op,
                "weight",
                format!("(C = {c}, O/groups, ..) with C divisible by groups = {g}"),
                dims_string(&w),
            ));
        }
        let o = w[1] * g;
        self.check_bias(op, bias, o)?;
        let mut out_size = [0; 3];
        for a in 0..3 {
            if options.output_padding[a] >= options.stride[a] {
                return Err(self.shape_err(
                    op,
                    "output_padding",
                    "below the stride on every axis",
                    format!("{:?}", options.output_padding),
                ));
            }
            let full = (size[a] - 1) * options.stride[a] + kernel[a] + options.output_padding[a];
            if full <= 2 * options.padding[a] {
                return Err(self.shape_err(
                    op,
                    "padding",
                    format!("below half of the full output {full} on axis {a}"),
                    options.padding[a].to_string(),
                ));
            }
            out_size[a] = full - 2 * options.padding[a];
        }
        let geometry = ConvGeometry::new([b, c, o, g], size, out_size, kernel, options);
        self.push_conv(op, geometry, true, x, weight, bias, act, rank)
    }

    #[allow(clippy::too_many_arguments)]
    fn push_conv(
        &mut self,
        op: &str,
        geometry: ConvGeometry,
        transpose: bool,
        x: Value,
        weight: Value,
        bias: Option<Value>,
        act: UnaryOp,
        rank: usize,
    ) -> Result<Value, GraphError> {
        let out = self.output_dims(geometry.batch, geometry.out_channels, geometry.out_size, rank);
        if !transpose && is_pointwise(&geometry) {
            return self.pointwise_matmul(op, &geometry, x, weight, bias, act, out);
        }
        // ReLU and ReLU6 run in the kernel's epilogue, and exact GELU in the depthwise
        // kernel's (MBConv's); other activations follow as a node.
        let code = match act {
            UnaryOp::Relu => 1,
            UnaryOp::ClampedRelu(6.0) => 2,
            UnaryOp::Gelu if !transpose && geometry.is_depthwise_2d() => 3,
            _ => 0,
        };
        let mut inputs = vec![x, weight];
        inputs.extend(bias);
        let y = self.push_node(
            op,
            Op::Convolution {
                geometry,
                transpose,
                act: code,
            },
            inputs,
            out,
            DType::F32,
        )?;
        match act {
            _ if code != 0 => Ok(y),
            UnaryOp::None => Ok(y),
            other => self.activation(y, other),
        }
    }

    /// A 1 × 1, stride 1, unpadded, ungrouped convolution as the matmul it is, per image
    /// `W (O, C) · x (C, H·W)` with the bias per row and any activation in the epilogue: the
    /// tuned matmul ran MaxViT's MBConv expansions and projections about 3× faster than the
    /// convolution kernels (which also left GELU to a separate pass).
    #[allow(clippy::too_many_arguments)]
    fn pointwise_matmul(
        &mut self,
        op: &str,
        geo: &ConvGeometry,
        x: Value,
        weight: Value,
        bias: Option<Value>,
        act: UnaryOp,
        out: Vec<usize>,
    ) -> Result<Value, GraphError> {
        let (c, o) = (geo.in_channels, geo.out_channels);
        let n: usize = geo.out_size.iter().product();
        let (_, ox) = self.storage_of(x);
        let (_, ow) = self.storage_of(weight);
        let mut inputs = vec![weight, x];
        inputs.extend(bias);
        let matmul = Op::Matmul {
            m: o,
            n,
            k: c,
            batch0: 1,
            batch1: geo.batch,
            a: MatOperand {
                value: weight,
                offset: ow,
                ld: c,
                stride0: 0,
                stride1: 0,
            },
            b: MatOperand {
                value: x,
                offset: ox,
                ld: n,
                stride0: 0,
                stride1: c * n,
            },
            c_ld: n,
            c_stride0: 0,
            c_stride1: o * n,
            trans_b: false,
            alpha: 1.0,
            act,
            bias,
            bias_rows: true,
        };
        self.push_node(op, matmul, inputs, out, DType::F32)
    }

    #[allow(clippy::too_many_arguments)]
    fn pool(
        &mut self,
        op: &str,
        x: Value,
        kernel: &[usize],
        stride: &[usize],
        padding: &[usize],
        padding_end: &[usize],
        average: bool,
    ) -> Result<Value, GraphError> {
        let (b, c, size, rank) = self.spatial(op, x)?;
        if kernel.len() != rank || stride.len() != rank || padding.len() != rank || padding_end.len() != rank {
            return Err(self.shape_err(
                op,
                "kernel, stride, padding",
                format!("{rank} numbers each for a {rank}-D input"),
                format!("{kernel:?}, {stride:?}, {padding:?}, {padding_end:?}"),
            ));
        }
        let pad3 = |v: &[usize], fill: usize| -> [usize; 3] {
            if rank == 2 {
                [fill, v[0], v[1]]
            } else {
                [v[0], v[1], v[2]]
            }
        };
        let (kernel, stride, padding) = (pad3(kernel, 1), pad3(stride, 1), pad3(padding, 0));
        let padding_end = pad3(padding_end, 0);
        let mut out_size = [0; 3];
        for a in 0..3 {
            let padded = size[a] + 2 * padding[a] + padding_end[a];
            if kernel[a] == 0
                || stride[a] == 0
                || 2 * padding[a] > kernel[a]
                || padding_end[a] > 0 && 2 * padding[a] + padding_end[a] >= kernel[a]
                || padded < kernel[a]
            {
                return Err(self.shape_err(
                    op,
                    "kernel",
                    "kernel and stride ≥ 1, padding ≤ kernel / 2 (with padding_end: below the kernel), kernel ≤ padded input",
                    if padding_end == [0; 3] {
                        format!("kernel {kernel:?}, stride {stride:?}, padding {padding:?} on {size:?}")
                    } else {
                        format!("kernel {kernel:?}, stride {stride:?}, padding {padding:?} and {padding_end:?} more after on {size:?}")
                    },
                ));
            }
            out_size[a] = (padded - kernel[a]) / stride[a] + 1;
        }
        let geometry = ConvGeometry {
            batch: b,
            in_channels: c,
            out_channels: c,
            groups: c,
            in_size: size,
            out_size,
            kernel,
            stride,
            padding,
            dilation: [1; 3],
        };
        let out = self.output_dims(b, c, out_size, rank);
        self.push_node(op, Op::Pool { geometry, average }, vec![x], out, DType::F32)
    }

    /// `F.max_pool2d` / `F.max_pool3d` (no dilation, floor mode; padding is −∞; NaN
    /// propagates). `kernel`, `stride`, `padding` have one entry per spatial axis.
    ///
    /// # Shapes
    /// `(B, C, [D,] H, W)` → `(B, C, [OD,] OH, OW)`, `OH = (H + 2 pad − K) / stride + 1`.
    pub fn max_pool(
        &mut self,
        x: Value,
        kernel: &[usize],
        stride: &[usize],
        padding: &[usize],
    ) -> Result<Value, GraphError> {
        self.pool("max_pool", x, kernel, stride, padding, &vec![0; padding.len()], false)
    }

    /// [`Graph::max_pool`] with different padding before and after each axis (TensorFlow's
    /// `SAME` pooling puts the odd row and column after); the padding is −∞.
    ///
    /// # Shapes
    /// `(B, C, [D,] H, W)` → `(B, C, [OD,] OH, OW)`, `OH = (H + before + after − K) / stride + 1`.
    pub fn max_pool_padded(
        &mut self,
        x: Value,
        kernel: &[usize],
        stride: &[usize],
        before: &[usize],
        after: &[usize],
    ) -> Result<Value, GraphError> {
        // The kernels pad symmetrically by `padding`; the far end adds `after − before`.
        if before.len() != after.len() || before.iter().zip(after).any(|(b, a)| a < b) {
            return Err(self.shape_err(
                "max_pool",
                "padding",
                "after ≥ before on every axis",
                format!("before {before:?}, after {after:?}"),
            ));
        }
        let end: Vec<usize> = before.iter().zip(after).map(|(b, a)| a - b).collect();
        self.pool("max_pool", x, kernel, stride, before, &end, false)
    }

    /// `F.avg_pool2d` / `F.avg_pool3d` with PyTorch's defaults (floor mode,
    /// `count_include_pad=True`).
    ///
    /// # Shapes
    /// As [`Graph::max_pool`].
    pub fn avg_pool(
        &mut self,
        x: Value,
        kernel: &[usize],
        stride: &[usize],
        padding: &[usize],
    ) -> Result<Value, GraphError> {
        self.pool("avg_pool", x, kernel, stride, padding, &vec![0; padding.len()], true)
    }

    /// Global average pooling over all spatial axes (`adaptive_avg_pool2d(x, 1)` and its
    /// 3-D form, without the trailing ones): one workgroup per (b, c) plane, or for planes of
    /// at most 1024 elements [`Graph::mean`]'s invocation per plane.
    ///
    /// # Shapes
    /// `(B, C, ...)` → `(B, C)`.
    pub fn global_avg_pool(&mut self, x: Value) -> Result<Value, GraphError> {
        let op = "global_avg_pool";
        self.require_f32(op, "x", x)?;
        let d = self.check(x)?.shape.dims().to_vec();
        if d.len() < 3 || d.contains(&0) {
            return Err(self.shape_err(op, "x", "(B, C, ...) with spatial axes, all positive", dims_string(&d)));
        }
        let plane_len: usize = d[2..].iter().product();
        // Small planes (MaxViT's squeeze-excitation at 14 × 14 and 7 × 7: 1024 to 2048 planes
        // of 196 or 49) as the reduction's one invocation per plane: a 256-lane workgroup per
        // plane spent its time in barriers.
        if plane_len <= CHANNEL_MEAN_ROW_MAX_LEN {
            let rows = self.reshape(x, &[d[0] as isize, d[1] as isize, plane_len as isize])?;
            return self.mean(rows, -1, false);
        }
        self.push_node(
            op,
            Op::ChannelMean {
                planes: d[0] * d[1],
                plane_len,
            },
            vec![x],
            vec![d[0], d[1]],
            DType::F32,
        )
    }

    /// Squeeze-and-excitation, as one pair of kernels: the channel means, then
    /// `x · sigmoid(fc2(relu(fc1(mean))))` with both (small) linear layers recomputed per
    /// plane in the scaling kernel.
    ///
    /// # Shapes
    /// `x (B, C, ...)`, `fc1_weight (R, C)`, `fc1_bias (R,)`, `fc2_weight (C, R)`,
    /// `fc2_bias (C,)` → like `x`; R ≤ 256.
    pub fn squeeze_excitation(
        &mut self,
        x: Value,
        fc1_weight: Value,
        fc1_bias: Value,
        fc2_weight: Value,
        fc2_bias: Value,
    ) -> Result<Value, GraphError> {
        let op = "squeeze_excitation";
        let means = self.global_avg_pool(x)?;
        let d = self.shape(x).to_vec();
        let c = d[1];
        let r = self.shape(fc1_weight).first().copied().unwrap_or(0);
        for (name, v, want) in [
            ("fc1_weight", fc1_weight, vec![r, c]),
            ("fc1_bias", fc1_bias, vec![r]),
            ("fc2_weight", fc2_weight, vec![c, r]),
            ("fc2_bias", fc2_bias, vec![c]),
        ] {
            self.require_f32(op, name, v)?;
            if self.shape(v) != want.as_slice() || !(1..=256).contains(&r) {
                return Err(self.shape_err(
                    op,
                    name,
                    format!("{} with 1 ≤ R ≤ 256", dims_string(&want)),
                    dims_string(self.shape(v)),
                ));
            }
        }
        self.push_node(
            op,
            Op::ExciteScale {
                batch: d[0],
                channels: c,
                hidden: r,
                plane_len: d[2..].iter().product(),
            },
            vec![x, means, fc1_weight, fc1_bias, fc2_weight, fc2_bias],
            d,
            DType::F32,
        )
    }

    /// `F.interpolate(x, size=out_size, mode="bilinear", align_corners=…)`.
    ///
    /// # Shapes
    /// `(B, C, H, W)` → `(B, C, out_h, out_w)`.
    pub fn upsample_bilinear(
        &mut self,
        x: Value,
        out_size: [usize; 2],
        align_corners: bool,
    ) -> Result<Value, GraphError> {
        let op = "upsample_bilinear";
        let (b, c, size, rank) = self.spatial(op, x)?;
        if rank != 2 || out_size.contains(&0) {
            return Err(self.shape_err(
                op,
                "x and out_size",
                "(B, C, H, W) and a positive size",
                format!("{} to {out_size:?}", dims_string(self.shape(x))),
            ));
        }
        self.push_node(
            op,
            Op::UpsampleBilinear {
                planes: b * c,
                in_size: [size[1], size[2]],
                out_size,
                align_corners,
            },
            vec![x],
            vec![b, c, out_size[0], out_size[1]],
            DType::F32,
        )
    }

    /// Inference batch norm over channel axis 1: `(x − mean) / √(var + eps) · weight + bias`
    /// (two broadcast elementwise kernels). Models fold batch norm into the preceding
    /// convolution at load time instead where there is one.
    ///
    /// # Shapes
    /// `x (B, C, ...)`, `mean`, `var`, `weight`, `bias (C,)` → like `x`.
    pub fn batch_norm(
        &mut self,
        x: Value,
        mean: Value,
        var: Value,
        weight: Value,
        bias: Value,
        eps: f32,
    ) -> Result<Value, GraphError> {
        let op = "batch_norm";
        self.require_f32(op, "x", x)?;
        self.require_eps(op, eps)?;
        let d = self.shape(x).to_vec();
        if d.len() < 2 {
            return Err(self.shape_err(op, "x", "(B, C, ...)", dims_string(&d)));
        }
        let c = d[1];
        for (name, v) in [("mean", mean), ("var", var), ("weight", weight), ("bias", bias)] {
            if self.shape(v) != [c] {
                return Err(self.shape_err(op, name, format!("({c},)"), dims_string(self.shape(v))));
            }
        }
        let mut view = vec![c as isize];
        view.extend(std::iter::repeat_n(1, d.len() - 2));
        let inv = self.activation(var, UnaryOp::AddScalar(eps))?;
        let inv = self.activation(inv, UnaryOp::Rsqrt)?;
        let scale = self.binary(BinaryOp::Mul, weight, inv)?;
        let shifted = self.binary(BinaryOp::Mul, mean, scale)?;
        let shift = self.binary(BinaryOp::Sub, bias, shifted)?;
        let scale = self.reshape(scale, &view)?;
        let shift = self.reshape(shift, &view)?;
        let y = self.binary(BinaryOp::Mul, x, scale)?;
        self.binary(BinaryOp::Add, y, shift)
    }
}

/// Longest plane [`Graph::global_avg_pool`] reduces with one invocation per plane (the
/// `reduce` kernel); larger planes take a workgroup each.
const CHANNEL_MEAN_ROW_MAX_LEN: usize = 1024;

/// Channels (in and out) from which a 1 × 1 convolution runs as [`Graph`]'s matmul: smaller
/// layers (a mobile network's 8-channel heads) keep the `pointwise_conv` kernel, whose
/// channel blocks fit them.
const POINTWISE_MATMUL_MIN_CHANNELS: usize = 16;

/// A convolution that is a plain matmul per image: 1 × 1 (× 1) taps, stride 1, no padding,
/// one group, at least [`POINTWISE_MATMUL_MIN_CHANNELS`] channels in and out.
fn is_pointwise(geo: &ConvGeometry) -> bool {
    geo.in_channels >= POINTWISE_MATMUL_MIN_CHANNELS
        && geo.out_channels >= POINTWISE_MATMUL_MIN_CHANNELS
        && geo.groups == 1
        && geo.kernel == [1, 1, 1]
        && geo.stride == [1, 1, 1]
        && geo.padding == [0, 0, 0]
        && geo.in_size == geo.out_size
}
