//! Shapes, element types and standalone GPU tensors.

use std::fmt;
use std::future::Future;
use std::pin::Pin;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll, Waker};
use std::time::{Duration, Instant};

use crate::device::Gpu;

/// Largest rank a tensor may have. PyTorch layouts up to NCDHW need 5; window partitions
/// (B, H/p, p, W/p, p, C) need 6; kernels index up to 8.
pub const MAX_RANK: usize = 8;

/// Most elements one tensor may hold: kernels index elements with 32-bit integers.
pub const MAX_ELEMENTS: usize = u32::MAX as usize;

/// Errors about tensor shapes, data and transfers.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TensorError {
    /// A shape with too many dimensions.
    #[error("{what}: rank {found} exceeds the maximum {expected}")]
    Rank {
        /// Which tensor.
        what: String,
        /// The maximum rank.
        expected: usize,
        /// The rank given.
        found: usize,
    },
    /// A shape with a zero-sized dimension (unsupported: every tensor holds data).
    #[error("{what}: shape {shape:?} has a zero-sized dimension")]
    Empty {
        /// Which tensor.
        what: String,
        /// The shape given.
        shape: Vec<usize>,
    },
    /// A shape with more elements than a kernel can index (or than `usize` can count).
    #[error("{what}: shape {shape:?} has more than {limit} elements")]
    TooManyElements {
        /// Which tensor.
        what: String,
        /// The shape given.
        shape: Vec<usize>,
        /// The most elements a tensor may hold ([`MAX_ELEMENTS`]).
        limit: usize,
    },
    /// Data length does not match the shape.
    #[error("{what}: shape {shape:?} needs {expected} elements, found {found}")]
    Length {
        /// Which tensor.
        what: String,
        /// The shape.
        shape: Vec<usize>,
        /// Elements the shape needs.
        expected: usize,
        /// Elements given.
        found: usize,
    },
    /// The tensor is larger than one storage binding may be on this device.
    #[error("tensor {what} needs {bytes} bytes, more than this device binds at once (max_storage_buffer_binding_size = {limit})")]
    TooLarge {
        /// Which tensor.
        what: String,
        /// Its size in bytes.
        bytes: u64,
        /// The device limit.
        limit: u64,
    },
    /// Reading the tensor back failed.
    #[error("download of {what} failed: {reason}")]
    Download {
        /// Which tensor.
        what: String,
        /// Why.
        reason: String,
    },
    /// An application's buffer that cannot hold the tensor ([`Tensor::from_buffer`]).
    #[error("tensor over a buffer: expected {expected}, found {found}")]
    Buffer {
        /// What is needed.
        expected: String,
        /// What the buffer is.
        found: String,
    },
    /// The GPU did not finish within the wait's bound (a hung or lost device, or one kept
    /// busy by other work).
    #[error("download of {what}: the GPU did not finish within {seconds} s")]
    Timeout {
        /// Which tensor.
        what: String,
        /// The bound, in seconds.
        seconds: f64,
    },
}

/// A tensor shape: dimensions in PyTorch (row-major) order.
#[derive(Clone, PartialEq, Eq, Hash)]
pub struct Shape(Vec<usize>);

impl Shape {
    /// A checked shape: rank at most [`MAX_RANK`], every dimension non-zero.
    pub fn new(dims: &[usize], what: &str) -> Result<Self, TensorError> {
        if dims.len() > MAX_RANK {
            return Err(TensorError::Rank {
                what: what.to_string(),
                expected: MAX_RANK,
                found: dims.len(),
            });
        }
        if dims.contains(&0) {
            return Err(TensorError::Empty {
                what: what.to_string(),
                shape: dims.to_vec(),
            });
        }
        // Kernels address elements with u32 indices, so a larger tensor cannot be indexed (and a
        // product that overflows usize is caught here rather than wrapping to a small size).
        let numel = dims.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d));
        if numel.is_none_or(|n| n > MAX_ELEMENTS) {
            return Err(TensorError::TooManyElements {
                what: what.to_string(),
                shape: dims.to_vec(),
                limit: MAX_ELEMENTS,
            });
        }
        Ok(Self(dims.to_vec()))
    }

    pub(crate) fn from_vec_unchecked(dims: Vec<usize>) -> Self {
        Self(dims)
    }

    /// The dimensions.
    pub fn dims(&self) -> &[usize] {
        &self.0
    }

    /// Number of dimensions.
    pub fn rank(&self) -> usize {
        self.0.len()
    }

    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.0.iter().product()
    }

    /// Contiguous row-major strides, in elements.
    pub fn strides(&self) -> Vec<usize> {
        let mut s = vec![1; self.0.len()];
        for i in (0..self.0.len().saturating_sub(1)).rev() {
            s[i] = s[i + 1] * self.0[i + 1];
        }
        s
    }
}

