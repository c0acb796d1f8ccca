//! The configuration of a training run, saved in every checkpoint's `state.json` (the
//! `model` and `extend_fraction` fields are what `infer` reads back).

use std::path::{Path, PathBuf};

use omnitrack_data::clip::{AugmentLevel, ClipConfig, JRDB_EXTEND_FRACTION, WalkConfig};
use omnitrack_data::synth::StyleChoice;
use omnitrack_model::BatchNormMode;
use omnitrack_model::DssmLevels;
use omnitrack_model::OmniTrackConfig;
use omnitrack_model::Preset;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::TrainError;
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
    Synthetic(SyntheticData),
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

/// The synthetic sequences of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SyntheticData {
    /// Training sequences.
    pub train: u32,
    /// Validation sequences (further sequences of the training split's generator, so of its
    /// families).
    pub val: u32,
    /// Frames per sequence.
    pub frames: usize,
    /// Base seed of the generator.
    pub seed: u64,
    /// Sequences of the held-out families, scored beside validation (runs saved before these
    /// existed have none).
    #[serde(default)]
    pub heldout: u32,
    /// World family (runs saved before families existed trained on the classic world).
    #[serde(default = "classic_world")]
    pub style: StyleChoice,
    /// Under `random`, the share of training sequences drawn as the classic world (runs saved
    /// before it existed had none).
    #[serde(default)]
    pub classic_share: f64,
}

fn classic_world() -> StyleChoice {
    StyleChoice::Classic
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
    /// How clips are augmented: off, light (roll, flip, colour) or full (light plus zoom,
    /// blur, motion blur, noise, JPEG and cut-out). Runs saved before levels existed stored
    /// `true` (light) or `false` (off).
    pub augment: AugmentLevel,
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
    /// (`omnitrack_model::precise_stats`); 0 keeps the running averages.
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
    /// The torchvision ImageNet weights loaded into the backbone before step 0; `None`: the
    /// backbone starts from `seed` (or from `init`).
    #[serde(default)]
    pub backbone_weights: Option<BackboneWeights>,
    /// Clips each device trains per optimizer step, their gradients averaged (gradient
    /// accumulation; `crate::parallel`).
    #[serde(default = "one")]
    pub grad_accum: usize,
    /// Devices that train each step's clips in parallel, their gradients all-reduced
    /// (data parallelism; `crate::parallel`). A step takes `devices × grad_accum` clips.
    #[serde(default = "one")]
    pub devices: usize,
    /// Clips per episode of the walks the clips are drawn on (`WalkConfig`), so that the
    /// ExpertTrack Memory carries from one clip to the next; 0: every clip on its own, with
    /// empty banks (runs saved before walks existed).
    #[serde(default)]
    pub walk_clips: usize,
    /// Walks side by side (`WalkConfig::walks`), rounded up to a multiple of the clips of a
    /// step; runs saved before the field existed had one walk per clip of a step.
    #[serde(default = "one")]
    pub walks: usize,
    /// Score one training sequence at every validation, beside the validation sequences, so
    /// that memorising shows (runs saved before this did not).
    #[serde(default)]
    pub score_train_sequence: bool,
}

/// Runs saved before gradient accumulation and several devices took one clip per step, and
/// before walks were taken in turn, one walk per clip of a step.
fn one() -> usize {
    1
}

/// A torchvision ResNet state dict the backbone started from, by name and content.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct BackboneWeights {
    /// The file, as given.
    pub path: PathBuf,
    /// SHA-256 of its bytes, in hex: which weights they were, wherever the file is now.
    pub sha256: String,
}

