//! TFLite operators onto engine ops. Each tensor becomes a [`Slot`]: a constant kept on the
//! host until an operator needs it on the device (so `DEQUANTIZE` / `DENSIFY` of a weight and
//! the layout change of a filter cost nothing at run time), or a graph value, 4-D ones stored
//! NCHW (see the module docs of [`super`]).

use std::collections::HashMap;
use std::rc::Rc;

use posefuse_engine::{ConvOptions, Graph, MemoryBudget, UnaryOp, Value, WeightReader, Weights};
use serde_json::Value as Json;

use super::{weight_key, Config, Operator, NAME};
use crate::ModelError;

/// Where a TFLite tensor is in the graph being built.
#[derive(Clone)]
enum Slot {
    /// Not produced yet (or an omitted optional input).
    Empty,
    /// Host data (f32, or i32 for shapes and paddings), TFLite's layout.
    Const { dims: Vec<usize>, data: Rc<ConstData> },
    /// A graph value. `nchw`: a 4-D NHWC tensor stored as NCHW.
    Value { v: Value, nchw: bool },
    /// An NCHW value with zero padding still to apply, `[top, bottom, left, right]` (bottom ≥
    /// top, right ≥ left): a `PAD` before a convolution becomes the convolution's padding
    /// instead of a copy; any other reader applies it first.
    Padded { v: Value, pads: [usize; 4] },
}

enum ConstData {
    F32(Vec<f32>),
    I32(Vec<i32>),
}

/// NHWC axis → NCHW axis.
const NHWC_TO_NCHW: [usize; 4] = [0, 2, 3, 1];

struct Builder<'a, 'w> {
    cfg: &'a Config,
    g: &'a mut Graph,
    reader: WeightReader<'w>,
    weights: &'w Weights,
    slots: Vec<Slot>,
}

pub(super) fn build(
    cfg: &Config,
    weights: &Weights,
    inputs: &HashMap<String, Vec<usize>>,
    budget: MemoryBudget,
) -> Result<Graph, ModelError> {
    let mut g = Graph::for_budget(budget);
    let mut values = HashMap::new();
    for &i in &cfg.inputs {
        let t = cfg.tensor(i);
        let given = crate::input_shape(NAME, inputs, &t.name, &format!("{:?}", t.shape))?;
        if given != t.shape.as_slice() {
            return Err(ModelError::input(
                NAME,
                &t.name,
                format!("{:?} (the model's fixed shape)", t.shape),
                format!("{given:?}"),
            ));
        }
        values.insert(t.name.clone(), g.input(&t.name, &t.shape)?);
    }
    let outputs = forward(&mut g, cfg, weights, &values)?;
    for &i in &cfg.outputs {
        let name = &cfg.tensor(i).name;
        g.output(name, outputs[name])?;
    }
    Ok(g)
}

pub(super) fn forward(
    g: &mut Graph,
    cfg: &Config,
    weights: &Weights,
    inputs: &HashMap<String, Value>,
) -> Result<HashMap<String, Value>, ModelError> {
    let mut b = Builder {
        cfg,
        g,
        reader: WeightReader::new(weights, NAME),
        weights,
        slots: vec![Slot::Empty; cfg.tensors.len()],
    };
    for &i in &cfg.inputs {
        let t = cfg.tensor(i);
        let v = *inputs
            .get(&t.name)
            .ok_or_else(|| ModelError::input(NAME, &t.name, format!("{:?}", t.shape), "not given"))?;
        if b.g.shape(v) != t.shape.as_slice() {
            return Err(ModelError::input(
                NAME,
                &t.name,
                format!("{:?} (the model's fixed shape)", t.shape),
                format!("{:?}", b.g.shape(v)),
            ));
        }
        let (v, nchw) = b.engine_layout(v)?;
        b.slots[i] = Slot::Value { v, nchw };
    }
    for op in &cfg.operators {
        let scope = format!("op{}_{}", op.index, op.op.to_ascii_lowercase());
        b.g.push_scope(&scope);
        let result = b.operator(op);
        b.g.pop_scope();
        result?;
    }
    let mut outputs = HashMap::new();
    for &i in &cfg.outputs {
        outputs.insert(cfg.tensor(i).name.clone(), b.logical(i)?);
    }
    b.reader.finish()?;
    Ok(outputs)
}

