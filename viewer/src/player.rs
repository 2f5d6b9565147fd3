//! Playback of a [`crate::frames::Sequence`]: the current frame, play / pause / step / scrub,
//! and the timeline bar.

use std::time::{Duration, Instant};

use eframe::egui;

use crate::frames::{LoadedFrame, Loader, Sequence, DEFAULT_FPS};

/// Where playback stands: the current frame, playing or paused, and when the next frame is due.
///
/// The player only moves when told the shown frame is ready ([`tick`](Self::tick)'s `ready`):
/// a model slower than the frame rate slows playback down instead of queueing frames.
#[derive(Clone, Debug, PartialEq)]
pub struct Player {
    len: usize,
    index: usize,
    playing: bool,
    looping: bool,
    fps: f32,
    due: Option<Instant>,
}

impl Player {
    /// Paused on the first of `len` frames (at least 1), playing at `fps` when started.
    pub fn new(len: usize, fps: f32) -> Player {
        Player {
            len: len.max(1),
            index: 0,
            playing: false,
            looping: false,
            fps: if fps.is_finite() && fps > 0.0 { fps } else { DEFAULT_FPS },
            due: None,
        }
    }

    /// The current frame.
    pub fn index(&self) -> usize {
        self.index
    }

    /// Frames in the sequence.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Always false: a player has at least one frame.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Whether it is playing.
    pub fn is_playing(&self) -> bool {
        self.playing
    }

    /// Starts playing (from the first frame when at the last and not looping).
    pub fn play(&mut self) {
        if !self.looping && self.index + 1 == self.len {
            self.index = 0;
        }
        self.playing = true;
        self.due = None;
    }

    /// Pauses.
    pub fn pause(&mut self) {
        self.playing = false;
        self.due = None;
    }

    /// Play ↔ pause.
    pub fn toggle(&mut self) {
        if self.playing {
            self.pause()
        } else {
            self.play()
        }
    }

    /// Whether playback wraps from the last frame to the first.
    pub fn set_looping(&mut self, looping: bool) {
        self.looping = looping;
    }

    /// Playback rate in frames per second (finite, > 0; others are ignored).
    pub fn set_fps(&mut self, fps: f32) {
        if fps.is_finite() && fps > 0.0 {
            self.fps = fps;
        }
    }

    /// Playback rate.
    pub fn fps(&self) -> f32 {
        self.fps
    }

    /// Moves `delta` frames (clamped to the sequence) and pauses; whether the frame changed.
    pub fn step(&mut self, delta: isize) -> bool {
        self.pause();
        let to = (self.index as isize + delta).clamp(0, self.len as isize - 1) as usize;
        self.seek(to)
    }

    /// Goes to frame `index` (clamped); whether the frame changed. Playing continues.
    pub fn seek(&mut self, index: usize) -> bool {
        let to = index.min(self.len - 1);
        let changed = to != self.index;
        self.index = to;
        self.due = None;
        changed
    }

    /// Advances when playing, the shown frame is `ready` and its time is up; whether the frame
    /// changed. At the last frame playback stops, or wraps when looping.
    pub fn tick(&mut self, now: Instant, ready: bool) -> bool {
        if !self.playing || !ready {
            return false;
        }
        let period = Duration::from_secs_f32(1.0 / self.fps);
        let due = *self.due.get_or_insert(now + period);
        if now < due {
            return false;
        }
        if self.index + 1 < self.len {
            self.index += 1;
        } else if self.looping {
            self.index = 0;
        } else {
            self.playing = false;
            self.due = None;
            return false;
        }
        // The next frame is due a period after this one was shown, not after it was due: a
        // slow frame does not make the following ones rush.
        self.due = Some(now + period);
        true
    }

    /// How long until [`tick`](Self::tick) may advance (for the repaint request), `None` when
    /// paused.
    pub fn until_due(&self, now: Instant) -> Option<Duration> {
        if !self.playing {
            return None;
        }
        Some(self.due.map_or(Duration::ZERO, |d| d.saturating_duration_since(now)))
    }

