//! The Tracklet Management of one sequence: per frame it validates the decoder outputs, lets
//! the [`BranchController`] pick the branch, runs E2E, TBD or both and their ensemble, applies
//! the decision to the tracklets' lifecycle, and reports the output tracks and the live
//! tracklets that seed the next frame's FlexiTrack instances.
//!
//! Order of a frame: the tracklets enter with their Kalman prediction for this frame; the
//! decision is applied (update, miss, birth); the `Tracked` tracklets observed this frame are
//! output with their observed box wrapped into `[0, W)`; removed tracklets are purged; every
//! remaining tracklet is predicted one frame ahead, which is the anchor the next frame's
//! FlexiTrack instance starts from.

use std::path::Path;

use omnitrack_data::BBox;
use serde::{Deserialize, Serialize};

use crate::branch_controller::{
    Branch, BranchController, ControllerConfig, Mode, SceneState, SceneThresholds,
};
use crate::decision::BranchDecision;
use crate::e2e::{self, E2eConfig};
use crate::ensemble::{self, EnsembleConfig};
use crate::error::{InferError, Result, check_at_least_one, check_positive, check_range};
use crate::frame_outputs::FrameOutputs;
use crate::kalman::KalmanConfig;
use crate::tbd::{self, TbdConfig};
use crate::tracklet::{LifecycleConfig, TrackState, Tracklet};

/// Everything the Tracklet Management is configured with.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ManagerConfig {
    /// Wrap-aware IoU at which two boxes count as one object (track NMS, candidate vs live
    /// track, detection NMS, ensemble conflicts). The earlier code used 0.5 for NMS among
    /// detections and 0.95 for candidate vs track; one value serves all here.
    pub duplicate_iou: f64,
    /// Hard cap on live tracklets; births beyond it are dropped, lowest score first.
    pub max_tracklets: usize,
    /// Length of every embedding (0: the decoder gives none).
    pub embedding_dim: usize,
    /// Motion filter noise.
    pub kalman: KalmanConfig,
    /// Lifecycle limits.
    pub lifecycle: LifecycleConfig,
    /// E2E thresholds.
    pub e2e: E2eConfig,
    /// TBD thresholds.
    pub tbd: TbdConfig,
    /// Ensemble thresholds.
    pub ensemble: EnsembleConfig,
    /// `auto` rule thresholds.
    pub controller: ControllerConfig,
}

impl Default for ManagerConfig {
    fn default() -> Self {
        Self {
            duplicate_iou: 0.6,
            max_tracklets: 1000,
            embedding_dim: 0,
            kalman: KalmanConfig::default(),
            lifecycle: LifecycleConfig::default(),
            e2e: E2eConfig::default(),
            tbd: TbdConfig::default(),
            ensemble: EnsembleConfig::default(),
            controller: ControllerConfig::default(),
        }
    }
}

impl ManagerConfig {
    /// Reads a JSON configuration from `path`. Fields left out keep their defaults, unknown
    /// fields are an error (a misspelt threshold would otherwise be ignored), and the result
    /// is validated.
    pub fn from_json_file(path: &Path) -> Result<Self> {
        Self::from_json(&omnitrack_data::read_text(path)?, path)
    }

    /// Parses the JSON `text` of the file `path` (named in errors) as
    /// [`from_json_file`](Self::from_json_file) does.
    pub fn from_json(text: &str, path: &Path) -> Result<Self> {
        let fail = |message: String| InferError::ConfigFile {
            path: path.to_path_buf(),
            message,
        };
        let tree: serde_json::Value =
            serde_json::from_str(text).map_err(|e| fail(e.to_string()))?;
        refuse_arrays(&tree, "").map_err(fail)?;
        let config: Self = serde_json::from_str(text).map_err(|e| fail(e.to_string()))?;
        config.validate().map_err(|e| fail(e.to_string()))?;
        Ok(config)
    }

    /// Checks every part.
    pub fn validate(&self) -> Result<()> {
        check_range("duplicate_iou", self.duplicate_iou, 0.0, 1.0)?;
        check_at_least_one("max_tracklets", self.max_tracklets)?;
        self.kalman.validate()?;
        self.lifecycle.validate()?;
        self.e2e.validate()?;
        self.tbd.validate()?;
        self.ensemble.validate()?;
        self.controller.validate()
    }
}

/// Refuses a JSON array anywhere in the tree below the dotted field path `at` ("" for the
/// whole file). Serde reads a struct from an array by position, so `[0.5, 100]` would set
/// `duplicate_iou` and `max_tracklets` without naming them; no field of the configuration is
/// a list, so an array is always a mistake.
fn refuse_arrays(value: &serde_json::Value, at: &str) -> std::result::Result<(), String> {
    match value {
        serde_json::Value::Array(_) if at.is_empty() => {
            Err(format!("the configuration is an array; {NAMED_FIELDS}"))
        }
        serde_json::Value::Array(_) => Err(format!("`{at}` is an array; {NAMED_FIELDS}")),
        serde_json::Value::Object(fields) => fields.iter().try_for_each(|(name, v)| {
            let path = if at.is_empty() {
                name.clone()
            } else {
                format!("{at}.{name}")
            };
            refuse_arrays(v, &path)
        }),
        _ => Ok(()),
    }
}

