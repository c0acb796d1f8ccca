//! Validation during training: the BatchNorm statistics re-estimated, the held-out sequences
//! tracked and scored, the best network kept, and the curves redrawn.

use burn::module::AutodiffModule;
use burn::tensor::backend::AutodiffBackend;
use omnitrack_infer::Mode;
use omnitrack_model::ops::TrackerBackend;
use omnitrack_model::recalibrate;

use super::{Progress, Trainer};
use crate::Result;
use crate::checkpoint::{self, BestValidation};
use crate::data::ScoredSet;
use crate::log::{LogTable, ValidationMetrics, ValidationReport};
use crate::plot::{Curves, plot_curves};
use crate::step::image_tensor;
use crate::validation::validate;

impl<B> Trainer<B>
where
    B: AutodiffBackend + TrackerBackend,
    B::InnerBackend: TrackerBackend,
{
    /// Re-estimates the backbone's BatchNorm statistics on evenly spread training frames. A
    /// frame that cannot be read is left out with a notice naming the first such file: the
    /// other frames still give a valid estimate, and none at all leaves the running averages.
    fn recalibrate_norms(&mut self, progress: &mut dyn Progress) {
        let clip = self.config.clip_config();
        let (h, w) = (clip.input_height, clip.input_width);
        let (mut unread, mut first) = (0usize, None);
        let frames = self
            .data
            .calibration_frames(self.config.bn_calibration_frames, &clip)
            .filter_map(|f| {
                match f.and_then(|f| image_tensor::<B>(&f, h, w, self.devices.main())) {
                    Ok(t) => Some(t),
                    Err(e) => {
                        unread += 1;
                        first.get_or_insert(e);
                        None
                    }
                }
            });
        let used = recalibrate(&mut self.model.backbone, frames);
        if let Some(e) = first {
            progress.note(&format!(
                "BatchNorm statistics re-estimated on {used} frames; {unread} that could not be \
                 read were left out, the first: {e}"
            ));
        }
    }

    /// Scores the validation sequences, and beside them the held-out families and one
    /// training sequence where the run has them.
    fn score(&self, out: &std::path::Path) -> Result<ValidationReport> {
        let score = |set: &ScoredSet, dir: &str| -> Result<ValidationMetrics> {
            let summary = validate(
                self.model.valid(),
                self.config.extend_fraction,
                self.devices.main(),
                set,
                Mode::Auto,
                &out.join(dir),
            )?;
            Ok(ValidationMetrics {
                hota: summary.hota,
                deta: summary.det_a,
                assa: summary.ass_a,
                idf1: summary.idf1,
                mota: summary.mota,
            })
        };
        Ok(ValidationReport {
            val: score(&self.data.val, ".")?,
            heldout: self
                .data
                .heldout
                .as_ref()
                .map(|s| score(s, "heldout"))
                .transpose()?,
            train_hota: (self.data.train_probe.as_ref())
                .map(|s| score(s, "train").map(|m| m.hota))
                .transpose()?,
        })
    }

    pub(super) fn validate(&mut self, progress: &mut dyn Progress) -> Result<()> {
        self.recalibrate_norms(progress);
        if self.data.val.sequences.is_empty() {
            return Ok(());
        }
        let out = self
            .run_dir
            .join("val")
            .join(format!("step-{:07}", self.state.step));
        let report = match self.score(&out) {
            Ok(report) => report,
            // A failed validation costs its figures, never the run.
            Err(e) => {
                progress.note(&format!(
                    "validation at step {} failed, training goes on: {e}",
                    self.state.step
                ));
                return Ok(());
            }
        };
        let metrics = report.val;
        self.val_log.append(self.state.step, &report.values())?;
        self.last_validation = Some((self.state.step, metrics));
        // Ties go to the later network: it has trained longer for the same score.
        if self.state.best.is_none_or(|b| metrics.hota >= b.hota) {
            self.state.best = Some(BestValidation {
                step: self.state.step,
                hota: metrics.hota,
            });
            checkpoint::save_best::<B, _>(&self.run_dir, &self.model, &self.state)?;
        }
        progress.validated(self.state.step, &report);
        self.plot()
    }

    fn plot(&self) -> Result<()> {
        let train = LogTable::read(self.train_log.path())?;
        let validation = LogTable::read(self.val_log.path())?;
        plot_curves(
            &self.run_dir.join("curves.svg"),
            Curves {
                train: &train,
                loss_column: "loss",
                validation: &validation,
            },
        )
    }
}