    /// The timeline: first / back / play-pause / forward / last, a scrub slider, the frame's name,
    /// the rate and a loop toggle; space and the arrow keys while no text field has focus.
    /// Whether the frame changed.
    pub fn ui(&mut self, ui: &mut egui::Ui, name: &str) -> bool {
        let mut changed = false;
        let keys = ui.ctx().memory(|m| m.focused().is_none());
        if keys {
            let (space, left, right) = ui.input(|i| {
                (
                    i.key_pressed(egui::Key::Space),
                    i.key_pressed(egui::Key::ArrowLeft),
                    i.key_pressed(egui::Key::ArrowRight),
                )
            });
            if space {
                self.toggle();
            }
            changed |= left && self.step(-1);
            changed |= right && self.step(1);
        }
        ui.horizontal(|ui| {
            if ui.button("|<").on_hover_text("first frame").clicked() {
                changed |= self.step(-(self.len as isize));
            }
            if ui.button("<").on_hover_text("previous frame (←)").clicked() {
                changed |= self.step(-1);
            }
            let label = if self.playing { "pause" } else { "play" };
            if ui.button(label).on_hover_text("play / pause (space)").clicked() {
                self.toggle();
            }
            if ui.button(">").on_hover_text("next frame (→)").clicked() {
                changed |= self.step(1);
            }
            if ui.button(">|").on_hover_text("last frame").clicked() {
                changed |= self.step(self.len as isize);
            }
            let mut at = self.index;
            let slider = egui::Slider::new(&mut at, 0..=self.len - 1)
                .show_value(false)
                .text("frame")
                .clamping(egui::SliderClamping::Always);
            if ui.add(slider).changed() {
                changed |= self.seek(at);
            }
            ui.label(format!("{} / {}  {name}", self.index + 1, self.len));
            let mut fps = self.fps;
            if ui
                .add(
                    egui::DragValue::new(&mut fps)
                        .range(0.1..=120.0)
                        .suffix(" fps")
                        .speed(0.1),
                )
                .changed()
            {
                self.set_fps(fps);
            }
            ui.checkbox(&mut self.looping, "loop");
        });
        changed
    }
}

/// A sequence being played: the [`Player`], the [`Loader`] decoding the frame it is on, and
/// what the viewer shows now. The viewer calls [`update`](Self::update) once per frame and
/// [`ui`](Self::ui) where the timeline goes.
pub struct Playback {
    /// The frames.
    pub sequence: Sequence,
    /// Where playback stands.
    pub player: Player,
    loader: Loader,
    /// The frame whose files the viewer shows (`None` before the first is decoded).
    shown: Option<usize>,
    /// Why the frame asked for last could not be read.
    error: Option<String>,
}

impl Playback {
    /// Starts on the first frame of `sequence` (decoding it at once); depth PNGs hold
    /// `units_per_metre` units per metre; `ctx` is asked to repaint when a frame is decoded.
    pub fn new(sequence: Sequence, units_per_metre: f32, ctx: &egui::Context) -> Playback {
        let ctx = ctx.clone();
        let mut loader = Loader::new(units_per_metre, move || ctx.request_repaint());
        loader.request(&sequence, 0);
        Playback {
            player: Player::new(sequence.len(), sequence.fps),
            sequence,
            loader,
            shown: None,
            error: None,
        }
    }

    /// The frame shown now (its index), `None` before the first is decoded.
    pub fn shown(&self) -> Option<usize> {
        self.shown
    }

    /// Advances playback (`ready`: the viewer has finished with the shown frame, its models
    /// included) and returns a newly decoded frame to show, never blocking. A frame that
    /// cannot be read is reported in the timeline and skipped over while playing.
    pub fn update(&mut self, now: Instant, ready: bool, ctx: &egui::Context) -> Option<LoadedFrame> {
        if self.player.tick(now, ready && !self.loader.is_loading()) {
            self.loader.request(&self.sequence, self.player.index());
        }
        if let Some(wait) = self.player.until_due(now) {
            ctx.request_repaint_after(wait);
        }
        let (index, result) = self.loader.poll()?;
        self.shown = Some(index);
        match result {
            Ok(frame) => {
                self.error = None;
                Some(frame)
            }
            Err(e) => {
                self.error = Some(format!("{}: {e}", self.sequence.frames[index].name));
                None
            }
        }
    }