impl Builder<'_, '_> {
    fn bad(
        &self,
        op: &Operator,
        what: impl Into<String>,
        expected: impl Into<String>,
        found: impl Into<String>,
    ) -> ModelError {
        ModelError::config(
            NAME,
            format!("operator {} ({}) {}", op.index, op.op, what.into()),
            expected,
            found,
        )
    }

    /// A value in TFLite's layout moved to the engine's: 4-D ones go to NCHW. (value, NCHW?)
    fn engine_layout(&mut self, v: Value) -> Result<(Value, bool), ModelError> {
        if self.g.shape(v).len() == 4 {
            Ok((self.g.permute(v, &[0, 3, 1, 2])?, true))
        } else {
            Ok((v, false))
        }
    }

    fn input(&self, op: &Operator, k: usize) -> Result<i64, ModelError> {
        op.inputs
            .get(k)
            .copied()
            .filter(|&i| i >= 0)
            .ok_or_else(|| self.bad(op, format!("input {k}"), "present", "absent"))
    }

    /// The constant tensor `i` as host data, read (and checked) from the weights once.
    fn constant(&mut self, i: usize) -> Result<(Vec<usize>, Rc<ConstData>), ModelError> {
        if let Slot::Const { dims, data } = &self.slots[i] {
            return Ok((dims.clone(), data.clone()));
        }
        let t = self.cfg.tensor(i);
        if !t.constant {
            return Err(ModelError::config(
                NAME,
                format!("tensor {i} ({:?})", t.name),
                "a constant (weights, shapes and paddings are constants in these graphs)",
                "a computed tensor",
            ));
        }
        let key = weight_key(i);
        let data = if t.dtype.starts_with("int") {
            self.reader.check(&key, &t.shape);
            match self.weights.i32(&key) {
                Ok((_, d)) => ConstData::I32(d),
                // Reported by the reader's finish, with every other problem.
                Err(_) => ConstData::I32(vec![0; t.shape.iter().product()]),
            }
        } else {
            let n = t.shape.iter().product();
            ConstData::F32(self.reader.read(&key, &t.shape).unwrap_or_else(|| vec![0.0; n]))
        };
        let data = Rc::new(data);
        self.slots[i] = Slot::Const {
            dims: t.shape.clone(),
            data: data.clone(),
        };
        Ok((t.shape.clone(), data))
    }

    fn f32_const(&mut self, op: &Operator, k: usize) -> Result<(Vec<usize>, Vec<f32>), ModelError> {
        let i = self.input(op, k)? as usize;
        let (dims, data) = self.constant(i)?;
        match &*data {
            ConstData::F32(d) => Ok((dims, d.clone())),
            ConstData::I32(_) => Err(self.bad(op, format!("input {k}"), "float data", "int32")),
        }
    }

    fn i32_const(&mut self, op: &Operator, k: usize) -> Result<Vec<i32>, ModelError> {
        let i = self.input(op, k)? as usize;
        match &*self.constant(i)?.1 {
            ConstData::I32(d) => Ok(d.clone()),
            ConstData::F32(_) => Err(self.bad(op, format!("input {k}"), "int32 data", "float")),
        }
    }

    /// Tensor `i` as a graph value in the engine's layout (constants become weights).
    fn value(&mut self, i: usize) -> Result<(Value, bool), ModelError> {
        match self.slots[i].clone() {
            Slot::Value { v, nchw } => Ok((v, nchw)),
            Slot::Padded { v, pads } => {
                let [t, b, l, r] = pads;
                let v = if t + b > 0 { self.g.pad(v, 2, t, b, 0.0)? } else { v };
                let v = if l + r > 0 { self.g.pad(v, 3, l, r, 0.0)? } else { v };
                self.slots[i] = Slot::Value { v, nchw: true };
                Ok((v, true))
            }
            Slot::Const { .. } | Slot::Empty if self.cfg.tensor(i).constant => {
                let (dims, data) = self.constant(i)?;
                let ConstData::F32(d) = &*data else {
                    return Err(ModelError::config(NAME, format!("tensor {i}"), "float data", "int32"));
                };
                let v = self.g.weight(&weight_key(i), &dims, d.clone())?;
                Ok((v, false))
            }
            _ => Err(ModelError::config(
                NAME,
                format!("tensor {i}"),
                "written before it is read",
                "never written",
            )),
        }
    }

