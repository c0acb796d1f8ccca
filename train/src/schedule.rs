//! Learning-rate schedule: linear warm-up, then cosine decay (Loshchilov & Hutter, ICLR 2017,
//! without restarts) down to `min_lr_ratio · base_lr` at `total_steps`.
//!
//! The warm-up fits inside a run of any length: it lasts `warmup_steps`, or a tenth of the
//! run ([`MAX_WARMUP_FRACTION`]) when that is shorter, so a short run still reaches its peak.
//!
//! A run whose length changes (a resume with a new budget, or a wall-clock budget refitted to
//! the measured step time) gets [`Schedule::refit`]: the curve a run planned for the new total
//! from its start would follow, from the current step on, with a finished warm-up kept as it
//! was. So the decay always ends at the new end, and a run extended after its decay trains on
//! at the rate of a run planned that long, not at the floor. The rate is therefore not
//! continuous at a refit that changes the total: it jumps to the new curve. Continuity would
//! keep a run whose decay had ended at the floor rate for all of its extension; with the same
//! total a refit changes nothing, so an interrupted and resumed run trains exactly like an
//! uninterrupted one.
//!
//! A lower learning rate for the backbone is a plain multiplier: the training loop steps the
//! optimizer twice per iteration, once with the backbone's gradients at
//! `lr_at(step) · backbone_lr_multiplier` and once with the remaining gradients at `lr_at(step)`
//! (Burn's `GradientsParams::from_module` splits the gradients by sub-module).

use crate::{Result, TrainError};
use serde::{Deserialize, Serialize};

/// The longest warm-up as a fraction of the run.
pub(crate) const MAX_WARMUP_FRACTION: f64 = 0.1;

/// Shape of the schedule, independent of the run length.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScheduleConfig {
    /// Peak learning rate, reached at the end of warm-up.
    pub base_lr: f64,
    /// Number of linear warm-up steps (0: start at `base_lr`); at most a tenth of the run.
    pub warmup_steps: u64,
    /// Final learning rate as a fraction of `base_lr`, in `[0, 1]`.
    pub min_lr_ratio: f64,
    /// Factor applied to the backbone's learning rate, in `(0, 1]` typically.
    pub backbone_lr_multiplier: f64,
}

/// A schedule fitted to a run of `total_steps` steps; serialised into checkpoints.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(from = "SavedSchedule")]
pub struct Schedule {
    /// The schedule's shape.
    pub config: ScheduleConfig,
    /// Step at which the learning rate reaches its minimum.
    pub total_steps: u64,
    /// Warm-up steps of this run: `config.warmup_steps` fitted to the run's length.
    pub warmup_steps: u64,
}

/// A schedule as checkpoints hold it; those written before the warm-up was fitted to the run
/// have no `warmup_steps`, and warmed up for `config.warmup_steps`.
#[derive(Deserialize)]
struct SavedSchedule {
    config: ScheduleConfig,
    total_steps: u64,
    warmup_steps: Option<u64>,
}

impl From<SavedSchedule> for Schedule {
    fn from(s: SavedSchedule) -> Self {
        Schedule {
            config: s.config,
            total_steps: s.total_steps,
            warmup_steps: s.warmup_steps.unwrap_or(s.config.warmup_steps),
        }
    }
}

impl Schedule {
    /// Validates the configuration and fits it to a run of `total_steps` steps.
    pub fn new(config: ScheduleConfig, total_steps: u64) -> Result<Self> {
        let bad = |m: String| Err(TrainError::Schedule(m));
        if !(config.base_lr.is_finite() && config.base_lr > 0.0) {
            return bad(format!("base_lr must be positive, got {}", config.base_lr));
        }
        if !(0.0..=1.0).contains(&config.min_lr_ratio) {
            return bad(format!(
                "min_lr_ratio must be in [0, 1], got {}",
                config.min_lr_ratio
            ));
        }
        if !(config.backbone_lr_multiplier.is_finite() && config.backbone_lr_multiplier >= 0.0) {
            return bad(format!(
                "backbone_lr_multiplier must be ≥ 0, got {}",
                config.backbone_lr_multiplier
            ));
        }
        if total_steps == 0 {
            return bad("total_steps must be at least 1".into());
        }
        let longest = (total_steps as f64 * MAX_WARMUP_FRACTION) as u64;
        Ok(Schedule {
            config,
            total_steps,
            warmup_steps: config.warmup_steps.min(longest),
        })
    }

