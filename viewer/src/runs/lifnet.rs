//! LIF-Net driven from the frame loop: one [`PoseEstimator`] per modality, compiled lazily on a
//! worker thread (compiling takes seconds), then submitted from the UI thread with
//! [`PoseEstimator::submit`] and polled each frame ([`PendingPose::try_take`]): the frame never
//! waits for the model.

use std::sync::Arc;
use std::time::{Duration, Instant};

use posefuse::engine::{stage_times, CompileOptions, Gpu, MemoryReport, Tensor, Weights};
use posefuse::glam::Vec3;
use posefuse::models::lifnet::{self, Modality};
use posefuse::pose::{Frame, LidarSettings, MeshBuffers, PendingPose, PoseEstimate, PoseEstimator};

use super::{RunReport, Stages};
use crate::worker::Job;

/// The three modalities, in the order the toggle shows them.
pub const MODALITIES: [Modality; 3] = [Modality::Fusion, Modality::Image, Modality::Lidar];

/// The modality's name as `--modality` spells it.
pub fn modality_name(m: Modality) -> &'static str {
    match m {
        Modality::Fusion => "fusion",
        Modality::Image => "image",
        Modality::Lidar => "lidar",
    }
}

/// LIF-Net's inputs and model, as `posefuse pose` takes them (files already read).
#[derive(Clone)]
pub struct PoseSpec {
    /// The lifnet JSON config (before any modality override).
    pub config: serde_json::Value,
    /// The modality first shown: `--modality`, else the config's.
    pub modality: Modality,
    /// The weights, with the SMPL model file's tensors merged in when given.
    pub weights: Weights,
    /// The person's box in frame pixels; `None`: BlazePose's ([`PoseSpec::detector`]).
    pub bbox: Option<[f64; 4]>,
    /// BlazePose's models (folder, landmark model), for the box when none is given.
    pub detector: (std::path::PathBuf, posefuse::keypoints::LandmarkModel),
    /// The person's LiDAR points (sensor frame), for the fusion and lidar modalities.
    pub points: Option<Vec<[f32; 3]>>,
    /// The extrinsic, root and sampling seed of the points.
    pub lidar: LidarSettings,
    /// LiDAR points the model takes.
    pub num_points: usize,
}

impl PoseSpec {
    /// The config with `fusion.modality` set to `m` (as `posefuse pose --modality` does).
    pub fn config_for(&self, m: Modality) -> Result<lifnet::Config, String> {
        with_modality(&self.config, m)
    }
}

/// The lifnet JSON `config` with `fusion.modality` set to `m`, parsed.
pub fn with_modality(config: &serde_json::Value, m: Modality) -> Result<lifnet::Config, String> {
    let mut json = config.clone();
    let fusion = json
        .as_object_mut()
        .ok_or("the lifnet config: expected a JSON object")?
        .entry("fusion")
        .or_insert_with(|| serde_json::json!({}));
    fusion["modality"] = modality_name(m).into();
    lifnet::Config::from_json(&json).map_err(|e| e.to_string())
}

/// One finished LIF-Net run.
pub struct PoseResult {
    /// The estimate.
    pub estimate: PoseEstimate,
    /// The box it was estimated in (with the image).
    pub bbox: Option<[f64; 4]>,
    /// Wall times, GPU stage times and memory.
    pub report: RunReport,
}

/// A modality's estimator: being compiled, compiled, or refused.
enum Slot {
    Empty,
    Compiling(Box<Job<(PoseEstimator, Duration)>>),
    Ready(Box<PoseEstimator>, Duration),
    Failed,
}

/// A modality's state: its estimator, the run in flight and the last result.
struct ModalityRun {
    slot: Slot,
    pending: Option<(PendingPose, Instant)>,
    /// Submit once the estimator is ready (a toggle asked for a run).
    wanted: bool,
    result: Option<Result<PoseResult, String>>,
}

