//! Blocking work off the UI thread.
//!
//! The facade's estimators other than LIF-Net's [`submit`](posefuse::pose::PoseEstimator::submit)
//! block until their read-back, and compiling a model takes a while on any estimator, so the
//! viewer runs those on a worker thread with a clone of the shared [`Gpu`] (`Gpu` is
//! `Clone + Send + Sync`: the device, the queue and the pipeline cache behind `Arc`s). The UI
//! polls [`Job::poll`] each frame and keeps drawing meanwhile; the worker asks for a repaint
//! when it is done. [`Job`] is generic over what the work gives back.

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

/// Work in flight on a worker thread (or finished), giving a `T` or an error message.
pub struct Job<T> {
    rx: mpsc::Receiver<Result<T, String>>,
    result: Option<Result<T, String>>,
    started: Instant,
    name: &'static str,
    finished: Option<Duration>,
}

impl<T: Send + 'static> Job<T> {
    /// Runs `work` on a thread named after `name`; `on_done` runs on that thread when it has
    /// finished (the UI's repaint request).
    pub fn spawn(
        name: &'static str,
        work: impl FnOnce() -> Result<T, String> + Send + 'static,
        on_done: impl FnOnce() + Send + 'static,
    ) -> Job<T> {
        let (tx, rx) = mpsc::channel();
        let spawned = std::thread::Builder::new()
            .name(format!("posefuse-{name}"))
            .spawn(move || {
                let _ = tx.send(work());
                on_done();
            });
        let result = spawned
            .err()
            .map(|e| Err(format!("{name}: the worker thread could not start ({e})")));
        Job {
            rx,
            result,
            started: Instant::now(),
            name,
            finished: None,
        }
    }
}

impl<T> Job<T> {
    /// A job that has already finished with `result` (a value the UI has at hand, e.g. a
    /// given box, where the same code waits for a worker's otherwise).
    pub fn finished(name: &'static str, result: Result<T, String>) -> Job<T> {
        let (_, rx) = mpsc::channel();
        Job {
            rx,
            result: Some(result),
            started: Instant::now(),
            name,
            finished: Some(Duration::ZERO),
        }
    }

    fn land(&mut self, r: Result<T, String>) {
        self.finished = Some(self.started.elapsed());
        self.result = Some(r);
    }

    /// The result once the worker has sent it; `None` while it runs. Never blocks.
    pub fn poll(&mut self) -> Option<&Result<T, String>> {
        if self.result.is_none() {
            match self.rx.try_recv() {
                Ok(r) => self.land(r),
                Err(mpsc::TryRecvError::Empty) => {}
                Err(mpsc::TryRecvError::Disconnected) => self.land(Err(format!("the {} thread panicked", self.name))),
            }
        }
        self.result.as_ref()
    }

    /// Blocks until the result is there (tests and the screenshot mode), at most `timeout`.
    pub fn wait(&mut self, timeout: Duration) -> Option<&Result<T, String>> {
        if self.result.is_none() {
            match self.rx.recv_timeout(timeout) {
                Ok(r) => self.land(r),
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    self.land(Err(format!("the {} thread panicked", self.name)))
                }
            }
        }
        self.result.as_ref()
    }

    /// Takes the result out once it is there (the job then reads as running no more and holds
    /// nothing); `None` while it runs.
    pub fn take(&mut self) -> Option<Result<T, String>> {
        self.poll();
        self.result.take()
    }

    /// Time since the job started, or how long it took once finished.
    pub fn elapsed(&self) -> Duration {
        self.finished.unwrap_or_else(|| self.started.elapsed())
    }
}

impl Job<Outcome> {
    /// Starts BlazePose (the `model` landmark network from `dir`) on `frame` on a worker
    /// thread; `on_done` runs on that thread when it is finished (the UI's repaint request).
    pub fn blazepose(
        gpu: &Gpu,
        dir: PathBuf,
        model: LandmarkModel,
        frame: Frame,
        on_done: impl FnOnce() + Send + 'static,
    ) -> Job<Outcome> {
        let gpu = gpu.clone();
        Job::spawn("blazepose", move || run_blazepose(&gpu, &dir, model, &frame), on_done)
    }
}

/// BlazePose opened and run twice (the first run compiles), with the wall time of each step.
pub fn run_blazepose(gpu: &Gpu, dir: &std::path::Path, model: LandmarkModel, frame: &Frame) -> Result<Outcome, String> {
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
