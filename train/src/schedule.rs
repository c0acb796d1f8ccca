//! Learning-rate schedule: linear warm-up, then cosine decay (Loshchilov & Hutter, ICLR 2017,
//! without restarts) down to `min_lr_ratio · base_lr` at `total_steps`.
//!
//! A lower learning rate for the backbone is a plain multiplier: the training loop steps the
//! optimizer twice per iteration, once with the backbone's gradients at
//! `lr_at(step) · backbone_lr_multiplier` and once with the remaining gradients at `lr_at(step)`
//! (Burn's `GradientsParams::from_module` splits the gradients by sub-module).

use crate::{Result, TrainError};
use serde::{Deserialize, Serialize};

/// Shape of the schedule, independent of the run length.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScheduleConfig {
    /// Peak learning rate, reached at the end of warm-up.
    pub base_lr: f64,
    /// Number of linear warm-up steps (0: start at `base_lr`).
    pub warmup_steps: u64,
    /// Final learning rate as a fraction of `base_lr`, in `[0, 1]`.
    pub min_lr_ratio: f64,
    /// Factor applied to the backbone's learning rate, in `(0, 1]` typically.
    pub backbone_lr_multiplier: f64,
}

/// A schedule fitted to a run of `total_steps` steps; serialised into checkpoints.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Schedule {
    /// The schedule's shape.
    pub config: ScheduleConfig,
    /// Step at which the learning rate reaches its minimum.
    pub total_steps: u64,
}

impl Schedule {
    /// Validates the configuration against the run length.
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
        if total_steps <= config.warmup_steps {
            return bad(format!(
                "total_steps ({total_steps}) must exceed warmup_steps ({})",
                config.warmup_steps
            ));
        }
        Ok(Schedule {
            config,
            total_steps,
        })
    }

    /// Learning rate of step `step` (0-based). Warm-up rises linearly to `base_lr` at step
    /// `warmup_steps`; the cosine then falls to the minimum at `total_steps` and stays there.
    pub fn lr_at(&self, step: u64) -> f64 {
        let c = &self.config;
        if step < c.warmup_steps {
            return c.base_lr * (step + 1) as f64 / (c.warmup_steps + 1) as f64;
        }
        let span = (self.total_steps - c.warmup_steps) as f64;
        let progress = ((step - c.warmup_steps) as f64 / span).min(1.0);
        let min_lr = c.base_lr * c.min_lr_ratio;
        min_lr + (c.base_lr - min_lr) * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos())
    }

    /// Learning rate of the backbone parameters at `step`.
    pub fn backbone_lr_at(&self, step: u64) -> f64 {
        self.lr_at(step) * self.config.backbone_lr_multiplier
    }
}

/// Number of steps that fit in `minutes` of wall-clock time at `measured_step_seconds` per step.
pub fn fit_to_budget(minutes: f64, measured_step_seconds: f64) -> Result<u64> {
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
        assert!(Schedule::new(config(10), 10).is_err());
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
    fn budget() {
        // 30 min at 0.5 s/step = 1800/0.5 = 3600 steps; 60/0.7 = 85.7 → 85.
        assert_eq!(fit_to_budget(30.0, 0.5).unwrap(), 3600);
        assert_eq!(fit_to_budget(1.0, 0.7).unwrap(), 85);
        assert!(fit_to_budget(0.0, 1.0).is_err());
        assert!(fit_to_budget(1.0, 0.0).is_err());
        assert!(fit_to_budget(0.001, 10.0).is_err());
    }
}