/// What the side panel shows of the active modality.
pub enum PoseStatus<'a> {
    /// Waiting for BlazePose's box, compiling, or the run in flight, and since when.
    Running(&'static str, Duration),
    /// The last run's result (or error).
    Done(&'a Result<PoseResult, String>),
}

/// LIF-Net on the viewer's frame and cloud, per modality.
pub struct LifnetRuns {
    gpu: Gpu,
    spec: Arc<PoseSpec>,
    frame: Option<Arc<Frame>>,
    /// The person's points: the frame's, else the spec's (`--points`).
    points: Option<Arc<Vec<[f32; 3]>>>,
    /// The person's box: given, found by BlazePose (in flight or done), or not found.
    bbox: Option<Job<[f64; 4]>>,
    runs: [ModalityRun; 3],
    active: Modality,
}

fn index(m: Modality) -> usize {
    MODALITIES.iter().position(|&x| x == m).unwrap_or(0)
}

impl LifnetRuns {
    /// Starts the spec's modality on `frame` (BlazePose's box first when none is given).
    pub fn new(gpu: &Gpu, spec: PoseSpec, frame: Option<Frame>, repaint: impl Fn() + Send + Sync + 'static) -> Self {
        let repaint: Arc<dyn Fn() + Send + Sync> = Arc::new(repaint);
        let empty = || ModalityRun {
            slot: Slot::Empty,
            pending: None,
            wanted: false,
            result: None,
        };
        let active = spec.modality;
        let points = spec.points.clone().map(Arc::new);
        let mut runs = LifnetRuns {
            gpu: gpu.clone(),
            spec: Arc::new(spec),
            frame: frame.map(Arc::new),
            points,
            bbox: None,
            runs: [empty(), empty(), empty()],
            active,
        };
        runs.find_box(&repaint);
        runs.select(active, repaint);
        runs
    }

    /// A new frame and / or cloud (a sequence's next frame, a file opened): the person's box
    /// found again, the results of the old inputs dropped, the shown modality run again on the
    /// estimators already compiled. `points: None` keeps the spec's (`--points`).
    pub fn set_inputs(
        &mut self,
        frame: Option<Frame>,
        points: Option<Vec<[f32; 3]>>,
        repaint: Arc<dyn Fn() + Send + Sync>,
    ) {
        self.frame = frame.map(Arc::new);
        self.points = points.or_else(|| self.spec.points.clone()).map(Arc::new);
        for run in &mut self.runs {
            // A run in flight reads the old inputs: dropping it frees its graph for the next
            // submission (queued after it on the device).
            run.pending = None;
            run.result = None;
            run.wanted = false;
        }
        self.find_box(&repaint);
        self.select(self.active, repaint);
    }

    /// The person's box: the given one, or BlazePose's on a worker thread.
    fn find_box(&mut self, repaint: &Arc<dyn Fn() + Send + Sync>) {
        self.bbox = match (&self.frame, self.spec.bbox) {
            (Some(_), Some(b)) => Some(Job::finished("bbox", Ok(b))),
            (Some(f), None) => {
                let (gpu, f, (dir, model)) = (self.gpu.clone(), f.clone(), self.spec.detector.clone());
                let r = repaint.clone();
                Some(Job::spawn(
                    "blazepose-box",
                    move || blazepose_box(&gpu, &dir, model, &f),
                    move || r(),
                ))
            }
            (None, _) => None,
        };
    }

    /// Whether `m` has the inputs it reads (the frame for fusion and image, the points for
    /// fusion and lidar).
    pub fn available(&self, m: Modality) -> bool {
        let image = self.frame.is_some();
        let points = self.points.is_some();
        match m {
            Modality::Fusion => image && points,
            Modality::Image => image,
            Modality::Lidar => points,
        }
    }

    /// The modality shown.
    pub fn active(&self) -> Modality {
        self.active
    }

    /// Shows `m` and runs it again (compiling its estimator first if needed); the previous
    /// result of `m` stays shown until the new one lands.
    pub fn select(&mut self, m: Modality, repaint: Arc<dyn Fn() + Send + Sync>) {
        self.active = m;
        let available = self.available(m);
        let run = &mut self.runs[index(m)];
        if !available {
            run.result = Some(Err(format!(
                "modality {} needs {}",
                modality_name(m),
                match m {
                    Modality::Fusion => "the image and the points",
                    Modality::Image => "the image",
                    Modality::Lidar => "the points (--points)",
                }
            )));
            return;
        }
        run.wanted = true;
        if matches!(run.slot, Slot::Empty) {
            let (gpu, spec) = (self.gpu.clone(), self.spec.clone());
            run.slot = Slot::Compiling(Box::new(Job::spawn(
                "lifnet-compile",
                move || compile(&gpu, &spec, m),
                move || repaint(),
            )));
        }
    }

    /// Advances every modality without blocking: collects BlazePose's box and compiled
    /// estimators, submits wanted runs, takes finished ones. Returns whether anything is still
    /// in flight (the caller keeps repainting).
    pub fn tick(&mut self) -> bool {
        let bbox = match self.bbox.as_mut().map(|j| j.poll()) {
            Some(Some(Ok(b))) => Some(Ok(*b)),
            Some(Some(Err(e))) => Some(Err(e.clone())),
            Some(None) => None,
            None => Some(Err(String::new())),
        };
        let mut busy = bbox.is_none();
        for (i, run) in self.runs.iter_mut().enumerate() {
            let m = MODALITIES[i];
            if let Slot::Compiling(job) = &mut run.slot {
                match job.take() {
                    None => busy = true,
                    Some(Ok((est, took))) => run.slot = Slot::Ready(Box::new(est), took),
                    Some(Err(e)) => {
                        run.result = Some(Err(e));
                        run.slot = Slot::Failed;
                    }
                }
            }
            if let Some((pending, started)) = run.pending.take() {
                match pending.try_take() {
                    Err(pending) => {
                        run.pending = Some((pending, started));
                        busy = true;
                    }
                    Ok(r) => {
                        let latency = started.elapsed();
                        run.result = Some(match (r, &mut run.slot) {
                            (Ok(estimate), Slot::Ready(est, compile)) => {
                                let report = report(est, *compile, latency);
                                let bbox = bbox.as_ref().and_then(|b| b.as_ref().ok()).copied();
                                Ok(PoseResult {
                                    estimate,
                                    bbox: bbox.filter(|_| m != Modality::Lidar),
                                    report,
                                })
                            }
                            (Ok(_), _) => Err("the estimator went away".into()),
                            (Err(e), _) => Err(e.to_string()),
                        });
                    }
                }
            }
            let needs_box = m != Modality::Lidar;
            let ready_box = match (&bbox, needs_box) {
                (_, false) => Some(Ok(None)),
                (Some(Ok(b)), true) => Some(Ok(Some(*b))),
                (Some(Err(e)), true) => Some(Err(e.clone())),
                (None, true) => None,
            };
            if !run.wanted || run.pending.is_some() {
                continue;
            }
            let Slot::Ready(est, _) = &mut run.slot else {
                continue;
            };
            match ready_box {
                None => busy = true,
                Some(Err(e)) => {
                    run.wanted = false;
                    run.result = Some(Err(format!("no person box: {e}")));
                }
                Some(Ok(b)) => {
                    run.wanted = false;
                    let frame = self.frame.as_deref().zip(b);
                    let points = self
                        .points
                        .as_deref()
                        .map(|p| (bytemuck::cast_slice::<[f32; 3], Vec3>(p), &self.spec.lidar));
                    match est.submit(frame, points.filter(|_| m != Modality::Image)) {
                        Ok(p) => {
                            run.pending = Some((p, Instant::now()));
                            busy = true;
                        }
                        Err(e) => run.result = Some(Err(e.to_string())),
                    }
                }
            }
        }
        busy
    }

    /// The active modality's state.
    pub fn status(&mut self) -> PoseStatus<'_> {
        let bbox_running = self.bbox.as_mut().is_some_and(|j| j.poll().is_none());
        let bbox_elapsed = self.bbox.as_ref().map(Job::elapsed).unwrap_or_default();
        let run = &mut self.runs[index(self.active)];
        if let Some((_, t)) = &run.pending {
            return PoseStatus::Running("running", t.elapsed());
        }
        if let Slot::Compiling(job) = &run.slot {
            return PoseStatus::Running("compiling", job.elapsed());
        }
        if run.wanted && bbox_running {
            return PoseStatus::Running("BlazePose finding the person", bbox_elapsed);
        }
        match &run.result {
            Some(r) => PoseStatus::Done(r),
            None => PoseStatus::Running("starting", Duration::ZERO),
        }
    }

    /// The last result of modality `m`.
    pub fn result(&self, m: Modality) -> Option<&Result<PoseResult, String>> {
        self.runs[index(m)].result.as_ref()
    }

    /// Whether anything is in flight for `m` (compiling, waiting for the box, running).
    pub fn is_running(&self, m: Modality) -> bool {
        let run = &self.runs[index(m)];
        run.pending.is_some() || matches!(run.slot, Slot::Compiling(_)) || run.wanted
    }

    /// The body of the active modality's last run on the GPU and its translation into the
    /// camera, for the 3-D view; `None` without an SMPL model file or a finished run.
    pub fn mesh(&self) -> Option<(MeshBuffers<'_>, Vec3)> {
        let run = &self.runs[index(self.active)];
        let Slot::Ready(est, _) = &run.slot else { return None };
        let Some(Ok(r)) = &run.result else { return None };
        let t = r.estimate.body.camera_translation.unwrap_or(Vec3::ZERO);
        est.mesh_buffers().map(|m| (m, t))
    }

    /// The active modality's body joints on the GPU (`joints (1, J, 3)`, SMPL's frame: add
    /// [`mesh`](Self::mesh)'s translation), `None` without an SMPL body or a finished run.
    pub fn joints(&mut self) -> Option<Tensor> {
        let run = &mut self.runs[index(self.active)];
        let Slot::Ready(est, _) = &mut run.slot else {
            return None;
        };
        if !matches!(run.result, Some(Ok(_))) {
            return None;
        }
        est.model().output("joints").ok()
    }
}

