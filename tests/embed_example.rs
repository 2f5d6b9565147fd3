//! `examples/embed.rs`, the embedding application, run headless under Xvfb for a few frames:
//! a winit window, a wgpu surface on lavapipe, SMPL recorded into each frame's encoder and drawn
//! from the engine's vertex buffer. It must exit cleanly and its last frame must show the mesh
//! (pixels that differ from the background). Needs `xvfb-run` (`apt-get install -y xvfb`,
//! which `.ci/run` does).

use std::path::PathBuf;
use std::process::Command;

/// `target/<profile>/examples/embed`, which `cargo test` builds beside the test binaries.
fn example() -> PathBuf {
    let exe = std::env::current_exe().expect("test binary path");
    let dir = exe.parent().and_then(|d| d.parent()).expect("target/<profile>");
    dir.join("examples")
        .join(format!("embed{}", std::env::consts::EXE_SUFFIX))
}

#[test]
fn embed_example_renders_the_mesh_under_xvfb() {
    let bin = example();
    assert!(
        bin.exists(),
        "{} was not built (cargo test builds examples)",
        bin.display()
    );
    let out = Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 640x480x24"])
        .arg(&bin)
        .args(["--frames", "4", "--check"])
        .output()
        .unwrap_or_else(|e| panic!("xvfb-run: {e} (install it: apt-get install -y xvfb)"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "exit {:?}\nstdout: {stdout}\nstderr: {stderr}",
        out.status.code()
    );
    assert!(stdout.contains("rendered 4 frames"), "{stdout}");
    let drawn: usize = stdout
        .lines()
        .find_map(|l| l.strip_prefix("drawn pixels: "))
        .unwrap_or_else(|| panic!("no pixel count (the surface could not be copied?): {stdout}"))
        .trim()
        .parse()
        .unwrap();
    // A 480 × 480 window: the body covers a good part of it, not all.
    assert!((1000..480 * 480).contains(&drawn), "{drawn} pixels drawn");
}