    /// This schedule fitted to a new run length `total_steps` at `step`, the steps done (see
    /// the module's documentation). A warm-up finished by `step` is kept; an unfinished one is
    /// fitted to the new length. A total not beyond `step` leaves nothing to schedule: the
    /// schedule is kept.
    pub fn refit(&self, step: u64, total_steps: u64) -> Result<Self> {
        if total_steps <= step {
            return Ok(*self);
        }
        let fitted = Schedule::new(self.config, total_steps)?;
        let warmed_up = step > 0 && step >= self.warmup_steps;
        Ok(Schedule {
            warmup_steps: if warmed_up {
                self.warmup_steps
            } else {
                fitted.warmup_steps
            },
            ..fitted
        })
    }

    /// Learning rate of step `step` (0-based). Warm-up rises linearly to `base_lr` at step
    /// `warmup_steps`; the cosine then falls to the minimum at `total_steps` and stays there.
    pub fn lr_at(&self, step: u64) -> f64 {
        let c = &self.config;
        let warmup = self.warmup_steps;
        if step < warmup {
            return c.base_lr * (step + 1) as f64 / (warmup + 1) as f64;
        }
        let span = self.total_steps.saturating_sub(warmup).max(1) as f64;
        let progress = ((step - warmup) as f64 / span).min(1.0);
        let min_lr = c.base_lr * c.min_lr_ratio;
        min_lr + (c.base_lr - min_lr) * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos())
    }

    /// Learning rate of the backbone parameters at `step`.
    pub(crate) fn backbone_lr_at(&self, step: u64) -> f64 {
        self.lr_at(step) * self.config.backbone_lr_multiplier
    }
}

