//! The loop: one step per clip, checkpoints, periodic validation and the budget.

use std::time::Instant;

use burn::tensor::backend::AutodiffBackend;
use omnitrack_data::clip::Clip;
use omnitrack_data::rng::mix64;
use omnitrack_model::ops::TrackerBackend;

use super::{Progress, RunSummary, Stretch, Trainer};
use crate::checkpoint;
use crate::config::Budget;
use crate::optim;
use crate::parallel::{StepClip, StepGradients};
use crate::schedule::fit_to_budget;
use crate::step::ClipStats;
use crate::{Result, TrainError};

/// Columns of the training log after `step`.
pub(crate) const TRAIN_COLUMNS: [&str; 11] = [
    "lr",
    "loss",
    "class",
    "bbox",
    "giou",
    "denoising",
    "proposals",
    "grad_norm",
    "tracks",
    "objects",
    "seconds",
];

/// Steps measured before a wall-clock budget fixes the schedule's length.
const PROBE_STEPS: u64 = 20;

impl<B> Trainer<B>
where
    B: AutodiffBackend + TrackerBackend,
    B::InnerBackend: TrackerBackend,
{
    /// Trains until the budget is spent, validating and checkpointing on the way, and ends with
    /// a checkpoint and a validation.
    pub fn run(mut self, progress: &mut dyn Progress) -> Result<RunSummary> {
        let mut last_val = self.elapsed();
        while !self.finished() {
            if let Err(e) = self.train_step(progress) {
                return Err(self.stopped_by(e));
            }
            if self.state.step.is_multiple_of(self.config.checkpoint_every) {
                self.save()?;
            }
            if self.elapsed() - last_val >= self.config.validate_every_minutes * 60.0
                && !self.finished()
            {
                self.validate(progress)?;
                last_val = self.elapsed();
                self.fit_schedule()?;
            }
        }
        if self.last_validation.map(|v| v.0) != Some(self.state.step) {
            self.validate(progress)?;
        }
        self.save()?;
        let since_resume = self.resumed_at.map(|from| {
            let stretch = Stretch {
                steps: self.state.step - from,
                seconds: self.started.elapsed().as_secs_f64(),
            };
            (from, stretch)
        });
        Ok(RunSummary {
            steps: self.state.step,
            seconds: self.elapsed(),
            since_resume,
            validation: self.last_validation.map(|v| v.1),
            best: self.state.best,
            non_finite: self.state.non_finite.total,
            unreadable_clips: self.loader.stats().skipped.skipped,
            run_dir: self.run_dir.clone(),
        })
    }

    /// The error a step failed with. A frame that cannot be read is bad data, not a broken
    /// run: the steps done since the last checkpoint are saved first, so that the run resumes
    /// from here once the file is fixed, or with `skip_bad_frames`.
    fn stopped_by(&mut self, error: TrainError) -> TrainError {
        match error {
            TrainError::UnreadableFrame { .. } => self.save().err().unwrap_or(error),
            other => other,
        }
    }

    fn train_step(&mut self, progress: &mut dyn Progress) -> Result<()> {
        let t0 = Instant::now();
        let step = self.state.step;
        let clips = (0..self.clips_per_step())
            .map(|i| {
                Ok(StepClip {
                    clip: self.next_clip(progress)?,
                    seed: clip_seed(self.config.seed, step, i),
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let StepGradients { grads, mut stats } =
            self.devices
                .step_gradients(&self.model, &self.config.criterion, clips)?;
        let lr = self.state.schedule.lr_at(step);
        let mut grad_norm = f64::NAN;
        if let Some(grads) = grads {
            let model = self.model.clone();
            let backbone_lr = self.state.schedule.backbone_lr_at(step);
            let (model, norm) = optim::apply(
                &self.config.optim,
                &mut self.optim,
                model,
                grads,
                lr,
                backbone_lr,
            );
            self.model = model;
            grad_norm = norm;
            self.state.non_finite.consecutive = 0;
        } else {
            self.state.non_finite.total += 1;
            self.state.non_finite.consecutive += 1;
        }
        self.state.step += 1;
        self.state.sampler.position = self.loader.position();
        let seconds = t0.elapsed().as_secs_f64();
        self.train_log
            .append(step, &log_row(lr, &stats, grad_norm, seconds))?;
        stats.loss = if grad_norm.is_nan() {
            f64::NAN
        } else {
            stats.loss
        };
        progress.step(self.state.step, self.state.schedule.total_steps, &stats);
        if self.state.non_finite.consecutive >= self.config.max_non_finite {
            return Err(TrainError::NonFinite {
                consecutive: self.state.non_finite.consecutive,
                run_dir: self.run_dir.clone(),
            });
        }
        if self.state.step == PROBE_STEPS {
            self.fit_schedule()?;
        }
        Ok(())
    }

    /// Clips per optimizer step: one per device per accumulated clip.
    fn clips_per_step(&self) -> usize {
        self.devices.len() * self.config.grad_accum.max(1)
    }

    /// The next training clip. A frame that cannot be read stops the step (`stopped_by`); one
    /// left out with `skip_bad_frames` is announced once.
    fn next_clip(&mut self, progress: &mut dyn Progress) -> Result<Clip> {
        let skipped_before = self.loader.stats().skipped.skipped;
        let clip = self
            .loader
            .next_clip()
            .map_err(|error| TrainError::UnreadableFrame {
                error,
                step: self.state.step,
                run_dir: self.run_dir.clone(),
            })?;
        if skipped_before == 0
            && let Some(first) = self.loader.stats().skipped.messages.first()
        {
            progress.note(&format!(
                "a training clip was left out (a frame cannot be read): {first}; the run's \
                 summary counts all of them"
            ));
        }
        Ok(clip)
    }

    /// Fits the schedule to the run's length under its budget ([`Schedule::refit`]), which a
    /// resume may have changed. A wall-clock budget is turned into steps at the time per step
    /// so far, once [`PROBE_STEPS`] steps have measured it.
    pub(super) fn fit_schedule(&mut self) -> Result<()> {
        let done = self.state.step;
        let total = match self.config.budget {
            Budget::Steps(n) => n,
            Budget::Epochs(epochs) => {
                // A pass over the clips, each step taking `clips_per_step` of them.
                let clips = self.data.train_size().frames / self.config.clip_len.max(1);
                epochs * (clips / self.clips_per_step()).max(1) as u64
            }
            Budget::Minutes(minutes) => {
                if done < PROBE_STEPS {
                    return Ok(());
                }
                let per_step = self.elapsed() / done as f64;
                let left = (minutes - self.elapsed() / 60.0).max(0.0);
                match fit_to_budget(left, per_step) {
                    Ok(more) => done + more,
                    // Less than a step left: the run ends at once.
                    Err(_) => return Ok(()),
                }
            }
        };
        self.state.schedule = self.state.schedule.refit(done, total)?;
        Ok(())
    }

    fn finished(&self) -> bool {
        match self.config.budget {
            Budget::Steps(n) => self.state.step >= n,
            Budget::Epochs(_) => self.state.step >= self.state.schedule.total_steps,
            Budget::Minutes(m) => self.elapsed() >= m * 60.0,
        }
    }

    fn elapsed(&self) -> f64 {
        self.seconds_before + self.started.elapsed().as_secs_f64()
    }

    /// Writes the checkpoint. The walks' memory banks are not part of it, so they are emptied
    /// here too: a run resumed from this checkpoint then trains exactly like one that went on.
    fn save(&mut self) -> Result<()> {
        self.state.seconds = self.elapsed();
        checkpoint::save::<B, _, _>(&self.run_dir, &self.model, &self.optim, &self.state)?;
        self.devices.forget_walks();
        Ok(())
    }
}

/// The seed of the `index`-th clip of `step`: fixed by the run's seed and the clip's place in
/// the step, whichever device trains it, so a resumed run draws the same noise.
fn clip_seed(seed: u64, step: u64, index: usize) -> u64 {
    mix64(mix64(seed ^ step.wrapping_mul(0x9E37_79B9_7F4A_7C15)) ^ index as u64)
}

fn log_row(lr: f64, s: &ClipStats, grad_norm: f64, seconds: f64) -> Vec<f64> {
    vec![
        lr,
        s.loss,
        s.class,
        s.bbox,
        s.giou,
        s.denoising,
        s.proposals,
        grad_norm,
        s.tracks,
        s.objects,
        seconds,
    ]
}
