//! The viewer's live inputs on the test adapter: a sequence (rgb/ and depth/ subfolders) played
//! through the whole window's timeline, and a point cloud opened while it runs (the path a
//! drop or the dialog takes), each replacing what the panels show.

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use common::egui::Vec2;
use egui_kittest::kittest::Queryable;
use posefuse_viewer::frames::Sequence;
use posefuse_viewer::{Viewer, ViewerOptions};

fn write_sequence(dir: &Path) {
    for (i, (w, h)) in [(64u32, 48u32), (32, 32)].into_iter().enumerate() {
        std::fs::create_dir_all(dir.join("rgb")).unwrap();
        std::fs::create_dir_all(dir.join("depth")).unwrap();
        image::RgbImage::from_pixel(w, h, image::Rgb([200, 40 * i as u8, 30]))
            .save(dir.join(format!("rgb/{i:03}.png")))
            .unwrap();
        image::ImageBuffer::<image::Luma<u16>, _>::from_fn(w, h, |x, _| image::Luma([1000 + 20 * x as u16]))
            .save(dir.join(format!("depth/{i:03}.png")))
            .unwrap();
    }
}

/// Steps the harness until `done` holds for the viewer (the loader thread decodes meanwhile).
fn run_until(h: &mut egui_kittest::Harness<'_, Option<Viewer>>, what: &str, done: impl Fn(&Viewer) -> bool) {
    let start = Instant::now();
    while !h.state().as_ref().is_some_and(&done) {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "timed out waiting for {what}"
        );
        h.step();
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn a_sequence_plays_through_the_window_and_opened_files_replace_the_scene() {
    let dir = std::env::temp_dir().join(format!("posefuse-viewer-inputs-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    write_sequence(&dir);
    let sequence = Sequence::open(&dir).unwrap();
    assert_eq!(sequence.len(), 2);
    let options = ViewerOptions {
        sequence: Some(sequence),
        ..Default::default()
    };
    let rs = common::render_state();
    let rs_app = rs.clone();
    let mut options = Some(options);
    let mut h = egui_kittest::Harness::builder()
        .with_size(Vec2::new(900.0, 600.0))
        .renderer(egui_kittest::wgpu::WgpuTestRenderer::from_render_state(rs))
        .build_ui_state(
            move |ui, state: &mut Option<Viewer>| {
                let v = state.get_or_insert_with(|| Viewer::new(ui.ctx(), &rs_app, options.take().unwrap()));
                v.ui(ui);
            },
            None,
        );
    run_until(&mut h, "the first frame", |v| {
        v.shown_sizes() == (Some((64, 48)), Some((64, 48)))
    });
    assert!(
        h.query_by_label_contains("1 / 2  000").is_some(),
        "the timeline names frame 1"
    );
    // The depth's cloud is the engine's, one point per pixel.
    assert_eq!(h.state().as_ref().unwrap().point_count(), 64 * 48);
    h.state_mut().as_mut().unwrap().inputs().playback().unwrap().seek(1);
    run_until(&mut h, "the second frame", |v| {
        v.shown_sizes() == (Some((32, 32)), Some((32, 32)))
    });
    h.run_steps(2);
    assert!(
        h.query_by_label_contains("2 / 2  001").is_some(),
        "the timeline follows"
    );
    assert_eq!(h.state().as_ref().unwrap().point_count(), 32 * 32);

    // A cloud opened while it runs (a drop or the dialog): added to the shown frame.
    let cloud = dir.join("scan.bin");
    let xyzi: Vec<u8> = (0..500)
        .flat_map(|i| [i as f32 * 0.01, 1.0, 0.5, 1.0])
        .flat_map(f32::to_le_bytes)
        .collect();
    std::fs::write(&cloud, xyzi).unwrap();
    h.state_mut().as_mut().unwrap().inputs().open(cloud.clone());
    run_until(&mut h, "the cloud", |v| v.point_count() == 500 + 32 * 32);
    h.run_steps(2);
    assert!(h.query_by_label_contains("opened point cloud").is_some());
    assert_eq!(
        h.state().as_ref().unwrap().shown_sizes().0,
        Some((32, 32)),
        "the frame stays"
    );

    // What cannot be opened is one line in the bar, and the scene stays.
    h.state_mut().as_mut().unwrap().inputs().open(dir.join("missing.ply"));
    h.run_steps(3);
    assert!(h
        .query_by_label_contains("missing.ply: no such file or folder")
        .is_some());
    assert_eq!(h.state().as_ref().unwrap().point_count(), 500 + 32 * 32);
    std::fs::remove_dir_all(&dir).unwrap();
}
