//! The depth map as a 3-D point cloud, back-projected by the engine on the shared device and
//! drawn by the 3-D view straight from the engine's output buffer: the embedding path with no
//! host copy (the depth goes up once, the points never come down).
//!
//! The graph is one broadcast multiply, `points (H·W, 3) = depth (H·W, 1) · rays (H·W, 3)`, with
//! the pinhole rays `((u − cx) / fx, 1, −(v − cy) / fy)` in the 3-D view's z-up frame (the
//! camera's x right, z forward as the view's y, y down as −z) for pixel centres (u, v) = (x, y).
//! Pixels without depth give the origin, which the view's vertex shader drops.

use posefuse::engine::{CompiledGraph, ExecError, Gpu, Graph, GraphError, Tensor};

use crate::scene::Depth;

/// Pinhole intrinsics in pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    /// Focal length along x.
    pub fx: f32,
    /// Focal length along y.
    pub fy: f32,
    /// Principal point x.
    pub cx: f32,
    /// Principal point y.
    pub cy: f32,
}

impl Intrinsics {
    /// A guess for a `width` × `height` frame without calibration: fx = fy = the longer side
    /// (about 53° across it), the principal point at the centre.
    pub fn guess(width: usize, height: usize) -> Self {
        let f = width.max(height) as f32;
        Intrinsics {
            fx: f,
            fy: f,
            cx: width as f32 / 2.0,
            cy: height as f32 / 2.0,
        }
    }
}

/// An error building or running the back-projection.
#[derive(Debug, thiserror::Error)]
pub enum CloudError {
    /// The graph could not be built.
    #[error(transparent)]
    Graph(#[from] GraphError),
    /// The graph could not be compiled or run.
    #[error(transparent)]
    Exec(#[from] ExecError),
}

/// The compiled back-projection and its output on the GPU.
pub struct DepthCloud {
    graph: CompiledGraph,
    points: usize,
    /// The depth size and camera the graph's rays were made for.
    size: (usize, usize),
    intrinsics: Intrinsics,
}

impl DepthCloud {
    /// Compiles the graph for `depth`'s size, uploads the depth and the rays once and submits
    /// the run (no wait: the 3-D view's later submission sees the result, in queue order).
    pub fn new(gpu: &Gpu, depth: &Depth, k: Intrinsics) -> Result<Self, CloudError> {
        let n = depth.width * depth.height;
        let mut g = Graph::new();
        let d = g.input("depth", &[n, 1])?;
        let rays = g.input("rays", &[n, 3])?;
        let p = g.mul(d, rays)?;
        g.output("points", p)?;
        let mut graph = CompiledGraph::compile(gpu, &g)?;
        let mut r = Vec::with_capacity(n * 3);
        for y in 0..depth.height {
            for x in 0..depth.width {
                r.extend_from_slice(&[(x as f32 - k.cx) / k.fx, 1.0, -(y as f32 - k.cy) / k.fy]);
            }
        }
        graph.set_input("rays", &r)?;
        let mut cloud = DepthCloud {
            graph,
            points: n,
            size: (depth.width, depth.height),
            intrinsics: k,
        };
        cloud.set_depth(gpu, depth)?;
        Ok(cloud)
    }

    /// Whether [`set_depth`](Self::set_depth) can take a `width × height` depth seen through
    /// `k` (the compiled graph and its rays fit it).
    pub fn fits(&self, width: usize, height: usize, k: Intrinsics) -> bool {
        self.size == (width, height) && self.intrinsics == k
    }

    /// A new depth map of the same size and camera ([`fits`](Self::fits)): uploaded and the
    /// run submitted into the same output buffer, nothing recompiled.
    pub fn set_depth(&mut self, gpu: &Gpu, depth: &Depth) -> Result<(), CloudError> {
        let valid: Vec<f32> = depth
            .metres
            .iter()
            .map(|&m| if m.is_finite() && m > 0.0 { m } else { 0.0 })
            .collect();
        self.graph.set_input("depth", &valid)?;
        let mut encoder = gpu
            .device()
            .create_command_encoder(&posefuse::engine::wgpu::CommandEncoderDescriptor {
                label: Some("posefuse-viewer depth cloud"),
            });
        self.graph.encode(&mut encoder)?;
        gpu.queue().submit([encoder.finish()]);
        Ok(())
    }

    /// The points on the GPU: the engine's output buffer (`VERTEX` usage), offset and shape
    /// `(H·W, 3)`, stride 12.
    pub fn points(&self) -> Result<Tensor, CloudError> {
        Ok(self.graph.output("points")?)
    }

    /// Number of points (H·W, including pixels without depth).
    pub fn len(&self) -> usize {
        self.points
    }

    /// Whether there are no points (never: a depth map has at least one pixel).
    pub fn is_empty(&self) -> bool {
        self.points == 0
    }
}