/// How a configuration names its values, for the errors of [`refuse_arrays`].
const NAMED_FIELDS: &str =
    "every section and threshold is named, e.g. {\"tbd\": {\"new_track_thresh\": 0.8}}";

/// One output track of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OutputTrack {
    /// Identity, unique within the sequence, from 1.
    pub id: u64,
    /// Box with its left edge in `[0, W)` (it may extend past the right edge).
    pub bbox: BBox,
    /// Score of the output that observed it.
    pub score: f64,
}

/// A live tracklet as the next frame's FlexiTrack instance needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiveTracklet<'a> {
    /// Identity.
    pub id: u64,
    /// Lifecycle state (tentative, tracked or lost).
    pub state: TrackState,
    /// Predicted box for the next frame, wrapped into `[0, W)`: the instance's anchor.
    pub anchor: BBox,
    /// Latest embedding: what the ExpertTrack Memory stores for this tracklet.
    pub embedding: &'a [f32],
    /// Latest score.
    pub score: f64,
}

/// What one frame produced.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameResult {
    /// Frame index within the sequence (0-based).
    pub frame: u64,
    /// The branch that ran; `None` for a frame nothing was observed in
    /// ([`TrackletManager::step_unobserved`]).
    pub branch: Option<Branch>,
    /// The scene measurements, in `auto` mode.
    pub scene: Option<SceneState>,
    /// The output tracks, in tracklet order.
    pub tracks: Vec<OutputTrack>,
    /// Identities that ended this frame.
    pub removed: Vec<u64>,
    /// Births dropped because of `max_tracklets`.
    pub capped_births: usize,
}

/// Tracklet Management of one sequence at a time.
#[derive(Debug, Clone)]
pub struct TrackletManager {
    config: ManagerConfig,
    mode: Mode,
    controller: BranchController,
    width: f64,
    tracklets: Vec<Tracklet>,
    next_id: u64,
    frame: u64,
}

impl TrackletManager {
    /// A manager for panoramas `width` pixels wide, in `mode`, with a validated `config`.
    pub fn new(config: ManagerConfig, mode: Mode, width: f64) -> Result<Self> {
        config.validate()?;
        check_positive("width", width)?;
        let controller = BranchController::new(config.controller)?;
        Ok(Self {
            config,
            mode,
            controller,
            width,
            tracklets: Vec::new(),
            next_id: 1,
            frame: 0,
        })
    }

    /// Forgets every tracklet and restarts identities and frame count: call between sequences.
    pub fn reset(&mut self) {
        self.controller.reset();
        self.tracklets.clear();
        self.next_id = 1;
        self.frame = 0;
    }

    /// [`reset`](Self::reset) for a sequence of a different panorama width.
    pub fn start_sequence(&mut self, width: f64) -> Result<()> {
        check_positive("width", width)?;
        self.width = width;
        self.reset();
        Ok(())
    }

    /// The configuration.
    pub fn config(&self) -> &ManagerConfig {
        &self.config
    }

    /// The mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Panorama width in pixels.
    pub fn width(&self) -> f64 {
        self.width
    }

    /// Index of the next frame within the sequence.
    pub fn frame(&self) -> u64 {
        self.frame
    }

    /// The live tracklets in order; the next frame's `track_outputs` must follow this order.
    pub fn tracklets(&self) -> &[Tracklet] {
        &self.tracklets
    }

