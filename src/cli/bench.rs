//! `posefuse bench`: the ViT encoder on the bundled sample image with seeded random weights,
//! timed (cold start, warm runs, memory, the profile): the engine's smoke benchmark. The
//! tokens mean nothing.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use posefuse::engine::{CompiledGraph, Gpu, Weights};
use posefuse::models;
use serde_json::json;

use super::args::{ProfileArgs, ReportArgs, VitSize};
use super::error::{CliError, Result};
use super::io::{self, Inputs};
use super::report::{self, Profile, Timings};

/// `posefuse bench`.
#[derive(clap::Args)]
pub struct BenchArgs {
    /// Image to encode (resized to 256x192, ImageNet-normalised); default: the bundled
    /// assets/sample_256x192.png.
    #[arg(long, value_name = "PATH")]
    image: Option<PathBuf>,
    /// ViT size.
    #[arg(long, value_enum, default_value_t = VitSize::Small)]
    size: VitSize,
    /// Timed runs after the first (upload + compute + download).
    #[arg(long, alias = "bench", value_name = "N", default_value_t = 3)]
    runs: u32,
    #[command(flatten)]
    profile: ProfileArgs,
    #[command(flatten)]
    report: ReportArgs,
}

/// The image as a (3, h, w) ImageNet-normalised tensor.
fn load_image(path: &Path, h: u32, w: u32) -> Result<Vec<f32>> {
    let img = io::open_image(path)?.to_rgb8();
    let img = image::imageops::resize(&img, w, h, image::imageops::FilterType::Triangle);
    let (mean, std) = (models::IMAGENET_MEAN, models::IMAGENET_STD);
    let mut out = vec![0f32; (3 * h * w) as usize];
    for (x, y, p) in img.enumerate_pixels() {
        for c in 0..3 {
            // CHW.
            out[(c as u32 * h * w + y * w + x) as usize] = (p[c] as f32 / 255.0 - mean[c]) / std[c];
        }
    }
    Ok(out)
}

/// The ViT encoder on seeded weights: cold start, warm runs, memory, profile.
pub fn bench(a: BenchArgs) -> Result<()> {
    let path = a.image.clone().unwrap_or_else(|| {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("assets")
            .join("sample_256x192.png")
    });
    let mut files = Inputs::new().add("--image", &path).check()?;
    io::plan_outputs(&mut files, &[a.profile.trace.as_deref()])?;
    let size = a.size.name();
    let cfg = models::vit::Config::preset(size, [256, 192], 16).ok_or_else(|| CliError::Internal {
        what: format!("no ViT preset {size}"),
    })?;
    let config = json!({
        "img_size": cfg.img_size, "patch_size": cfg.patch_size, "embed_dim": cfg.embed_dim, "depth": cfg.depth,
        "num_heads": cfg.num_heads, "mlp_ratio": cfg.mlp_ratio, "qkv_bias": cfg.qkv_bias, "class_token": cfg.class_token,
    });
    let pixels = load_image(&path, 256, 192)?;
    let t_cold = Instant::now();
    let inputs = HashMap::from([("image".to_string(), vec![1, 3, 256, 192])]);
    let specs = models::expected_weights("vit", &config, &inputs, None)?;
    let weights = Weights::seeded(&specs, 7)?;
    let graph = models::build("vit", &config, &weights, &inputs)?;
    let gpu = Gpu::new()?;
    let options = a.profile.compile_options(&gpu)?;
    let mut c = CompiledGraph::compile_with(&gpu, &graph, options)?;
    c.set_input("image", &pixels)?;
    c.run()?;
    let tokens = c.read_output("tokens")?;
    let cold_ms = report::ms_since(t_cold);
    let mut times = Vec::new();
    for _ in 0..a.runs {
        let t = Instant::now();
        c.set_input("image", &pixels)?;
        c.run()?;
        c.read_output("tokens")?;
        times.push(report::ms_since(t));
    }
    let warm = Timings(times);
    let profile = if a.profile.enabled() {
        if a.runs == 0 {
            // Never the first run: it includes the driver's lazy shader compilation.
            c.set_input("image", &pixels)?;
            c.run()?;
        }
        Profile::read(&mut c)?
    } else {
        None
    };
    a.profile
        .stage_trace(&mut files, profile.as_ref(), &format!("bench vit-{size}"), &gpu)?;
    files.commit()?;
    let norm: f32 = tokens.iter().map(|v| v * v).sum::<f32>().sqrt();
    let shape = [1, cfg.tokens(), cfg.embed_dim];
    if a.report.json() {
        let mut r = report::record("bench");
        r["model"] = format!("vit-{size}/16").into();
        r["image"] = path.display().to_string().into();
        r["weights"] = "seeded random (7): timings only, the tokens are not meaningful".into();
        r["adapter"] = report::adapter_json(&gpu);
        r["cold_start_ms"] = cold_ms.into();
        r["warm"] = warm.to_json();
        r["tokens"] = json!({"shape": shape, "l2_norm": norm});
        r["memory"] = report::memory_json(c.report());
        a.profile.add_to(&mut r, profile.as_ref());
        return io::print_json(&r);
    }
    let mut s = format!(
        "posefuse demo: ViT-{size}/16 encoder at 256x192 on {}\n",
        path.display()
    );
    s += "NOTE: weights are SEEDED RANDOM (no checkpoint is bundled); this times the engine, the tokens are not meaningful.\n";
    s += &format!(
        "adapter: {} ({}, {})\n",
        gpu.adapter().name,
        gpu.adapter().backend,
        gpu.adapter().driver
    );
    s += &format!("cold start (seeded weights, build, compile, first run): {cold_ms:.0} ms\n");
    s += &format!("tokens: {shape:?}, L2 norm {norm:.3}\n");
    if a.runs > 0 {
        s += &format!(
            "warm runs: {}, median {:.1} ms (upload + compute + download)\n",
            a.runs,
            warm.median()
        );
    }
    s += &format!("memory: {}\n", c.report());
    s += &a.profile.text(profile.as_ref());
    io::print(&s)
}