impl fmt::Debug for Shape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:?}", self.0)
    }
}

impl fmt::Display for Shape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:?}", self.0)
    }
}

/// Element type of a tensor. Weights of any float type are converted to `F32` on load;
/// `I32` holds indices (argmax, index_select).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DType {
    /// 32-bit float.
    F32,
    /// 32-bit signed integer.
    I32,
}

impl DType {
    /// Bytes per element (both are 4).
    pub fn size(self) -> usize {
        4
    }
}

/// A contiguous tensor living in a GPU buffer, possibly at an offset.
///
/// Outputs of a compiled graph are `Tensor`s: an application can bind [`Tensor::buffer`]
/// (with [`Tensor::offset`] and [`Tensor::size`]) directly, e.g. as a vertex buffer, without a
/// download.
#[derive(Clone, Debug)]
pub struct Tensor {
    buffer: wgpu::Buffer,
    offset: u64,
    shape: Shape,
    dtype: DType,
}

pub(crate) fn storage_usages() -> wgpu::BufferUsages {
    wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST
}

impl Tensor {
    pub(crate) fn from_parts(buffer: wgpu::Buffer, offset: u64, shape: Shape, dtype: DType) -> Self {
        Self {
            buffer,
            offset,
            shape,
            dtype,
        }
    }

    /// A tensor over an application's buffer, without a copy: `dims` of `dtype` starting
    /// `offset` bytes in (e.g. a point cloud or frame a renderer already has on the GPU). Feed it
    /// to a graph with [`CompiledGraph::set_input_tensor`](crate::CompiledGraph::set_input_tensor)
    /// (a GPU copy), or read it with [`Tensor::download`].
    ///
    /// # Errors
    /// [`TensorError::Buffer`] when the buffer lacks `COPY_SRC` usage, the offset is not a
    /// multiple of 4, or the tensor does not fit inside the buffer; shape errors as
    /// [`Shape::new`].
    ///
    /// # Shapes
    /// Any shape of at most [`MAX_RANK`] dimensions and [`MAX_ELEMENTS`] elements.
    pub fn from_buffer(buffer: wgpu::Buffer, offset: u64, dims: &[usize], dtype: DType) -> Result<Self, TensorError> {
        let shape = Shape::new(dims, "buffer")?;
        let bytes = (shape.numel() * dtype.size()) as u64;
        let bad = |expected: String, found: String| TensorError::Buffer { expected, found };
        if !buffer.usage().contains(wgpu::BufferUsages::COPY_SRC) {
            return Err(bad(
                "a buffer with COPY_SRC usage".into(),
                format!("{:?}", buffer.usage()),
            ));
        }
        if !offset.is_multiple_of(4) {
            return Err(bad("an offset that is a multiple of 4".into(), offset.to_string()));
        }
        if offset.checked_add(bytes).is_none_or(|end| end > buffer.size()) {
            return Err(bad(
                format!("{bytes} bytes ({shape}) from offset {offset}"),
                format!("a buffer of {} bytes", buffer.size()),
            ));
        }
        Ok(Self::from_parts(buffer, offset, shape, dtype))
    }

    /// Uploads f32 data into a new buffer.
    ///
    /// # Shapes
    /// `data.len()` must equal the product of `dims`.
    pub fn upload(gpu: &Gpu, dims: &[usize], data: &[f32]) -> Result<Self, TensorError> {
        Self::upload_bytes(gpu, dims, bytemuck::cast_slice(data), data.len(), DType::F32)
    }

    /// Uploads i32 data (indices) into a new buffer.
    pub fn upload_i32(gpu: &Gpu, dims: &[usize], data: &[i32]) -> Result<Self, TensorError> {
        Self::upload_bytes(gpu, dims, bytemuck::cast_slice(data), data.len(), DType::I32)
    }