/// The estimator of modality `m`, compiled with the profiler on, and how long that took.
fn compile(gpu: &Gpu, spec: &PoseSpec, m: Modality) -> Result<(PoseEstimator, Duration), String> {
    let t = Instant::now();
    let config = spec.config_for(m)?;
    let options = CompileOptions {
        profile: true,
        ..Default::default()
    };
    let est = PoseEstimator::with_options(gpu, &config, &spec.weights, spec.num_points, options)
        .map_err(|e| format!("LIF-Net ({}): {e}", modality_name(m)))?;
    Ok((est, t.elapsed()))
}

/// BlazePose's person box (the box of its body landmarks), as `posefuse pose` takes it.
fn blazepose_box(
    gpu: &Gpu,
    dir: &std::path::Path,
    model: posefuse::keypoints::LandmarkModel,
    frame: &Frame,
) -> Result<[f64; 4], String> {
    let mut pose = posefuse::keypoints::BlazePose::open(gpu, dir, model, Default::default())
        .map_err(|e| format!("BlazePose: {e}"))?;
    let est = pose.estimate(frame).map_err(|e| format!("BlazePose: {e}"))?;
    let person = est
        .pose
        .ok_or("BlazePose found no person in the frame (give the box with --bbox)")?;
    Ok(person.body_box())
}

/// The panel's report of a finished run: compile and run wall times, the profiler's stages.
fn report(est: &mut PoseEstimator, compile: Duration, latency: Duration) -> RunReport {
    let memory: MemoryReport = est.model().report().clone();
    let stages = match est.model().timings() {
        Ok(Some(t)) => Stages::Measured(stage_times(&t)),
        Ok(None) => Stages::Unsupported,
        Err(e) => Stages::Failed(e.to_string()),
    };
    RunReport {
        wall: vec![
            ("compile (worker thread)".into(), compile),
            ("submit to ready".into(), latency),
        ],
        stages,
        memory: vec![("lifnet".into(), memory)],
    }
}