    /// The live tracklets as FlexiTrack seeds for the next frame, in order.
    pub fn live_tracklets(&self) -> Vec<LiveTracklet<'_>> {
        self.tracklets
            .iter()
            .map(|t| LiveTracklet {
                id: t.id(),
                state: t.state(),
                anchor: t.prior_box(self.width),
                embedding: t.embedding(),
                score: t.score(),
            })
            .collect()
    }

    /// Processes one frame's decoder outputs.
    pub fn step(&mut self, mut outputs: FrameOutputs) -> Result<FrameResult> {
        outputs.validate(
            self.frame,
            self.tracklets.len(),
            self.config.embedding_dim,
            self.width,
        )?;
        outputs.wrap_boxes(self.width);
        let (branch, scene) = match self.mode.fixed_branch() {
            Some(branch) => (branch, None),
            None => {
                let scene = self.measure(&outputs);
                (self.controller.choose(&scene), Some(scene))
            }
        };
        let decision = self.decide(branch, &outputs)?;
        Ok(self.finish(Some(branch), scene, &decision, &outputs))
    }

    /// Goes through a frame in which nothing could be observed (its image could not be read):
    /// every tracklet misses it, as if its target were hidden, nothing is born, the motion
    /// filters predict on, and no branch runs.
    pub fn step_unobserved(&mut self) -> FrameResult {
        self.controller.interrupt();
        let decision = BranchDecision::none(self.tracklets.len());
        self.finish(None, None, &decision, &FrameOutputs::default())
    }

    /// Applies `decision` and closes the frame.
    fn finish(
        &mut self,
        branch: Option<Branch>,
        scene: Option<SceneState>,
        decision: &BranchDecision,
        outputs: &FrameOutputs,
    ) -> FrameResult {
        let (tracks, removed, capped_births) = self.apply(decision, outputs);
        let result = FrameResult {
            frame: self.frame,
            branch,
            scene,
            tracks,
            removed,
            capped_births,
        };
        self.frame += 1;
        result
    }

    fn measure(&self, outputs: &FrameOutputs) -> SceneState {
        let th = SceneThresholds {
            update: self.config.e2e.update_thresh,
            init: self.config.e2e.init_thresh,
            duplicate_iou: self.config.duplicate_iou,
            confident: self.config.tbd.high_thresh,
            min_tracks: self.config.tbd.rotation_min_tracks,
        };
        self.controller
            .measure(&self.tracklets, outputs, &th, self.width)
    }

    fn decide(&self, branch: Branch, outputs: &FrameOutputs) -> Result<BranchDecision> {
        let (c, dup, w) = (&self.config, self.config.duplicate_iou, self.width);
        match branch {
            Branch::E2e => {
                let d = e2e::decide(&self.tracklets, outputs, &c.e2e, dup, w)?;
                Ok(match self.mode {
                    Mode::Auto => ensemble::confident_births(d, outputs, &c.ensemble),
                    _ => d,
                })
            }
            Branch::Tbd => tbd::decide(&self.tracklets, outputs, &self.tbd_config(), dup, w),
            Branch::Ensemble => {
                let a = e2e::decide(&self.tracklets, outputs, &c.e2e, dup, w)?;
                let b = tbd::decide(&self.tracklets, outputs, &c.tbd, dup, w)?;
                Ok(ensemble::fuse(&a, &b, outputs, &c.ensemble, dup, w))
            }
        }
    }

    /// TBD's configuration for this mode: `auto` turns the rotation compensation on when its
    /// controller says so.
    fn tbd_config(&self) -> TbdConfig {
        let c = &self.config;
        TbdConfig {
            compensate_rotation: c.tbd.compensate_rotation
                || (self.mode == Mode::Auto && c.controller.compensate_rotation),
            ..c.tbd
        }
    }

    /// Applies `decision` (lifecycle transitions, births, output, purge, prediction); returns
    /// the output tracks, the removed identities and the number of capped births.
    fn apply(
        &mut self,
        decision: &BranchDecision,
        outputs: &FrameOutputs,
    ) -> (Vec<OutputTrack>, Vec<u64>, usize) {
        let (k, life, frame, width) = (
            self.config.kalman,
            self.config.lifecycle,
            self.frame,
            self.width,
        );
        for (t, update) in self.tracklets.iter_mut().zip(&decision.updates) {
            match update {
                Some(r) => t.observe(outputs.output(*r), frame, width, &k, &life),
                None => t.miss(&life),
            }
        }
        let mut births = decision.births.clone();
        births.sort_by(|&a, &b| outputs.output(b).score.total_cmp(&outputs.output(a).score));
        let alive = self
            .tracklets
            .iter()
            .filter(|t| t.state() != TrackState::Removed)
            .count();
        let room = self.config.max_tracklets.saturating_sub(alive);
        let capped_births = births.len().saturating_sub(room);
        for r in births.into_iter().take(room) {
            let t = Tracklet::birth(
                self.next_id,
                outputs.output(r),
                frame,
                frame == 0,
                &k,
                &life,
            );
            self.next_id += 1;
            self.tracklets.push(t);
        }
        let tracks = self.output_tracks();
        let removed = self
            .tracklets
            .iter()
            .filter(|t| t.state() == TrackState::Removed)
            .map(Tracklet::id)
            .collect();
        self.tracklets.retain(|t| t.state() != TrackState::Removed);
        for t in &mut self.tracklets {
            t.predict(&k);
        }
        (tracks, removed, capped_births)
    }

    fn output_tracks(&self) -> Vec<OutputTrack> {
        self.tracklets
            .iter()
            .filter(|t| t.state() == TrackState::Tracked && t.observed())
            .filter_map(|t| {
                let o = t.last_observation()?;
                Some(OutputTrack {
                    id: t.id(),
                    bbox: o.bbox.wrapped(self.width),
                    score: o.score,
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests;