impl BackboneWeights {
    /// Names and hashes the file at `path`.
    pub fn of(path: &Path) -> Result<Self, TrainError> {
        let mut file = std::fs::File::open(path).map_err(|e| TrainError::io(path, e))?;
        let mut hasher = Sha256::new();
        std::io::copy(&mut file, &mut hasher).map_err(|e| TrainError::io(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            sha256: format!("{:x}", hasher.finalize()),
        })
    }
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
            augment: AugmentLevel::Full,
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
            data: DataSource::Synthetic(SyntheticData {
                train: 8,
                val: 2,
                frames: 150,
                seed: omnitrack_data::synth::DEFAULT_SEED,
                heldout: 2,
                style: StyleChoice::Random,
                classic_share: 0.0,
            }),
            workers: 2,
            bn_calibration_frames: default_calibration_frames(),
            skip_bad_frames: false,
            init: None,
            backbone_weights: None,
            grad_accum: 1,
            devices: 1,
            // Episodes of 8 clips: with two-frame clips, 16 frames, enough to fill the banks'
            // n_m = 8 entries as at inference.
            walk_clips: 8,
            // Eight walks in turn: consecutive steps come from different sequences, so the
            // gradient does not follow one sequence and one augmentation for 8 steps.
            walks: 8,
            score_train_sequence: true,
        }
    }

    /// Walks side by side: `walks`, at least the clips of a step and rounded up to a multiple
    /// of them, so that the clip at each place of a step lies on a walk that the same device
    /// trains at every step.
    fn walks_side_by_side(&self) -> usize {
        let per_step = self.devices.max(1) * self.grad_accum.max(1);
        self.walks.max(1).div_ceil(per_step) * per_step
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
            augment: self.augment.config(),
            seed: self.seed,
            workers: self.workers,
            skip_bad_frames: self.skip_bad_frames,
            walks: (self.walk_clips > 0).then(|| WalkConfig {
                walks: self.walks_side_by_side(),
                clips: self.walk_clips,
            }),
            ..ClipConfig::small()
        }
    }
}

/// A change to the preset's network from the command line: an ablation of the paper's
/// Tables 3, 4, 7 and 8, or the input size. It is saved with the network's configuration, so a
/// resumed run or `infer` reads it back from the checkpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NetworkChange {
    /// No DynamicSSM block (`--no-dssm`).
    NoDssm,
    /// No ExpertTrack Memory (`--no-memory`).
    NoMemory,
    /// No FlexiTrack instances (`--no-flexitrack`).
    NoFlexiTrack,
    /// No denoising instances (`--no-denoising`).
    NoDenoising,
    /// DynamicSSM without its deformable refinement stage (`--no-dconv`).
    NoDconv,
    /// DynamicSSM without its S6 stage (`--no-ssm`).
    NoSsm,
    /// DynamicSSM without its fusion stage (`--no-fusion`).
    NoFusion,
    /// Purely learned instances instead of query selection (`--no-query-selection`).
    NoQuerySelection,
    /// DynamicSSM blocks on these levels (`--dssm-at`).
    DssmAt(DssmLevels),
    /// Network input `[height, width]` (`--input-size`).
    InputSize([usize; 2]),
    /// The backbone's BatchNorm frozen, statistics and affine map (`--freeze-backbone-bn`), or
    /// not.
    FreezeBackboneBn(bool),
}