/// Number of steps that fit in `minutes` of wall-clock time at `measured_step_seconds` per step.
pub(crate) fn fit_to_budget(minutes: f64, measured_step_seconds: f64) -> Result<u64> {
    if !(minutes.is_finite() && minutes > 0.0) {
        return Err(TrainError::Schedule(format!(
            "budget must be positive minutes, got {minutes}"
        )));
    }
    if !(measured_step_seconds.is_finite() && measured_step_seconds > 0.0) {
        return Err(TrainError::Schedule(format!(
            "step time must be positive seconds, got {measured_step_seconds}"
        )));
    }
    let steps = (minutes * 60.0 / measured_step_seconds).floor();
    if steps < 1.0 {
        return Err(TrainError::Schedule(format!(
            "{minutes} min does not fit a single {measured_step_seconds} s step"
        )));
    }
    Ok(steps.min(u64::MAX as f64) as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(warmup_steps: u64) -> ScheduleConfig {
        ScheduleConfig {
            base_lr: 1e-3,
            warmup_steps,
            min_lr_ratio: 0.1,
            backbone_lr_multiplier: 0.1,
        }
    }

    #[test]
    fn endpoints() {
        let s = Schedule::new(config(10), 110).unwrap();
        // Warm-up: step 0 → 1/11 of the peak; the peak is reached at step 10.
        assert!((s.lr_at(0) - 1e-3 / 11.0).abs() < 1e-15);
        assert!((s.lr_at(10) - 1e-3).abs() < 1e-15);
        // Half-way through the cosine: min + (base − min)/2 = 1e-4 + 4.5e-4.
        assert!((s.lr_at(60) - 5.5e-4).abs() < 1e-12);
        assert!((s.lr_at(110) - 1e-4).abs() < 1e-15);
        assert!((s.lr_at(10_000) - 1e-4).abs() < 1e-15);
        assert!((s.backbone_lr_at(10) - 1e-4).abs() < 1e-15);
    }

    #[test]
    fn no_warmup_starts_at_the_peak() {
        let s = Schedule::new(config(0), 50).unwrap();
        assert_eq!(s.lr_at(0), 1e-3);
    }

    #[test]
    fn warmup_rises_and_decay_falls() {
        let s = Schedule::new(config(20), 500).unwrap();
        for step in 0..20 {
            assert!(s.lr_at(step + 1) > s.lr_at(step));
        }
        for step in 20..600 {
            assert!(s.lr_at(step + 1) <= s.lr_at(step), "rises at {step}");
        }
    }

    #[test]
    fn continuous() {
        let s = Schedule::new(config(20), 500).unwrap();
        // No jump larger than the warm-up increment base/(warmup+1) anywhere.
        let max_jump = 1e-3 / 21.0 + 1e-12;
        for step in 0..600 {
            assert!(
                (s.lr_at(step + 1) - s.lr_at(step)).abs() <= max_jump,
                "jump at {step}"
            );
        }
    }

    #[test]
    fn rejects_bad_configs() {
        assert!(Schedule::new(config(10), 0).is_err());
        assert!(
            Schedule::new(
                ScheduleConfig {
                    base_lr: 0.0,
                    ..config(0)
                },
                10
            )
            .is_err()
        );
        assert!(
            Schedule::new(
                ScheduleConfig {
                    min_lr_ratio: 1.5,
                    ..config(0)
                },
                10
            )
            .is_err()
        );
        assert!(
            Schedule::new(
                ScheduleConfig {
                    backbone_lr_multiplier: f64::NAN,
                    ..config(0)
                },
                10
            )
            .is_err()
        );
    }

    #[test]
    fn serialises_round_trip() {
        let s = Schedule::new(config(5), 100).unwrap();
        let json = serde_json::to_string(&s).unwrap();
        assert_eq!(serde_json::from_str::<Schedule>(&json).unwrap(), s);
    }

    #[test]
    fn a_run_shorter_than_the_warmup_still_reaches_its_peak() {
        // 100 warm-up steps asked, a 20-step run: a tenth of it, 2 steps.
        let s = Schedule::new(config(100), 20).unwrap();
        assert_eq!(s.warmup_steps, 2);
        assert_eq!(s.lr_at(2), 1e-3);
        assert!((s.lr_at(20) - 1e-4).abs() < 1e-15);
        // One that fits keeps its warm-up.
        assert_eq!(Schedule::new(config(100), 1000).unwrap().warmup_steps, 100);
    }

    #[test]
    fn an_extended_run_decays_to_its_new_end() {
        // 200 steps, then resumed to 400: the second half is not trained at the floor.
        let s = Schedule::new(config(100), 200).unwrap();
        let longer = s.refit(200, 400).unwrap();
        assert_eq!((longer.warmup_steps, longer.total_steps), (20, 400));
        // The cosine over steps 20..400 at step 200: 180/380 of the way.
        let progress = 180.0 / 380.0;
        let expected = 1e-4 + 9e-4 * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos());
        assert!((longer.lr_at(200) - expected).abs() < 1e-15);
        assert!(longer.lr_at(200) > 5e-4);
        for step in 200..400 {
            assert!(
                longer.lr_at(step + 1) < longer.lr_at(step),
                "rises at {step}"
            );
        }
        assert!((longer.lr_at(400) - 1e-4).abs() < 1e-15);
    }

    #[test]
    fn a_finished_warmup_is_not_repeated() {
        let s = Schedule::new(config(100), 20).unwrap();
        let longer = s.refit(20, 1000).unwrap();
        assert_eq!(longer.warmup_steps, 2);
        assert!(longer.lr_at(20) > 0.99e-3, "{}", longer.lr_at(20));
    }

    #[test]
    fn an_unfinished_warmup_is_fitted_to_the_new_length() {
        let s = Schedule::new(config(100), 100_000).unwrap();
        assert_eq!(s.refit(20, 300).unwrap().warmup_steps, 30);
        assert_eq!(
            s.refit(0, 300).unwrap(),
            Schedule::new(config(100), 300).unwrap()
        );
    }

    #[test]
    fn the_same_total_changes_nothing() {
        let s = Schedule::new(config(100), 300).unwrap();
        for step in [0, 1, 29, 30, 31, 150, 299, 300, 301] {
            assert_eq!(s.refit(step, 300).unwrap(), s, "at {step}");
        }
    }

    #[test]
    fn schedules_saved_before_the_fitted_warmup_keep_theirs() {
        let json = r#"{"config":{"base_lr":0.001,"warmup_steps":10,"min_lr_ratio":0.1,
            "backbone_lr_multiplier":0.1},"total_steps":50}"#;
        let s: Schedule = serde_json::from_str(json).unwrap();
        assert_eq!((s.warmup_steps, s.total_steps), (10, 50));
    }

    #[test]
    fn budget() {
        // 30 min at 0.5 s/step = 1800/0.5 = 3600 steps; 60/0.7 = 85.7 → 85.
        assert_eq!(fit_to_budget(30.0, 0.5).unwrap(), 3600);
        assert_eq!(fit_to_budget(1.0, 0.7).unwrap(), 85);
        assert!(fit_to_budget(0.0, 1.0).is_err());
        assert!(fit_to_budget(1.0, 0.0).is_err());
        assert!(fit_to_budget(0.001, 10.0).is_err());
    }
}
