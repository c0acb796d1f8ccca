//! The Dual-Branch Adapter's controller (Alg. 1, line 11): which branch runs this frame.
//!
//! The paper favours E2E "when motion dynamics are stable and detection quality is high" and TBD
//! "under target re-entry, partial occlusion, or appearance ambiguity", with the ensemble in
//! between. In `auto` mode that is made concrete with four measurements of the scene:
//!
//! - **mean track confidence** `m`: mean score of the FlexiTrack outputs of the tracked
//!   (confirmed, not lost) tracklets — how well the track instances still find their targets;
//! - **crowding** `c`: fraction of tracked tracklets whose predicted box overlaps another's at
//!   wrap-aware IoU ≥ `crowding_iou` (0.3) — where identity by position gets ambiguous;
//! - **new-object rate** `n`: candidates above τ_I that duplicate no FlexiTrack output above τ_U,
//!   per tracked tracklet (at least one) — entries and re-entries;
//! - **lost tracklets** `l`: confirmed tracklets waiting in the lost buffer.
//!
//! Rule, in order:
//! 1. no tracked tracklet (sequence start, or every track lost) → **Ensemble**;
//! 2. `m < degraded_confidence` (0.3) → **TBD**: the track instances have lost their targets and
//!    association over all outputs with the motion model takes over;
//! 3. `m ≥ stable_confidence` (0.6) and `c ≤ max_crowding` (0.2) and `n ≤ max_new_rate` (0.25)
//!    and `l = 0` on this frame and the `stable_frames − 1` (4) frames before it → **E2E**: the
//!    decoder's own identities are trusted;
//! 4. otherwise → **Ensemble**: a tracklet is lost (re-entry, occlusion), targets crowd or arrive,
//!    so TBD's association may recover what E2E dropped.
//!
//! The streak keeps a scene that hovers at a threshold from sending single frames to E2E, and
//! restarts with every sequence ([`BranchController::reset`]). In an E2E frame of `auto`, births
//! still need the ensemble's `e2e_birth_score` (see [`crate::ensemble`]).
//!
//! Since the ensemble takes E2E's output wherever both branches keep a tracklet, an E2E frame
//! differs from an ensemble frame only where E2E alone keeps or starts a track, without TBD's
//! motion gate or a supporting candidate. Sending every confident frame there cost HOTA on
//! sequences nothing was chosen on; the strict rule sends few frames there. Measured with the
//! shipped checkpoint on training-split sequences it was neither trained nor validated on
//! (COMBINED HOTA; paired `auto` − `ensemble` per sequence, mean ± standard error):
//!
//! | rule | `synth-train-0040`…`0069` | `0070`…`0099` |
//! |---|---|---|
//! | these defaults | 57.32 (+0.03 ± 0.10) | 56.18 (+0.13 ± 0.11) |
//! | E2E whenever `m ≥ 0.3` and `l = 0`, no streak (births at 0.7 too) | 58.11 (+0.88 ± 0.50) | 55.66 (−0.41 ± 0.38) |
//! | `ensemble` | 57.30 | 56.08 |
//!
//! README ("Tracklet Management") has the test-split figures.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::association::wrap_iou;
use crate::decoder::FrameOutputs;
use crate::error::{InferError, Result, check_at_least_one, check_range};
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
    pub fn fixed_branch(self) -> Option<Branch> {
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
}

/// Chooses the branch per frame.
#[derive(Debug, Clone, PartialEq)]
pub struct BranchController {
    config: ControllerConfig,
    /// Consecutive stable frames up to the last one chosen for.
    streak: usize,
}

impl BranchController {
    /// A controller with validated thresholds.
    pub fn new(config: ControllerConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self { config, streak: 0 })
    }

    /// Forgets the streak of stable frames: call between sequences.
    pub fn reset(&mut self) {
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
        }
    }

    /// The branch the `auto` rule of this module picks for `scene`, the next frame of the
    /// sequence.
    pub fn choose(&mut self, scene: &SceneState) -> Branch {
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
            Some(_) if self.streak >= c.stable_frames => Branch::E2e,
            Some(_) => Branch::Ensemble,
        }
    }
}

#[cfg(test)]
mod tests {
    use omnitrack_data::BBox;

    use super::*;
    use crate::decoder::DecoderOutput;
    use crate::kalman::KalmanConfig;
    use crate::tracklet::LifecycleConfig;

    const W: f64 = 1000.0;
    const TH: SceneThresholds = SceneThresholds {
        update: 0.5,
        init: 0.5,
        duplicate_iou: 0.6,
    };

    fn out(x: f64, score: f64) -> DecoderOutput {
        DecoderOutput::new(BBox::new(x, 100.0, 40.0, 100.0), score, vec![])
    }

    fn tracks(xs: &[f64]) -> Vec<Tracklet> {
        let (k, l) = (KalmanConfig::default(), LifecycleConfig::default());
        xs.iter()
            .enumerate()
            .map(|(i, &x)| Tracklet::birth(i as u64 + 1, &out(x, 0.9), 0, true, &k, &l))
            .collect()
    }

    /// A looser rule, the default of an earlier network: confidence alone makes a scene stable.
    const LOOSE: ControllerConfig = ControllerConfig {
        stable_confidence: 0.3,
        degraded_confidence: 0.3,
        crowding_iou: 0.3,
        max_crowding: 1.0,
        max_new_rate: None,
        stable_frames: 1,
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
        let run = |frames: &[&FrameOutputs], c: &mut BranchController| -> Vec<Branch> {
            frames
                .iter()
                .map(|o| {
                    let scene = c.measure(&ts, o, &TH, W);
                    c.choose(&scene)
                })
                .collect()
        };
        let (e, s) = (Branch::Ensemble, Branch::E2e);
        let got = run(
            &[&stable, &stable, &stable, &stable, &unsure, &stable],
            &mut c,
        );
        assert_eq!(got, vec![e, e, s, s, e, e]);
        // A new sequence starts its streak from zero.
        run(&[&stable, &stable], &mut c);
        c.reset();
        assert_eq!(run(&[&stable, &stable], &mut c), vec![e, e]);
        let zero = ControllerConfig {
            stable_frames: 0,
            ..ControllerConfig::default()
        };
        assert!(BranchController::new(zero).is_err());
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
