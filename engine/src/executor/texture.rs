//! Inputs straight from an application's GPU: a texture it already uploaded (a camera frame)
//! or a buffer, copied or converted on the GPU with no host round trip.

use crate::kernels::{groups_for, lanes, KernelId, KernelKey, TextureParams};
use crate::tensor::DType;

use super::{fold_grid, CompiledGraph, ExecError};

/// How a texture's pixels fill an f32 input ([`CompiledGraph::set_input_texture`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum PixelLayout {
    /// Channels-last `(H, W, 3)` (or `(1, H, W, 3)`): the person crop's `frame`.
    Hwc,
    /// Planes `(3, H, W)` (or `(1, 3, H, W)`): an image model's `image`.
    Chw,
}

impl CompiledGraph {
    /// Fills f32 input `name` from the RGB of `texture` (RGBA8 or BGRA8, unorm: values 0..1,
    /// times `scale`, e.g. 255 for the person crop's 0..255 frame), on the GPU: one dispatch
    /// submitted now, before the next run (no host copy, no wait). The texture needs
    /// `TEXTURE_BINDING` usage; mip level 0 of layer 0 is read.
    ///
    /// # Errors
    /// [`ExecError::TextureInput`] for a format, usage, dimension or size that does not fit
    /// the input (`Rgba8UnormSrgb` / `Bgra8UnormSrgb` too: a shader would read them
    /// linearised, not as stored); [`ExecError::UnknownInput`], [`ExecError::Device`].
    pub fn set_input_texture(
        &mut self,
        name: &str,
        texture: &wgpu::Texture,
        layout: PixelLayout,
        scale: f32,
    ) -> Result<(), ExecError> {
        let i = self.input_index(name)?;
        let slot = &self.inputs[i];
        let bad = |what: &str, expected: String, found: String| ExecError::TextureInput {
            name: name.into(),
            what: what.into(),
            expected,
            found,
        };
        let format = texture.format();
        if !matches!(
            format,
            wgpu::TextureFormat::Rgba8Unorm | wgpu::TextureFormat::Bgra8Unorm
        ) {
            return Err(bad("format", "Rgba8Unorm or Bgra8Unorm".into(), format!("{format:?}")));
        }
        if !texture.usage().contains(wgpu::TextureUsages::TEXTURE_BINDING) {
            return Err(bad("usage", "TEXTURE_BINDING".into(), format!("{:?}", texture.usage())));
        }
        if texture.dimension() != wgpu::TextureDimension::D2 || texture.sample_count() != 1 {
            return Err(bad(
                "dimension",
                "a single-sampled 2-D texture".into(),
                format!("{:?}, {} samples", texture.dimension(), texture.sample_count()),
            ));
        }
        if !scale.is_finite() {
            return Err(bad("scale", "a finite number".into(), scale.to_string()));
        }
        let (h, w) = (texture.height() as usize, texture.width() as usize);
        let dims = slot.shape.dims();
        let fits = match layout {
            PixelLayout::Hwc => dims == [h, w, 3] || dims == [1, h, w, 3],
            PixelLayout::Chw => dims == [3, h, w] || dims == [1, 3, h, w],
        };
        if slot.dtype != DType::F32 || !fits {
            return Err(bad(
                "size",
                format!("input {:?} {} ({layout:?})", slot.dtype, slot.shape),
                format!("a {w}×{h} texture"),
            ));
        }
        let gpu = self.gpu.clone();
        let device = gpu.device();
        let key = KernelKey::new(KernelId::TextureToRgb);
        let pipeline = gpu.pipeline(&key)?;
        let params = TextureParams {
            height: h as u32,
            width: w as u32,
            planar: (layout == PixelLayout::Chw) as u32,
            scale,
            ..Default::default()
        };
        let uniform = self.texture_params.get_or_insert_with(|| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("texture input parameters"),
                size: std::mem::size_of::<TextureParams>() as u64,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        });
        gpu.queue().write_buffer(uniform, 0, bytemuck::bytes_of(&params));
        let slot = &self.inputs[i];
        let view = texture.create_view(&wgpu::TextureViewDescriptor {
            base_mip_level: 0,
            mip_level_count: Some(1),
            base_array_layer: 0,
            array_layer_count: Some(1),
            dimension: Some(wgpu::TextureViewDimension::D2),
            ..Default::default()
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("texture input"),
            layout: &pipeline.layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: uniform.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::TextureView(&view),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: slot.buffer.as_entire_binding(),
                },
            ],
        });
        // Folded into a 2-D grid as graph dispatches are (a 4K frame is 32 400 groups).
        let max_dim = gpu.limits().max_compute_workgroups_per_dimension;
        let Some((x, y)) = fold_grid(groups_for(h * w, KernelId::TextureToRgb), max_dim) else {
            return Err(bad(
                "size",
                format!(
                    "at most {} pixels",
                    (max_dim as u64).pow(2) * lanes(KernelId::TextureToRgb) as u64
                ),
                format!("{w}×{h}"),
            ));
        };
        let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("texture input"),
        });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("texture_to_rgb"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&pipeline.pipeline);
            pass.set_bind_group(0, &bind_group, &[]);
            pass.dispatch_workgroups(x, y, 1);
        }
        gpu.queue().submit([enc.finish()]);
        self.inputs_set[i] = true;
        Ok(())
    }
}