    fn upload_bytes(gpu: &Gpu, dims: &[usize], bytes: &[u8], len: usize, dtype: DType) -> Result<Self, TensorError> {
        let shape = Shape::new(dims, "upload")?;
        if shape.numel() != len {
            return Err(TensorError::Length {
                what: "upload".into(),
                shape: dims.to_vec(),
                expected: shape.numel(),
                found: len,
            });
        }
        let limit = gpu
            .limits()
            .max_storage_buffer_binding_size
            .min(gpu.limits().max_buffer_size);
        if bytes.len() as u64 > limit {
            return Err(TensorError::TooLarge {
                what: "upload".into(),
                bytes: bytes.len() as u64,
                limit,
            });
        }
        let buffer = gpu.device().create_buffer(&wgpu::BufferDescriptor {
            label: Some("posefuse tensor"),
            size: bytes.len() as u64,
            usage: storage_usages(),
            mapped_at_creation: false,
        });
        gpu.queue().write_buffer(&buffer, 0, bytes);
        Ok(Self {
            buffer,
            offset: 0,
            shape,
            dtype,
        })
    }

    /// The buffer holding the data.
    pub fn buffer(&self) -> &wgpu::Buffer {
        &self.buffer
    }

    /// Byte offset of the first element in [`Tensor::buffer`].
    pub fn offset(&self) -> u64 {
        self.offset
    }

    /// Size of the data in bytes.
    pub fn size(&self) -> u64 {
        (self.shape.numel() * self.dtype.size()) as u64
    }

    /// The shape.
    pub fn shape(&self) -> &Shape {
        &self.shape
    }

    /// The element type.
    pub fn dtype(&self) -> DType {
        self.dtype
    }

    fn start_download(&self, gpu: &Gpu) -> PendingDownload {
        let staging = gpu.device().create_buffer(&wgpu::BufferDescriptor {
            label: Some("posefuse download"),
            size: self.size(),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut encoder = gpu.device().create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("download"),
        });
        encoder.copy_buffer_to_buffer(&self.buffer, self.offset, &staging, 0, self.size());
        gpu.queue().submit([encoder.finish()]);
        PendingDownload::new(gpu.clone(), staging, format!("tensor {}", self.shape))
    }

    /// Downloads the data as raw 32-bit words, blocking until the GPU is done.
    pub fn download_words_blocking(&self, gpu: &Gpu) -> Result<Vec<u32>, TensorError> {
        self.start_download(gpu).wait()
    }

    /// Downloads f32 data, blocking until the GPU is done.
    pub fn download_blocking(&self, gpu: &Gpu) -> Result<Vec<f32>, TensorError> {
        Ok(bytemuck::cast_vec(self.download_words_blocking(gpu)?))
    }

    /// Downloads i32 data, blocking until the GPU is done.
    pub fn download_i32_blocking(&self, gpu: &Gpu) -> Result<Vec<i32>, TensorError> {
        Ok(bytemuck::cast_vec(self.download_words_blocking(gpu)?))
    }

    /// Downloads f32 data without blocking the calling thread: the future polls the device
    /// each time it is polled and resolves once the copy has landed.
    pub fn download(&self, gpu: &Gpu) -> impl Future<Output = Result<Vec<f32>, TensorError>> + Send + 'static {
        let pending = self.start_download(gpu);
        async move { Ok(bytemuck::cast_vec(pending.await?)) }
    }
}

const MAP_PENDING: u8 = 0;
const MAP_DONE: u8 = 1;
const MAP_FAILED: u8 = 2;

/// A staging buffer being mapped for reading; resolves to its words. Dropping it before the
/// data was taken unmaps the buffer (cancelling a pending map), so the buffer can be reused.
pub(crate) struct PendingDownload {
    gpu: Gpu,
    staging: Option<wgpu::Buffer>,
    len: u64,
    state: Arc<AtomicU8>,
    /// Woken by the map callback (which runs inside whichever `device.poll` sees the work done).
    waker: Arc<Mutex<Option<Waker>>>,
    what: String,
}

impl PendingDownload {
    /// Starts mapping the first `len` bytes of `staging` (whose copy was already submitted).
    pub(crate) fn new(gpu: Gpu, staging: wgpu::Buffer, what: String) -> Self {
        let len = staging.size();
        Self::with_len(gpu, staging, len, what)
    }

