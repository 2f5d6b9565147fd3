//! BlazePose off the UI thread.
//!
//! The facade's [`BlazePose::estimate`] blocks until its read-back, so the viewer runs it on a
//! worker thread with a clone of the shared [`Gpu`] (`Gpu` is `Clone + Send + Sync`: the device,
//! the queue and the pipeline cache behind `Arc`s). The UI polls [`Job::poll`] each frame and
//! keeps drawing meanwhile; the worker asks for a repaint when it is done.

use std::path::PathBuf;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use posefuse::engine::{Gpu, MemoryReport};
use posefuse::keypoints::{BlazePose, KeypointEstimate, LandmarkModel};
use posefuse::models::blazepose::Options;
use posefuse::pose::Frame;

/// What one BlazePose job gives back.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// The estimate of the frame.
    pub estimate: KeypointEstimate,
    /// Wall-clock time per stage, in order: reading the models, the first estimate (which
    /// compiles both graphs for the frame size and uploads the weights), a second estimate (the
    /// steady state: one frame upload, both runs, two read-backs).
    pub timings: Vec<(&'static str, Duration)>,
    /// The engine's memory reports of the detector and landmark graphs.
    pub memory: Option<[MemoryReport; 2]>,
}

/// A job in flight (or finished).
pub struct Job {
    rx: mpsc::Receiver<Result<Outcome, String>>,
    result: Option<Result<Outcome, String>>,
    started: Instant,
}

impl Job {
    /// Starts BlazePose (the `model` landmark network from `dir`) on `frame` on a worker
    /// thread; `on_done` runs on that thread when it is finished (the UI's repaint request).
    pub fn spawn(
        gpu: &Gpu,
        dir: PathBuf,
        model: LandmarkModel,
        frame: Frame,
        on_done: impl FnOnce() + Send + 'static,
    ) -> Job {
        let (tx, rx) = mpsc::channel();
        let gpu = gpu.clone();
        std::thread::Builder::new()
            .name("posefuse-blazepose".into())
            .spawn(move || {
                let result = run(&gpu, &dir, model, &frame);
                let _ = tx.send(result);
                on_done();
            })
            .expect("spawning the BlazePose thread");
        Job {
            rx,
            result: None,
            started: Instant::now(),
        }
    }

    /// The result once the worker has sent it; `None` while it runs. Never blocks.
    pub fn poll(&mut self) -> Option<&Result<Outcome, String>> {
        if self.result.is_none() {
            match self.rx.try_recv() {
                Ok(r) => self.result = Some(r),
                Err(mpsc::TryRecvError::Empty) => {}
                Err(mpsc::TryRecvError::Disconnected) => {
                    self.result = Some(Err("the BlazePose thread panicked".into()))
                }
            }
        }
        self.result.as_ref()
    }

    /// Blocks until the result is there (tests and the screenshot mode), at most `timeout`.
    pub fn wait(&mut self, timeout: Duration) -> Option<&Result<Outcome, String>> {
        if self.result.is_none() {
            match self.rx.recv_timeout(timeout) {
                Ok(r) => self.result = Some(r),
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    self.result = Some(Err("the BlazePose thread panicked".into()))
                }
            }
        }
        self.result.as_ref()
    }

    /// Time since the job started.
    pub fn elapsed(&self) -> Duration {
        self.started.elapsed()
    }
}

fn run(gpu: &Gpu, dir: &std::path::Path, model: LandmarkModel, frame: &Frame) -> Result<Outcome, String> {
    let t0 = Instant::now();
    let mut pose = BlazePose::open(gpu, dir, model, Options::default()).map_err(|e| e.to_string())?;
    let t1 = Instant::now();
    pose.estimate(frame).map_err(|e| e.to_string())?;
    let t2 = Instant::now();
    let estimate = pose.estimate(frame).map_err(|e| e.to_string())?;
    let t3 = Instant::now();
    Ok(Outcome {
        estimate,
        timings: vec![
            ("read models", t1 - t0),
            ("first estimate (compile + run)", t2 - t1),
            ("estimate (steady state)", t3 - t2),
        ],
        memory: pose.memory_reports(frame.width, frame.height),
    })
}
