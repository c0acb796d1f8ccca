//! The Dual-Branch Adapter's controller (Alg. 1, line 9): which branch runs this frame.
//!
//! The paper favours E2E "when motion dynamics are stable and detection quality is high" and TBD
//! "under target re-entry, partial occlusion, or appearance ambiguity", with the ensemble in
//! between. In `auto` mode that is made concrete with five measurements of the scene:
//!
//! - **mean track confidence** `m`: mean score of the FlexiTrack outputs of the tracked
//!   (confirmed, not lost) tracklets — how well the track instances still find their targets;
//! - **crowding** `c`: fraction of tracked tracklets whose predicted box overlaps another's at
//!   wrap-aware IoU ≥ `crowding_iou` (0.3) — where identity by position gets ambiguous;
//! - **new-object rate** `n`: candidates above τ_I that duplicate no FlexiTrack output above τ_U,
//!   per tracked tracklet (at least one) — entries and re-entries;
//! - **lost tracklets** `l`: confirmed tracklets waiting in the lost buffer;
//! - **target motion** `v`: how far, in box widths, the confident FlexiTrack outputs (score above
//!   `tbd.high_thresh`, at least `tbd.rotation_min_tracks` of them) strayed from their
//!   tracklets' constant-velocity priors once the camera's turn is taken out (the median;
//!   [`crate::ego_rotation`]) — how far the targets move unforeseen between frames.
//!
//! Rule, in order:
//! 1. no tracked tracklet (sequence start, or every track lost) → **Ensemble**;
//! 2. `m < degraded_confidence` (0.3) → **TBD**: the track instances have lost their targets and
//!    association over all outputs with the motion model takes over;
//! 3. the mean of `v` over the sequence's last `motion_frames` (15) measurements ≥ `fast_motion`
//!    (0.1) → **TBD**, with every prior moved by the camera's turn (`compensate_rotation`): the
//!    targets move too far between frames for the track instances, which keep their confidence
//!    but swap or drift, while the motion model with the turn taken out still finds them;
//! 4. `m ≥ stable_confidence` (0.6) and `c ≤ max_crowding` (0.2) and `n ≤ max_new_rate` (0.25)
//!    and `l = 0` on this frame and the `stable_frames − 1` (4) frames before it → **E2E**: the
//!    decoder's own identities are trusted;
//! 5. otherwise → **Ensemble**: a tracklet is lost (re-entry, occlusion), targets crowd or arrive,
//!    so TBD's association may recover what E2E dropped.
//!
//! The streak keeps a scene that hovers at a threshold from sending single frames to E2E; the
//! motion window does the same for TBD. Both restart with every sequence
//! ([`BranchController::reset`]); a frame nothing was observed in restarts the streak
//! ([`BranchController::interrupt`]). In an E2E frame of `auto`, births
//! still need the ensemble's `e2e_birth_score` (see [`crate::ensemble`]).
//!
//! Measured on tuning and test sequences: docs/results.md, "The strict `auto` rule on the tuning
//! sets" and "The motion threshold"; docs/tracker.md explains the thresholds.

use std::collections::VecDeque;
use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::association::wrap_iou;
use crate::ego_rotation::target_motion;
use crate::error::{InferError, Result, check_at_least_one, check_range};
use crate::frame_outputs::FrameOutputs;
use crate::tracklet::{TrackState, Tracklet};

/// The tracking mode chosen by the user.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Always the E2E branch.
    E2e,
    /// Always the TBD branch.
    Tbd,
    /// Always both, fused.
    Ensemble,
    /// Per frame, as the [`BranchController`] decides.
    Auto,
}

impl FromStr for Mode {
    type Err = InferError;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "e2e" => Ok(Self::E2e),
            "tbd" => Ok(Self::Tbd),
            "ensemble" => Ok(Self::Ensemble),
            "auto" => Ok(Self::Auto),
            other => Err(InferError::InvalidMode {
                given: other.to_string(),
            }),
        }
    }
}

impl Mode {
    /// The branch a fixed mode always runs; `None` for `auto`.
    pub(crate) fn fixed_branch(self) -> Option<Branch> {
        match self {
            Self::E2e => Some(Branch::E2e),
            Self::Tbd => Some(Branch::Tbd),
            Self::Ensemble => Some(Branch::Ensemble),
            Self::Auto => None,
        }
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::E2e => "e2e",
            Self::Tbd => "tbd",
            Self::Ensemble => "ensemble",
            Self::Auto => "auto",
        })
    }
}