    /// Goes to frame `index` (clamped) and decodes it (playing continues).
    pub fn seek(&mut self, index: usize) {
        self.player.seek(index);
        self.loader.request(&self.sequence, self.player.index());
    }

    /// Why the frame shown now could not be read (its name and the error).
    pub fn error(&self) -> Option<&str> {
        self.error.as_deref()
    }

    /// Blocks until the frame asked for last is decoded (at most `timeout`) and returns it
    /// (the screenshot mode and tests).
    pub fn wait(&mut self, timeout: Duration) -> Option<Result<LoadedFrame, String>> {
        let (index, result) = self.loader.wait(timeout)?;
        self.shown = Some(index);
        Some(result.map_err(|e| e.to_string()))
    }

    /// The timeline bar (see [`Player::ui`]) and, under it, a frame that could not be read.
    pub fn ui(&mut self, ui: &mut egui::Ui) {
        let name = self.sequence.frames[self.player.index()].name.clone();
        if self.player.ui(ui, &name) {
            self.loader.request(&self.sequence, self.player.index());
        }
        if let Some(e) = &self.error {
            ui.colored_label(egui::Color32::from_rgb(255, 90, 90), e);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_player_steps_scrubs_and_waits_for_the_frame() {
        let t0 = Instant::now();
        let ms = |n: u64| t0 + Duration::from_millis(n);
        let mut p = Player::new(3, 10.0);
        assert!(!p.tick(ms(500), true), "paused: no advance");
        p.play();
        assert!(!p.tick(ms(0), true), "the first frame is shown for a period");
        assert!(!p.tick(ms(50), true));
        assert!(!p.tick(ms(150), false), "not ready: wait");
        assert!(p.tick(ms(150), true));
        assert_eq!(p.index(), 1);
        assert!(!p.tick(ms(200), true), "a period after it was shown");
        assert!(p.tick(ms(260), true));
        assert_eq!(p.index(), 2);
        assert!(!p.tick(ms(400), true), "the end stops playback");
        assert!(!p.is_playing());
        p.play();
        assert_eq!(p.index(), 0, "play at the end restarts");
        p.set_looping(true);
        assert!(p.seek(2));
        assert!(!p.tick(ms(1000), true));
        assert!(p.tick(ms(1101), true));
        assert_eq!(p.index(), 0, "looping wraps");
        assert!(!p.step(-1), "already at the first");
        assert_eq!(p.index(), 0);
        assert!(!p.is_playing(), "stepping pauses");
        assert!(p.step(5));
        assert_eq!(p.index(), 2, "clamped");
        assert!(!p.seek(9), "clamped to the last, unchanged");
        assert_eq!(p.until_due(ms(0)), None);
    }

    #[test]
    fn playback_decodes_the_frame_it_moves_to_and_reports_bad_ones() {
        let d = std::env::temp_dir().join(format!("posefuse-playback-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        for (i, w) in [4u32, 5].into_iter().enumerate() {
            image::RgbImage::new(w, 2).save(d.join(format!("{i}.png"))).unwrap();
        }
        std::fs::write(d.join("2.png"), b"not a png").unwrap();
        let ctx = egui::Context::default();
        let mut pb = Playback::new(Sequence::open(&d).unwrap(), 1000.0, &ctx);
        let first = pb.wait(Duration::from_secs(10)).unwrap().unwrap();
        assert_eq!(first.image.map(|i| i.width), Some(4));
        assert_eq!(pb.shown(), Some(0));
        pb.player.play();
        // Frame loop: 50 ms steps of simulated time, the decoder on its own thread.
        let t0 = Instant::now();
        let mut shown = Vec::new();
        for k in 0..400u64 {
            if let Some(f) = pb.update(t0 + Duration::from_millis(50 * k), true, &ctx) {
                shown.push((pb.shown().unwrap(), f.image.map(|i| i.width)));
            }
            if pb.shown() == Some(2) {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        assert_eq!(shown, vec![(1, Some(5))], "frame 1 decoded, frame 2 not");
        assert_eq!(pb.shown(), Some(2));
        assert!(pb.error().is_some_and(|e| e.starts_with("2: ")), "{:?}", pb.error());
    }
}
