//! The configuration of a training run, saved in every checkpoint's `state.json` (the
//! `model` and `extend_fraction` fields are what `infer` reads back).

use std::path::PathBuf;

use omnitrack_data::clip::{AugmentConfig, ClipConfig, JRDB_EXTEND_FRACTION};
use omnitrack_model::omnitrack::OmniTrackConfig;
use omnitrack_model::preset::Preset;
use serde::{Deserialize, Serialize};

use crate::criterion::CriterionConfig;
use crate::optim::OptimConfig;
use crate::schedule::ScheduleConfig;

/// When a run ends.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Budget {
    /// After this many optimizer steps.
    Steps(u64),
    /// After this many passes over the training clips.
    Epochs(u64),
    /// After this much wall-clock time; the schedule is fitted to it from the measured step time.
    Minutes(f64),
}

/// Where the training and validation sequences come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum DataSource {
    /// The built-in synthetic panoramas (generated, nothing to download).
    Synthetic {
        /// Training sequences.
        train: u32,
        /// Held-out validation sequences (further sequences of the training split's generator).
        val: u32,
        /// Frames per sequence.
        frames: usize,
        /// Base seed of the generator.
        seed: u64,
    },
    /// A data set on disk.
    Dir {
        /// Its root.
        path: PathBuf,
        /// `mot` or `jrdb`.
        format: String,
        /// Validation sequence names (empty: JRDB's validation list, or the last MOT sequence).
        val: Vec<String>,
    },
}

/// Everything a run needs; serialised with every checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Preset name the network came from.
    pub preset: String,
    /// The network.
    pub model: OmniTrackConfig,
    /// Frames per training clip.
    pub clip_len: usize,
    /// Probability that a clip step skips a frame.
    pub skip_prob: f64,
    /// Probability that a clip plays backwards.
    pub reverse_prob: f64,
    /// Columns added by the 360° extension, as a fraction of the panorama width.
    pub extend_fraction: f64,
    /// Whether clips are augmented (roll, flip, colour).
    pub augment: bool,
    /// The loss.
    pub criterion: CriterionConfig,
    /// Learning-rate schedule.
    pub schedule: ScheduleConfig,
    /// AdamW and clipping.
    pub optim: OptimConfig,
    /// Seed of initialisation, noise and clip sampling.
    pub seed: u64,
    /// When to stop.
    pub budget: Budget,
    /// Steps between checkpoints.
    pub checkpoint_every: u64,
    /// Minutes between validations (and one at the end).
    pub validate_every_minutes: f64,
    /// Consecutive non-finite losses after which the run stops.
    pub max_non_finite: u64,
    /// The data.
    pub data: DataSource,
    /// Clip decoding threads.
    pub workers: usize,
    /// Training frames over which the backbone's BatchNorm statistics are re-estimated before
    /// each validation, and so before the best and the last checkpoint
    /// (`omnitrack_model::backbone::precise_stats`); 0 keeps the running averages.
    #[serde(default = "default_calibration_frames")]
    pub bn_calibration_frames: usize,
    /// Checkpoint folder whose network the run started from (fine-tuning); `None`: a fresh
    /// initialisation from `seed`.
    #[serde(default)]
    pub init: Option<PathBuf>,
    /// Leave out a missing image or a bad ground-truth line when reading the data set, and
    /// training clips with a frame that cannot be decoded or has the wrong size (all counted),
    /// instead of stopping the run.
    #[serde(default)]
    pub skip_bad_frames: bool,
}

/// Runs saved before the field existed are recalibrated like new ones.
fn default_calibration_frames() -> usize {
    256
}

impl TrainConfig {
    /// The defaults for a preset: synthetic data, 30 minutes.
    pub fn for_preset(preset: Preset) -> Self {
        let model = preset.config();
        // Small: two-frame clips give more optimizer steps in a CPU budget, and 1e-3 reached a
        // lower loss than 2e-4 in 25 minutes (docs/results.md, "Training").
        let (clip_len, lr) = match preset {
            Preset::Tiny => (2, 2e-4),
            Preset::Small => (2, 1e-3),
            Preset::Paper => (3, 2e-4),
        };
        Self {
            preset: preset.name().to_string(),
            model,
            clip_len,
            skip_prob: 0.5,
            reverse_prob: 0.1,
            extend_fraction: JRDB_EXTEND_FRACTION,
            augment: true,
            criterion: CriterionConfig::default(),
            schedule: ScheduleConfig {
                base_lr: lr,
                warmup_steps: 100,
                min_lr_ratio: 0.05,
                backbone_lr_multiplier: 1.0,
            },
            optim: OptimConfig::default(),
            seed: 2025,
            budget: Budget::Minutes(30.0),
            checkpoint_every: 200,
            validate_every_minutes: 6.0,
            max_non_finite: 20,
            data: DataSource::Synthetic {
                train: 8,
                val: 2,
                frames: 150,
                seed: omnitrack_data::synth::DEFAULT_SEED,
            },
            workers: 2,
            bn_calibration_frames: default_calibration_frames(),
            skip_bad_frames: false,
            init: None,
        }
    }

    /// The clip pipeline's settings for this run.
    pub fn clip_config(&self) -> ClipConfig {
        let [h, w] = self.model.input_size;
        ClipConfig {
            clip_len: self.clip_len,
            skip_prob: self.skip_prob,
            reverse_prob: self.reverse_prob,
            input_height: h,
            input_width: w,
            extend_fraction: self.extend_fraction,
            augment: if self.augment {
                AugmentConfig::default()
            } else {
                AugmentConfig::none()
            },
            seed: self.seed,
            workers: self.workers,
            skip_bad_frames: self.skip_bad_frames,
            ..ClipConfig::small()
        }
    }
}