/// The branch (or branches) that ran for a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Branch {
    /// E2E thresholding only.
    E2e,
    /// TBD association only.
    Tbd,
    /// Both, fused by the ensemble.
    Ensemble,
}

/// Default of [`ControllerConfig::fast_motion`].
const FAST_MOTION: f64 = 0.1;

/// Thresholds of the `auto` rule.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerConfig {
    /// Mean track confidence at or above which the scene may count as stable.
    pub stable_confidence: f64,
    /// Mean track confidence below which TBD takes over.
    pub degraded_confidence: f64,
    /// IoU at which two tracked tracklets count as crowding each other.
    pub crowding_iou: f64,
    /// Largest crowding fraction of a stable scene.
    pub max_crowding: f64,
    /// Largest new-object rate of a stable scene; `None` sets no limit.
    pub max_new_rate: Option<f64>,
    /// Consecutive stable frames, this one included, before E2E runs (at least 1).
    pub stable_frames: usize,
    /// Mean target motion (box widths per frame, see [`SceneState::target_motion`]) at or
    /// above which TBD runs; `None` never sends a scene to TBD for its motion.
    pub fast_motion: Option<f64>,
    /// Frames with a target-motion measurement that the mean is taken over (at least 1); TBD
    /// runs for motion only once that many were measured in the sequence.
    pub motion_frames: usize,
    /// Whether the TBD frames of `auto` move the priors by the camera's turn, whatever
    /// `tbd.compensate_rotation` says.
    pub compensate_rotation: bool,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            stable_confidence: 0.6,
            degraded_confidence: 0.3,
            crowding_iou: 0.3,
            max_crowding: 0.2,
            max_new_rate: Some(0.25),
            stable_frames: 5,
            fast_motion: Some(FAST_MOTION),
            motion_frames: 15,
            compensate_rotation: true,
        }
    }
}

impl ControllerConfig {
    /// Checks the ranges and that `degraded_confidence ≤ stable_confidence`.
    pub fn validate(&self) -> Result<()> {
        check_range(
            "controller.stable_confidence",
            self.stable_confidence,
            0.0,
            1.0,
        )?;
        check_range(
            "controller.degraded_confidence",
            self.degraded_confidence,
            0.0,
            1.0,
        )?;
        check_range("controller.crowding_iou", self.crowding_iou, 0.0, 1.0)?;
        check_range("controller.max_crowding", self.max_crowding, 0.0, 1.0)?;
        if let Some(rate) = self.max_new_rate {
            check_range("controller.max_new_rate", rate, 0.0, f64::MAX)?;
        }
        check_at_least_one("controller.stable_frames", self.stable_frames)?;
        if let Some(motion) = self.fast_motion {
            check_range("controller.fast_motion", motion, 0.0, f64::MAX)?;
        }
        check_at_least_one("controller.motion_frames", self.motion_frames)?;
        if self.degraded_confidence > self.stable_confidence {
            return Err(InferError::InvalidConfig {
                field: "controller.degraded_confidence",
                value: self.degraded_confidence,
                reason: "must not exceed controller.stable_confidence",
            });
        }
        Ok(())
    }
}

/// The measurements the `auto` rule reads.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SceneState {
    /// Mean FlexiTrack output score of the tracked tracklets; `None` without any.
    pub mean_track_confidence: Option<f64>,
    /// Fraction of tracked tracklets overlapping another.
    pub crowding: f64,
    /// Unexplained confident candidates per tracked tracklet.
    pub new_object_rate: f64,
    /// Tracklets in the lost buffer.
    pub lost_tracklets: usize,
    /// Median stray, in box widths, of the confident FlexiTrack outputs from their priors once
    /// the camera's turn is taken out (`ego_rotation::target_motion`); `None` with too few of them.
    pub target_motion: Option<f64>,
}

/// Thresholds of the E2E branch that the scene measurements reuse.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SceneThresholds {
    /// τ_U.
    pub update: f64,
    /// τ_I.
    pub init: f64,
    /// Duplicate IoU.
    pub duplicate_iou: f64,
    /// Least score of an output that counts as confident (TBD's high threshold).
    pub confident: f64,
    /// Least number of confident outputs the turn and the target motion are read from.
    pub min_tracks: usize,
}