    /// Tensor `i` in TFLite's own layout.
    fn logical(&mut self, i: usize) -> Result<Value, ModelError> {
        let (v, nchw) = self.value(i)?;
        Ok(if nchw { self.g.permute(v, &[0, 2, 3, 1])? } else { v })
    }

    /// Tensor `i` as NCHW (a 4-D tensor in TFLite's layout is permuted once).
    fn nchw(&mut self, op: &Operator, i: usize) -> Result<Value, ModelError> {
        let (v, nchw) = self.value(i)?;
        if nchw {
            return Ok(v);
        }
        if self.g.shape(v).len() != 4 {
            return Err(self.bad(
                op,
                "input",
                "a 4-D (N, H, W, C) tensor",
                format!("{:?}", self.g.shape(v)),
            ));
        }
        Ok(self.g.permute(v, &[0, 3, 1, 2])?)
    }

    fn set(&mut self, op: &Operator, v: Value, nchw: bool) -> Result<(), ModelError> {
        let out = op.outputs[0];
        let want = &self.cfg.tensor(out).shape;
        let got = self.g.shape(v).to_vec();
        let logical: Vec<usize> = if nchw {
            vec![got[0], got[2], got[3], got[1]]
        } else {
            got
        };
        // A shape-less output (rank 0 in the file) takes what the operator computes.
        if !want.is_empty() && &logical != want {
            return Err(self.bad(
                op,
                "output shape",
                format!("{want:?} (the file's)"),
                format!("{logical:?}"),
            ));
        }
        self.slots[out] = Slot::Value { v, nchw };
        Ok(())
    }

