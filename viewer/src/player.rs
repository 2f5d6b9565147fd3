//! Playback of a [`crate::frames::Sequence`]: the current frame, play / pause / step / scrub,
//! and the timeline bar.

use std::time::{Duration, Instant};

use eframe::egui;

use crate::frames::DEFAULT_FPS;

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
            if ui.button("⏮").on_hover_text("first frame").clicked() {
                changed |= self.step(-(self.len as isize));
            }
            if ui.button("◀").on_hover_text("previous frame (←)").clicked() {
                changed |= self.step(-1);
            }
            let label = if self.playing { "⏸" } else { "▶" };
            if ui.button(label).on_hover_text("play / pause (space)").clicked() {
                self.toggle();
            }
            if ui.button("▶|").on_hover_text("next frame (→)").clicked() {
                changed |= self.step(1);
            }
            if ui.button("⏭").on_hover_text("last frame").clicked() {
                changed |= self.step(self.len as isize);
            }
            let mut at = self.index;
            let slider = egui::Slider::new(&mut at, 0..=self.len - 1)
                .show_value(false)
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
}