/// Chooses the branch per frame.
#[derive(Debug, Clone, PartialEq)]
pub struct BranchController {
    config: ControllerConfig,
    /// Consecutive stable frames up to the last one chosen for.
    streak: usize,
    /// The latest target-motion measurements of the sequence, at most `motion_frames`.
    recent_motion: VecDeque<f64>,
}

impl BranchController {
    /// A controller with validated thresholds.
    pub fn new(config: ControllerConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config,
            streak: 0,
            recent_motion: VecDeque::with_capacity(config.motion_frames),
        })
    }

    /// Forgets the streak of stable frames and the motion measured: call between sequences.
    pub(crate) fn reset(&mut self) {
        self.streak = 0;
        self.recent_motion.clear();
    }

    /// A frame in which nothing was observed: it ends the streak of stable frames (rule 4), and
    /// adds nothing to the motion window.
    pub(crate) fn interrupt(&mut self) {
        self.streak = 0;
    }

    /// Its thresholds.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// Measures the scene from the live tracklets (in order) and this frame's outputs, which
    /// hold one track output per tracklet.
    pub(crate) fn measure(
        &self,
        tracklets: &[Tracklet],
        outputs: &FrameOutputs,
        th: &SceneThresholds,
        width: f64,
    ) -> SceneState {
        let tracked: Vec<usize> = (0..tracklets.len())
            .filter(|&i| tracklets[i].state() == TrackState::Tracked)
            .collect();
        let mean_track_confidence = (!tracked.is_empty()).then(|| {
            tracked
                .iter()
                .map(|&i| outputs.track_outputs[i].score)
                .sum::<f64>()
                / tracked.len() as f64
        });
        let priors: Vec<_> = tracked
            .iter()
            .map(|&i| tracklets[i].prior_box(width))
            .collect();
        let crowded = (0..priors.len())
            .filter(|&a| {
                (0..priors.len()).any(|b| {
                    b != a && wrap_iou(&priors[a], &priors[b], width) >= self.config.crowding_iou
                })
            })
            .count();
        let confident: Vec<_> = outputs
            .track_outputs
            .iter()
            .filter(|o| o.score > th.update)
            .map(|o| o.bbox)
            .collect();
        let new_objects = outputs
            .candidates
            .iter()
            .filter(|c| {
                c.score > th.init
                    && confident
                        .iter()
                        .all(|b| wrap_iou(b, &c.bbox, width) < th.duplicate_iou)
            })
            .count();
        SceneState {
            mean_track_confidence,
            crowding: if priors.is_empty() {
                0.0
            } else {
                crowded as f64 / priors.len() as f64
            },
            new_object_rate: new_objects as f64 / tracked.len().max(1) as f64,
            lost_tracklets: tracklets
                .iter()
                .filter(|t| t.state() == TrackState::Lost)
                .count(),
            target_motion: target_motion(tracklets, outputs, th.confident, th.min_tracks, width),
        }
    }

    /// The branch the `auto` rule of this module picks for `scene`, the next frame of the
    /// sequence.
    pub(crate) fn choose(&mut self, scene: &SceneState) -> Branch {
        let fast = self.fast_motion(scene.target_motion);
        let c = &self.config;
        let stable = scene.mean_track_confidence.is_some_and(|m| {
            m >= c.stable_confidence
                && scene.crowding <= c.max_crowding
                && c.max_new_rate.is_none_or(|n| scene.new_object_rate <= n)
                && scene.lost_tracklets == 0
        });
        self.streak = if stable { self.streak + 1 } else { 0 };
        match scene.mean_track_confidence {
            None => Branch::Ensemble,
            Some(m) if m < c.degraded_confidence => Branch::Tbd,
            Some(_) if fast => Branch::Tbd,
            Some(_) if self.streak >= c.stable_frames => Branch::E2e,
            Some(_) => Branch::Ensemble,
        }
    }

    /// Adds this frame's target motion to the window; whether the window is full and its mean
    /// reaches `fast_motion`.
    fn fast_motion(&mut self, motion: Option<f64>) -> bool {
        let n = self.config.motion_frames;
        if let Some(m) = motion {
            if self.recent_motion.len() == n {
                self.recent_motion.pop_front();
            }
            self.recent_motion.push_back(m);
        }
        let mean = self.recent_motion.iter().sum::<f64>() / n as f64;
        self.recent_motion.len() == n && self.config.fast_motion.is_some_and(|f| mean >= f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{W, out, tracked_at as tracks};
    use crate::tracklet::LifecycleConfig;

    const TH: SceneThresholds = SceneThresholds {
        update: 0.5,
        init: 0.5,
        duplicate_iou: 0.6,
        confident: 0.6,
        min_tracks: 3,
    };

    /// A looser rule, the default of an earlier network: confidence alone makes a scene stable.
    const LOOSE: ControllerConfig = ControllerConfig {
        stable_confidence: 0.3,
        degraded_confidence: 0.3,
        crowding_iou: 0.3,
        max_crowding: 1.0,
        max_new_rate: None,
        stable_frames: 1,
        fast_motion: None,
        motion_frames: 15,
        compensate_rotation: true,
    };

    /// The per-frame rule of `config` alone, without its streak.
    fn choose_with(config: ControllerConfig, ts: &[Tracklet], outputs: &FrameOutputs) -> Branch {
        let mut c = BranchController::new(ControllerConfig {
            stable_frames: 1,
            ..config
        })
        .unwrap();
        let scene = c.measure(ts, outputs, &TH, W);
        c.choose(&scene)
    }

    fn choose(ts: &[Tracklet], outputs: &FrameOutputs) -> Branch {
        choose_with(ControllerConfig::default(), ts, outputs)
    }

    /// The branches `c` picks for consecutive frames over the same tracklets.
    fn run(c: &mut BranchController, ts: &[Tracklet], frames: &[&FrameOutputs]) -> Vec<Branch> {
        frames
            .iter()
            .map(|o| {
                let scene = c.measure(ts, o, &TH, W);
                c.choose(&scene)
            })
            .collect()
    }

    #[test]
    fn mode_strings_parse_and_print() {
        for m in [Mode::E2e, Mode::Tbd, Mode::Ensemble, Mode::Auto] {
            assert_eq!(m.to_string().parse::<Mode>().unwrap(), m);
        }
        let err = "hybrid".parse::<Mode>().unwrap_err();
        assert_eq!(
            err.to_string(),
            "invalid tracking mode `hybrid`: expected one of e2e, tbd, ensemble, auto"
        );
        assert!("E2E ".parse::<Mode>().is_err());
    }

    #[test]
    fn fixed_modes_name_their_branch() {
        assert_eq!(Mode::E2e.fixed_branch(), Some(Branch::E2e));
        assert_eq!(Mode::Tbd.fixed_branch(), Some(Branch::Tbd));
        assert_eq!(Mode::Ensemble.fixed_branch(), Some(Branch::Ensemble));
        assert_eq!(Mode::Auto.fixed_branch(), None);
    }

    #[test]
    fn auto_rule_follows_the_scene() {
        let ts = tracks(&[100.0, 400.0, 700.0]);
        let stable = FrameOutputs::new(
            vec![out(100.0, 0.9), out(400.0, 0.8), out(700.0, 0.9)],
            vec![],
        );
        assert_eq!(choose(&ts, &stable), Branch::E2e);
        assert_eq!(choose_with(LOOSE, &ts, &stable), Branch::E2e);
        let degraded = FrameOutputs::new(
            vec![out(100.0, 0.2), out(400.0, 0.1), out(700.0, 0.3)],
            vec![],
        );
        assert_eq!(choose(&ts, &degraded), Branch::Tbd);
        let unsure = FrameOutputs::new(
            vec![out(100.0, 0.5), out(400.0, 0.4), out(700.0, 0.5)],
            vec![],
        );
        assert_eq!(choose(&ts, &unsure), Branch::Ensemble);
        assert_eq!(choose_with(LOOSE, &ts, &unsure), Branch::E2e);
        let arrivals = FrameOutputs::new(
            stable.track_outputs.clone(),
            vec![out(200.0, 0.9), out(900.0, 0.8)],
        );
        assert_eq!(choose(&ts, &arrivals), Branch::Ensemble);
        assert_eq!(choose_with(LOOSE, &ts, &arrivals), Branch::E2e);
        // A confident candidate on an existing track is no new object.
        let echo = FrameOutputs::new(stable.track_outputs.clone(), vec![out(101.0, 0.9)]);
        assert_eq!(choose(&ts, &echo), Branch::E2e);
        let crowd = tracks(&[100.0, 110.0, 700.0]);
        let crowded = FrameOutputs::new(
            vec![out(100.0, 0.9), out(110.0, 0.9), out(700.0, 0.9)],
            vec![],
        );
        assert_eq!(choose(&crowd, &crowded), Branch::Ensemble);
        assert_eq!(choose_with(LOOSE, &crowd, &crowded), Branch::E2e);
        assert_eq!(choose(&[], &FrameOutputs::default()), Branch::Ensemble);
    }

    #[test]
    fn e2e_waits_for_a_streak_of_stable_frames() {
        let ts = tracks(&[100.0, 400.0]);
        let stable = FrameOutputs::new(vec![out(100.0, 0.9), out(400.0, 0.8)], vec![]);
        let unsure = FrameOutputs::new(vec![out(100.0, 0.9), out(400.0, 0.2)], vec![]);
        let mut c = BranchController::new(ControllerConfig {
            stable_frames: 3,
            ..ControllerConfig::default()
        })
        .unwrap();
        let (e, s) = (Branch::Ensemble, Branch::E2e);
        let got = run(
            &mut c,
            &ts,
            &[&stable, &stable, &stable, &stable, &unsure, &stable],
        );
        assert_eq!(got, vec![e, e, s, s, e, e]);
        // A new sequence starts its streak from zero.
        run(&mut c, &ts, &[&stable, &stable]);
        c.reset();
        assert_eq!(run(&mut c, &ts, &[&stable, &stable]), vec![e, e]);
        // So does a frame nothing was observed in.
        c.interrupt();
        assert_eq!(
            run(&mut c, &ts, &[&stable, &stable, &stable]),
            vec![e, e, s]
        );
        let zero = ControllerConfig {
            stable_frames: 0,
            ..ControllerConfig::default()
        };
        assert!(BranchController::new(zero).is_err());
    }

    #[test]
    fn fast_target_motion_sends_a_full_window_to_tbd() {
        let ts = tracks(&[100.0, 400.0, 700.0]);
        let still = FrameOutputs::new(
            vec![out(100.0, 0.9), out(400.0, 0.9), out(700.0, 0.9)],
            vec![],
        );
        // No turn (the median offset is 0); two of three targets strayed half a box width.
        let fast = FrameOutputs::new(
            vec![out(120.0, 0.9), out(400.0, 0.9), out(680.0, 0.9)],
            vec![],
        );
        let config = ControllerConfig {
            stable_frames: 1,
            motion_frames: 3,
            ..ControllerConfig::default()
        };
        let mut c = BranchController::new(config).unwrap();
        let (s, t) = (Branch::E2e, Branch::Tbd);
        // TBD once three frames were measured, until the mean (0.5, 1/3, 1/6, 0) drops below.
        let frames = [&fast, &fast, &fast, &still, &still, &still];
        assert_eq!(run(&mut c, &ts, &frames), vec![s, s, t, t, t, s]);
        c.reset();
        assert_eq!(run(&mut c, &ts, &[&fast, &fast]), vec![s, s]);
        let off = ControllerConfig {
            fast_motion: None,
            ..config
        };
        let mut c = BranchController::new(off).unwrap();
        assert_eq!(run(&mut c, &ts, &[&fast; 4]), vec![s; 4]);
    }

    #[test]
    fn lost_tracklets_leave_e2e() {
        let mut ts = tracks(&[100.0, 400.0]);
        ts[1].miss(&LifecycleConfig::default());
        let outputs = FrameOutputs::new(vec![out(100.0, 0.9), out(400.0, 0.1)], vec![]);
        assert_eq!(choose(&ts, &outputs), Branch::Ensemble);
        let bad = ControllerConfig {
            degraded_confidence: 0.9,
            ..ControllerConfig::default()
        };
        assert!(BranchController::new(bad).is_err());
        let negative = ControllerConfig {
            max_new_rate: Some(-0.1),
            ..ControllerConfig::default()
        };
        assert!(BranchController::new(negative).is_err());
    }
}