    fn option<'o>(&self, op: &'o Operator, key: &str) -> Option<&'o Json> {
        op.options.get(key)
    }

    fn usize_option(&self, op: &Operator, key: &str, default: usize) -> Result<usize, ModelError> {
        match self.option(op, key) {
            None => Ok(default),
            Some(v) => v
                .as_u64()
                .map(|n| n as usize)
                .filter(|&n| n >= 1)
                .ok_or_else(|| self.bad(op, key, "a positive integer", v.to_string())),
        }
    }

    fn str_option<'o>(&self, op: &'o Operator, key: &str, default: &'o str) -> &'o str {
        self.option(op, key).and_then(Json::as_str).unwrap_or(default)
    }

    fn bool_option(&self, op: &Operator, key: &str) -> bool {
        self.option(op, key).and_then(Json::as_bool).unwrap_or(false)
    }

    /// The fused activation, split into what a convolution fuses and what follows it.
    fn activation(&self, op: &Operator) -> Result<UnaryOp, ModelError> {
        match self.str_option(op, "fused_activation_function", "NONE") {
            "NONE" => Ok(UnaryOp::None),
            "RELU" => Ok(UnaryOp::Relu),
            "RELU6" => Ok(UnaryOp::ClampedRelu(6.0)),
            "TANH" => Ok(UnaryOp::Tanh),
            other => Err(ModelError::Unsupported {
                model: NAME,
                what: "fused activations".into(),
                supported: "NONE, RELU, RELU6, TANH".into(),
                found: vec![format!("{other} (operator {} {})", op.index, op.op)],
            }),
        }
    }

    fn activate(&mut self, v: Value, act: UnaryOp) -> Result<Value, ModelError> {
        Ok(match act {
            UnaryOp::None => v,
            a => self.g.activation(v, a)?,
        })
    }

    /// (before, extra after) of TensorFlow's padding for one spatial axis.
    fn padding(
        &self,
        op: &Operator,
        size: usize,
        kernel: usize,
        stride: usize,
        dilation: usize,
    ) -> Result<(usize, usize), ModelError> {
        match self.str_option(op, "padding", "VALID") {
            "VALID" => Ok((0, 0)),
            "SAME" => {
                let span = dilation * (kernel - 1) + 1;
                let out = size.div_ceil(stride);
                let total = ((out - 1) * stride + span).saturating_sub(size);
                // TensorFlow puts the odd row after.
                Ok((total / 2, total - 2 * (total / 2)))
            }
            other => Err(self.bad(op, "padding", "SAME or VALID", other)),
        }
    }

    fn operator(&mut self, op: &Operator) -> Result<(), ModelError> {
        if op.outputs.len() != 1 {
            return Err(self.bad(op, "outputs", "one", op.outputs.len().to_string()));
        }
        match op.op.as_str() {
            "DEQUANTIZE" | "DENSIFY" => {
                // The converter stores the dense f32/f16 data of the input constant; the
                // output is the same constant.
                let i = self.input(op, 0)? as usize;
                let (dims, data) = self.constant(i)?;
                self.slots[op.outputs[0]] = Slot::Const { dims, data };
                Ok(())
            }
            "CONV_2D" | "DEPTHWISE_CONV_2D" => self.convolution(op),
            "MAX_POOL_2D" | "AVERAGE_POOL_2D" => self.pool(op),
            "ADD" | "SUB" | "MUL" => self.binary(op),
            "PAD" => self.pad(op),
            "RESHAPE" => self.reshape(op),
            "CONCATENATION" => self.concat(op),
            "RESIZE_BILINEAR" => self.resize(op),
            "DEPTH_TO_SPACE" => self.depth_to_space(op),
            "LOGISTIC" | "TANH" | "RELU" | "RELU6" => {
                let act = match op.op.as_str() {
                    "LOGISTIC" => UnaryOp::Sigmoid,
                    "TANH" => UnaryOp::Tanh,
                    "RELU" => UnaryOp::Relu,
                    _ => UnaryOp::ClampedRelu(6.0),
                };
                let (v, nchw) = self.value(self.input(op, 0)? as usize)?;
                let y = self.g.activation(v, act)?;
                self.set(op, y, nchw)
            }
            other => Err(ModelError::Unsupported {
                model: NAME,
                what: "operators".into(),
                supported: super::SUPPORTED.join(", "),
                found: vec![format!("{other} (operator {})", op.index)],
            }),
        }
    }

    /// Input `i` of a convolution as NCHW and the padding still to apply to it.
    fn padded_nchw(&mut self, op: &Operator, i: usize) -> Result<(Value, [usize; 4]), ModelError> {
        if let Slot::Padded { v, pads } = self.slots[i] {
            return Ok((v, pads));
        }
        Ok((self.nchw(op, i)?, [0; 4]))
    }

    fn convolution(&mut self, op: &Operator) -> Result<(), ModelError> {
        let depthwise = op.op == "DEPTHWISE_CONV_2D";
        let (x, pads) = self.padded_nchw(op, self.input(op, 0)? as usize)?;
        let xd = self.g.shape(x).to_vec();
        let c = xd[1];
        // The sizes TFLite sees, the PAD included.
        let (h, w) = (xd[2] + pads[0] + pads[1], xd[3] + pads[2] + pads[3]);
        let (fd, filter) = self.f32_const(op, 1)?;
        if fd.len() != 4 {
            return Err(self.bad(op, "filter", "(O, KH, KW, I) or (1, KH, KW, C·M)", format!("{fd:?}")));
        }
        let (kh, kw) = (fd[1], fd[2]);
        // TFLite (O, KH, KW, I) → (O, I, KH, KW); depthwise (1, KH, KW, C·M) → (C·M, 1, KH, KW).
        let (o, per_group, groups, weight) = if depthwise {
            let m = self.usize_option(op, "depth_multiplier", 1)?;
            if fd[0] != 1 || fd[3] != c * m {
                return Err(self.bad(
                    op,
                    "filter",
                    format!("(1, KH, KW, {}) for C = {c}, multiplier {m}", c * m),
                    format!("{fd:?}"),
                ));
            }
            (fd[3], 1, c, permute4(&filter, &fd, [3, 0, 1, 2]))
        } else {
            if fd[3] == 0 || !c.is_multiple_of(fd[3]) {
                return Err(self.bad(
                    op,
                    "filter",
                    format!("(O, KH, KW, I) with I dividing C = {c}"),
                    format!("{fd:?}"),
                ));
            }
            (fd[0], fd[3], c / fd[3], permute4(&filter, &fd, [0, 3, 1, 2]))
        };
        let bias = match op.inputs.get(2).copied().filter(|&i| i >= 0) {
            Some(_) => {
                let (bd, b) = self.f32_const(op, 2)?;
                if bd != [o] {
                    return Err(self.bad(op, "bias", format!("({o},)"), format!("{bd:?}")));
                }
                Some(b)
            }
            None => None,
        };
        let stride = [
            self.usize_option(op, "stride_h", 1)?,
            self.usize_option(op, "stride_w", 1)?,
        ];
        let dilation = [
            self.usize_option(op, "dilation_h_factor", 1)?,
            self.usize_option(op, "dilation_w_factor", 1)?,
        ];
        let (ph, eh) = self.padding(op, h, kh, stride[0], dilation[0])?;
        let (pw, ew) = self.padding(op, w, kw, stride[1], dilation[1])?;
        // A folded PAD adds to the padding on each side (its far side is never the smaller).
        let [t, b, l, r] = pads;
        let options = ConvOptions::conv2d(stride, [ph + t, pw + l])
            .dilation2d(dilation)
            .groups(groups)
            .padding_end2d([eh + b - t, ew + r - l]);
        let filter_key = weight_key(self.input(op, 1)? as usize);
        let wv = self
            .g
            .weight(&format!("{filter_key}.oihw"), &[o, per_group, kh, kw], weight)?;
        let bv = match bias {
            Some(b) => Some(self.g.weight(&weight_key(self.input(op, 2)? as usize), &[o], b)?),
            None => None,
        };
        let act = self.activation(op)?;
        // ReLU and ReLU6 fuse into the convolution's epilogue; the engine adds a node for others.
        let y = self.g.convolution(x, wv, bv, &options, act)?;
        self.set(op, y, true)
    }

    fn pool(&mut self, op: &Operator) -> Result<(), ModelError> {
        let x = self.nchw(op, self.input(op, 0)? as usize)?;
        let xd = self.g.shape(x).to_vec();
        let k = [
            self.usize_option(op, "filter_height", 1)?,
            self.usize_option(op, "filter_width", 1)?,
        ];
        let s = [
            self.usize_option(op, "stride_h", 1)?,
            self.usize_option(op, "stride_w", 1)?,
        ];
        let (ph, eh) = self.padding(op, xd[2], k[0], s[0], 1)?;
        let (pw, ew) = self.padding(op, xd[3], k[1], s[1], 1)?;
        let y = if op.op == "MAX_POOL_2D" {
            self.g.max_pool_padded(x, &k, &s, &[ph, pw], &[ph + eh, pw + ew])?
        } else {
            // TFLite averages over the valid taps only; PyTorch's count_include_pad (the
            // engine's) differs wherever there is padding.
            if ph + eh + pw + ew > 0 {
                return Err(ModelError::Unsupported {
                    model: NAME,
                    what: "options".into(),
                    supported: "AVERAGE_POOL_2D without padding".into(),
                    found: vec![format!("SAME padding on {:?} (operator {})", xd, op.index)],
                });
            }
            self.g.avg_pool(x, &k, &s, &[0, 0])?
        };
        let act = self.activation(op)?;
        let y = self.activate(y, act)?;
        self.set(op, y, true)
    }

    fn binary(&mut self, op: &Operator) -> Result<(), ModelError> {
        let (a, an) = self.value(self.input(op, 0)? as usize)?;
        let (b, bn) = self.value(self.input(op, 1)? as usize)?;
        // Both NCHW: broadcast as they are. Otherwise in TFLite's layout, where its
        // broadcasting rules apply.
        let nchw = an && bn;
        let (a, b) = if nchw {
            (a, b)
        } else {
            let a = if an { self.g.permute(a, &[0, 2, 3, 1])? } else { a };
            let b = if bn { self.g.permute(b, &[0, 2, 3, 1])? } else { b };
            (a, b)
        };
        let y = match op.op.as_str() {
            "ADD" => self.g.add(a, b)?,
            "SUB" => self.g.sub(a, b)?,
            _ => self.g.mul(a, b)?,
        };
        let act = self.activation(op)?;
        let y = self.activate(y, act)?;
        let (y, nchw) = if nchw { (y, true) } else { self.engine_layout(y)? };
        self.set(op, y, nchw)
    }

    fn pad(&mut self, op: &Operator) -> Result<(), ModelError> {
        let i = self.input(op, 0)? as usize;
        let (mut v, nchw) = self.value(i)?;
        let rank = self.g.shape(v).len();
        let pads = self.i32_const(op, 1)?;
        if pads.len() != 2 * rank || pads.iter().any(|&p| p < 0) {
            return Err(self.bad(op, "paddings", format!("({rank}, 2) non-negative"), format!("{pads:?}")));
        }
        let p: Vec<usize> = pads.iter().map(|&p| p as usize).collect();
        // Zero padding of H and W only, no smaller after than before: kept for a convolution
        // to absorb (BlazePose pads before every VALID stride-2 convolution).
        if nchw && p[..2] == [0, 0] && p[6..] == [0, 0] && p[3] >= p[2] && p[5] >= p[4] {
            let out = op.outputs[0];
            let d = self.g.shape(v).to_vec();
            let logical = [d[0], d[2] + p[2] + p[3], d[3] + p[4] + p[5], d[1]];
            let want = &self.cfg.tensor(out).shape;
            if !want.is_empty() && want.as_slice() != logical {
                return Err(self.bad(
                    op,
                    "output shape",
                    format!("{want:?} (the file's)"),
                    format!("{logical:?}"),
                ));
            }
            self.slots[out] = Slot::Padded {
                v,
                pads: [p[2], p[3], p[4], p[5]],
            };
            return Ok(());
        }
        for axis in 0..rank {
            let (before, after) = (pads[2 * axis] as usize, pads[2 * axis + 1] as usize);
            if before + after > 0 {
                let stored = if nchw { NHWC_TO_NCHW[axis] } else { axis };
                v = self.g.pad(v, stored as isize, before, after, 0.0)?;
            }
        }
        self.set(op, v, nchw)
    }

    fn reshape(&mut self, op: &Operator) -> Result<(), ModelError> {
        let x = self.logical(self.input(op, 0)? as usize)?;
        // The shape input (a −1 resolved by the reshape) and the output tensor's shape, which
        // the file states too, must agree.
        let target: Vec<isize> = match op.inputs.get(1).copied().filter(|&i| i >= 0) {
            Some(_) => self.i32_const(op, 1)?.iter().map(|&d| d as isize).collect(),
            None => match self.option(op, "new_shape") {
                Some(v) => serde_json::from_value(v.clone())
                    .map_err(|_| self.bad(op, "new_shape", "a list of integers", v.to_string()))?,
                None => self
                    .cfg
                    .tensor(op.outputs[0])
                    .shape
                    .iter()
                    .map(|&d| d as isize)
                    .collect(),
            },
        };
        let want = target;
        let y = self.g.reshape(x, &want)?;
        let (y, nchw) = self.engine_layout(y)?;
        self.set(op, y, nchw)
    }

    fn concat(&mut self, op: &Operator) -> Result<(), ModelError> {
        let ids: Vec<usize> = op.inputs.iter().filter(|&&i| i >= 0).map(|&i| i as usize).collect();
        let mut vals = Vec::with_capacity(ids.len());
        let mut all_nchw = true;
        for &i in &ids {
            let (v, n) = self.value(i)?;
            all_nchw &= n;
            vals.push((v, n));
        }
        let rank = self.cfg.tensor(ids[0]).shape.len() as i64;
        let axis = self.option(op, "axis").and_then(Json::as_i64).unwrap_or(0);
        let axis = if axis < 0 { axis + rank } else { axis };
        if !(0..rank.max(1)).contains(&axis) {
            return Err(self.bad(op, "axis", format!("-{rank} to {}", rank - 1), axis.to_string()));
        }
        let (values, nchw, stored) = if all_nchw {
            (
                vals.into_iter().map(|(v, _)| v).collect::<Vec<_>>(),
                true,
                NHWC_TO_NCHW[axis as usize],
            )
        } else {
            let mut out = Vec::new();
            for (v, n) in vals {
                out.push(if n { self.g.permute(v, &[0, 2, 3, 1])? } else { v });
            }
            (out, false, axis as usize)
        };
        let y = self.g.concat(&values, stored as isize)?;
        let act = self.activation(op)?;
        let y = self.activate(y, act)?;
        let (y, nchw) = if nchw { (y, true) } else { self.engine_layout(y)? };
        self.set(op, y, nchw)
    }

    fn resize(&mut self, op: &Operator) -> Result<(), ModelError> {
        let x = self.nchw(op, self.input(op, 0)? as usize)?;
        let size = self.i32_const(op, 1)?;
        if size.len() != 2 || size.iter().any(|&s| s < 1) {
            return Err(self.bad(op, "size", "(2,) positive (H, W)", format!("{size:?}")));
        }
        let align = self.bool_option(op, "align_corners");
        let half = self.bool_option(op, "half_pixel_centers");
        // half_pixel_centers is PyTorch's align_corners=False; TF's legacy mode (neither) maps
        // output i to input i · in / out, which no engine kernel implements.
        let align_corners = match (align, half) {
            (true, false) => true,
            (false, true) => false,
            _ => {
                return Err(ModelError::Unsupported {
                    model: NAME,
                    what: "options".into(),
                    supported: "RESIZE_BILINEAR with half_pixel_centers or align_corners".into(),
                    found: vec![format!(
                        "align_corners {align}, half_pixel_centers {half} (operator {})",
                        op.index
                    )],
                })
            }
        };
        let y = self
            .g
            .upsample_bilinear(x, [size[0] as usize, size[1] as usize], align_corners)?;
        self.set(op, y, true)
    }

    fn depth_to_space(&mut self, op: &Operator) -> Result<(), ModelError> {
        let x = self.nchw(op, self.input(op, 0)? as usize)?;
        let d = self.g.shape(x).to_vec();
        let b = self.usize_option(op, "block_size", 1)?;
        if !d[1].is_multiple_of(b * b) {
            return Err(self.bad(
                op,
                "block_size",
                format!("a block whose square divides C = {}", d[1]),
                b.to_string(),
            ));
        }
        let co = d[1] / (b * b);
        // NHWC channel (i·b + j)·Co + c goes to pixel (h·b + i, w·b + j): in NCHW, split C
        // into (i, j, c) and interleave i with H and j with W.
        let (n, h, w) = (d[0] as isize, d[2] as isize, d[3] as isize);
        let (bi, ci) = (b as isize, co as isize);
        let y = self.g.reshape(x, &[n, bi, bi, ci, h, w])?;
        let y = self.g.permute(y, &[0, 3, 4, 1, 5, 2])?;
        let y = self.g.reshape(y, &[n, ci, h * bi, w * bi])?;
        self.set(op, y, true)
    }
}

/// A 4-D row-major tensor permuted: output axis k is input axis `perm[k]`.
fn permute4(data: &[f32], dims: &[usize], perm: [usize; 4]) -> Vec<f32> {
    let strides = [dims[1] * dims[2] * dims[3], dims[2] * dims[3], dims[3], 1];
    let od = perm.map(|p| dims[p]);
    let mut out = Vec::with_capacity(data.len());
    for a in 0..od[0] {
        for b in 0..od[1] {
            for c in 0..od[2] {
                for e in 0..od[3] {
                    let idx = [a, b, c, e];
                    let mut src = 0;
                    for k in 0..4 {
                        src += idx[k] * strides[perm[k]];
                    }
                    out.push(data[src]);
                }
            }
        }
    }
    out
}