impl NetworkChange {
    /// The command-line flag that asks for it.
    pub fn flag(self) -> &'static str {
        match self {
            Self::NoDssm => "--no-dssm",
            Self::NoMemory => "--no-memory",
            Self::NoFlexiTrack => "--no-flexitrack",
            Self::NoDenoising => "--no-denoising",
            Self::NoDconv => "--no-dconv",
            Self::NoSsm => "--no-ssm",
            Self::NoFusion => "--no-fusion",
            Self::NoQuerySelection => "--no-query-selection",
            Self::DssmAt(_) => "--dssm-at",
            Self::InputSize(_) => "--input-size",
            Self::FreezeBackboneBn(_) => "--freeze-backbone-bn",
        }
    }

    /// Makes the change in `model`.
    pub fn apply(self, model: &mut OmniTrackConfig) {
        match self {
            Self::NoDssm => model.use_dssm = false,
            Self::NoMemory => model.use_memory = false,
            Self::NoFlexiTrack => model.use_flexitrack = false,
            Self::NoDenoising => model.use_denoising = false,
            Self::NoDconv => model.dssm.dconv = false,
            Self::NoSsm => model.dssm.ssm = false,
            Self::NoFusion => model.dssm.fusion = false,
            Self::NoQuerySelection => model.query_selection = false,
            Self::DssmAt(levels) => *model = model.clone().with_dssm_levels(levels),
            Self::InputSize(size) => model.input_size = size,
            Self::FreezeBackboneBn(frozen) => {
                model.backbone.norm_mode = match frozen {
                    true => BatchNormMode::Frozen,
                    false => BatchNormMode::Batch,
                }
            }
        }
    }

    /// Refuses, naming its flag, the first change that would make `model`, the network of a
    /// run being resumed, another one; a change it already has is accepted.
    pub fn check_kept(changes: &[Self], model: &OmniTrackConfig) -> Result<(), TrainError> {
        let written = serde_json::to_value(model).ok();
        for &change in changes {
            let mut changed = model.clone();
            change.apply(&mut changed);
            if serde_json::to_value(&changed).ok() != written {
                return Err(TrainError::ChangesNetwork(change.flag()));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_resumed_network_keeps_the_changes_it_has_and_refuses_others_by_flag() {
        let mut model = Preset::Tiny.config();
        NetworkChange::NoMemory.apply(&mut model);
        let kept = [
            NetworkChange::NoMemory,
            NetworkChange::DssmAt(DssmLevels::S4),
            NetworkChange::InputSize(model.input_size),
            NetworkChange::FreezeBackboneBn(false),
        ];
        assert!(NetworkChange::check_kept(&kept, &model).is_ok());
        for change in [
            NetworkChange::NoDssm,
            NetworkChange::NoDconv,
            NetworkChange::NoSsm,
            NetworkChange::NoFusion,
            NetworkChange::NoQuerySelection,
            NetworkChange::NoFlexiTrack,
            NetworkChange::NoDenoising,
            NetworkChange::DssmAt("s3,s4".parse().unwrap()),
            NetworkChange::InputSize([64, 128]),
            NetworkChange::FreezeBackboneBn(true),
        ] {
            let err =
                NetworkChange::check_kept(&[NetworkChange::NoMemory, change], &model).unwrap_err();
            assert_eq!(
                err.to_string(),
                format!(
                    "{} would change the network this run was trained with; resume without it",
                    change.flag()
                )
            );
        }
    }

    #[test]
    fn runs_saved_before_families_and_levels_read_as_they_trained() {
        let state = include_str!("../../checkpoints/small-synth/long-run/state.json");
        let json: serde_json::Value = serde_json::from_str(state).unwrap();
        let config: TrainConfig = serde_json::from_value(json["config"].clone()).unwrap();
        assert_eq!(config.augment, AugmentLevel::Light);
        assert!(!config.score_train_sequence);
        let DataSource::Synthetic(synth) = config.data else {
            panic!("the shipped run trained on synthetic data")
        };
        assert_eq!((synth.heldout, synth.style), (0, StyleChoice::Classic));
        // A new run varies its worlds, scores the held-out families and augments fully.
        let fresh = TrainConfig::for_preset(Preset::Small);
        let DataSource::Synthetic(synth) = fresh.data else {
            panic!("the default is synthetic data")
        };
        assert_eq!((synth.heldout, synth.style), (2, StyleChoice::Random));
        assert_eq!(fresh.augment, AugmentLevel::Full);
        let back: TrainConfig =
            serde_json::from_str(&serde_json::to_string(&fresh).unwrap()).unwrap();
        assert_eq!(back.data, fresh.data);
    }

    #[test]
    fn walks_side_by_side_are_whole_steps_and_old_runs_keep_one_per_clip() {
        let mut config = TrainConfig::for_preset(Preset::Tiny);
        let walks = |c: &TrainConfig| c.clip_config().walks.map(|w| w.walks);
        assert_eq!(walks(&config), Some(8));
        (config.devices, config.grad_accum) = (3, 1);
        assert_eq!(walks(&config), Some(9));
        (config.devices, config.grad_accum) = (2, 5);
        assert_eq!(walks(&config), Some(10));
        config.walks = 1;
        assert_eq!(walks(&config), Some(10));
        config.walk_clips = 0;
        assert_eq!(walks(&config), None);
        let state = include_str!("../../checkpoints/small-synth/long-run/state.json");
        let json: serde_json::Value = serde_json::from_str(state).unwrap();
        let old: TrainConfig = serde_json::from_value(json["config"].clone()).unwrap();
        assert_eq!(old.walks, 1);
    }
}