    pub(crate) fn with_len(gpu: Gpu, staging: wgpu::Buffer, len: u64, what: String) -> Self {
        gpu.count_download();
        let state = Arc::new(AtomicU8::new(MAP_PENDING));
        let waker: Arc<Mutex<Option<Waker>>> = Arc::default();
        let (s, w) = (state.clone(), waker.clone());
        staging.slice(..len).map_async(wgpu::MapMode::Read, move |r| {
            s.store(if r.is_ok() { MAP_DONE } else { MAP_FAILED }, Ordering::Release);
            if let Some(w) = w.lock().unwrap_or_else(|e| e.into_inner()).take() {
                w.wake();
            }
        });
        Self {
            gpu,
            staging: Some(staging),
            len,
            state,
            waker,
            what,
        }
    }

    /// Registers `waker` to be woken when the data lands (by the map callback).
    pub(crate) fn set_waker(&self, waker: &Waker) {
        *self.waker.lock().unwrap_or_else(|e| e.into_inner()) = Some(waker.clone());
    }

    /// Blocks until the data is ready or `timeout` has passed (`None`: no bound); `Ok(false)`
    /// on timeout, the download still pending.
    pub(crate) fn wait_ready(&self, timeout: Option<Duration>) -> Result<bool, TensorError> {
        let deadline = timeout.map(|t| Instant::now() + t);
        // Another thread polling the same device may be the one that runs our map callback,
        // so the work can be done while the flag is not yet set: poll until it is.
        while self.state.load(Ordering::Acquire) == MAP_PENDING {
            let left = match deadline {
                None => None,
                Some(d) => match d.checked_duration_since(Instant::now()) {
                    Some(left) if !left.is_zero() => Some(left),
                    _ => return Ok(false),
                },
            };
            match self.gpu.device().poll(wgpu::PollType::Wait {
                submission_index: None,
                timeout: left,
            }) {
                Ok(_) | Err(wgpu::PollError::Timeout) => {}
                Err(e) => return Err(self.fail(e.to_string())),
            }
            if self.state.load(Ordering::Acquire) == MAP_PENDING {
                std::thread::yield_now();
            }
        }
        Ok(true)
    }

    /// Blocks until the data is ready (at most `timeout`) and returns it.
    pub(crate) fn wait_for(mut self, timeout: Option<Duration>) -> Result<Vec<u32>, TensorError> {
        if !self.wait_ready(timeout)? {
            return Err(TensorError::Timeout {
                what: self.what.clone(),
                seconds: timeout.unwrap_or_default().as_secs_f64(),
            });
        }
        self.take()
    }

    /// Non-blocking: polls the device once and reports whether the data is ready.
    pub(crate) fn is_ready(&self) -> bool {
        if self.state.load(Ordering::Acquire) == MAP_PENDING {
            let _ = self.gpu.device().poll(wgpu::PollType::Poll);
        }
        self.state.load(Ordering::Acquire) != MAP_PENDING
    }

    fn fail(&self, reason: impl Into<String>) -> TensorError {
        TensorError::Download {
            what: self.what.clone(),
            reason: reason.into(),
        }
    }

    /// Takes the data once mapped (call only when [`PendingDownload::is_ready`]).
    pub(crate) fn take(&mut self) -> Result<Vec<u32>, TensorError> {
        let Some(staging) = self.staging.take() else {
            return Err(self.fail("already taken"));
        };
        if self.state.load(Ordering::Acquire) != MAP_DONE {
            staging.unmap();
            return Err(self.fail("buffer mapping failed (device lost?)"));
        }
        let words = match staging.get_mapped_range(..self.len) {
            Ok(view) => Ok(bytemuck::pod_collect_to_vec::<u8, u32>(&view)),
            Err(e) => Err(self.fail(e.to_string())),
        };
        staging.unmap();
        words
    }

    /// Blocks until the data is ready and returns it (no bound: for the engine's own
    /// device; [`PendingDownload::wait_for`] bounds it).
    pub(crate) fn wait(self) -> Result<Vec<u32>, TensorError> {
        self.wait_for(None)
    }
}

impl Drop for PendingDownload {
    fn drop(&mut self) {
        if let Some(staging) = self.staging.take() {
            staging.unmap();
        }
    }
}

impl Future for PendingDownload {
    type Output = Result<Vec<u32>, TensorError>;
    fn poll(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Self::Output> {
        if self.is_ready() {
            Poll::Ready(self.take())
        } else {
            cx.waker().wake_by_ref();
            Poll::Pending
        }
    }
}
