//! Setting a run up: the network, optimizer and state it starts from (fresh, resumed, from
//! `--init` or from backbone weights), its folder, data, clip loader and logs.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::Optimizer;
use burn::prelude::{Backend, Tensor};
use burn::tensor::backend::AutodiffBackend;
use omnitrack_data::clip::ClipLoader;
use omnitrack_model::OmniTrack;
use omnitrack_model::TorchvisionLoad;
use omnitrack_model::ops::TrackerBackend;

use super::Trainer;
use super::run::TRAIN_COLUMNS;
use crate::checkpoint::{self, NonFiniteCounters, SamplerState, TrainState};
use crate::config::{Budget, TrainConfig};
use crate::data::RunData;
use crate::log::{CsvLog, validation_columns};
use crate::optim::TrainOptimizer;
use crate::parallel::Devices;
use crate::schedule::Schedule;
use crate::{Result, TrainError};

/// The network, optimizer and state a run starts from.
struct Start<B: AutodiffBackend> {
    model: OmniTrack<B>,
    optim: TrainOptimizer<B>,
    state: TrainState,
    /// What loading the backbone weights did, if they were loaded.
    backbone_load: Option<TorchvisionLoad>,
}

impl<B> Trainer<B>
where
    B: AutodiffBackend + TrackerBackend,
    B::InnerBackend: TrackerBackend,
{
    /// Starts a new run in `run_dir`, or resumes the one there, on one device.
    pub fn new(
        config: TrainConfig,
        run_dir: &Path,
        resume: bool,
        device: B::Device,
    ) -> Result<Self> {
        Self::on_devices(config, run_dir, resume, vec![device])
    }

    /// Starts a new run in `run_dir`, or resumes the one there, data-parallel over `devices`
    /// (the first holds the network; `parallel.rs`). `config.devices` must be their
    /// number.
    pub fn on_devices(
        config: TrainConfig,
        run_dir: &Path,
        resume: bool,
        devices: Vec<B::Device>,
    ) -> Result<Self> {
        check_steps_config(&config, devices.len())?;
        let devices = Devices::new(devices, &config.model)?;
        let start = starting_point::<B>(&config, run_dir, resume, devices.main())?;
        // After the checks above, so that a refused start leaves no empty run folder.
        let data = prepare_run_folder(&config, run_dir)?;
        let mut state = start.state;
        let loader = clip_loader(&config, &data, &state)?;
        let columns = validation_columns(data.heldout.is_some(), data.train_probe.is_some());
        let (train_log, val_log) = open_logs(run_dir, resume, state.step, &columns)?;
        let seconds_before = state.seconds;
        if resume {
            // The budget (and the other flags a resume may change) hold for the rest of the
            // run, so a later resume without them goes on with them.
            state.config = config.clone();
        }
        let resumed_at = resume.then_some(state.step);
        let mut trainer = Self {
            config,
            devices,
            run_dir: run_dir.to_path_buf(),
            model: start.model,
            optim: start.optim,
            state,
            data,
            loader,
            train_log,
            val_log,
            started: Instant::now(),
            seconds_before,
            resumed_at,
            last_validation: None,
            backbone_load: start.backbone_load,
        };
        trainer.fit_schedule()?;
        Ok(trainer)
    }
}

/// Refuses a step that takes no clip, and a device list that the configuration does not
/// record.
fn check_steps_config(config: &TrainConfig, devices: usize) -> Result<()> {
    if config.grad_accum == 0 {
        return Err(TrainError::InvalidInput(
            "--grad-accum must be at least 1 (clips per step on each device)".to_string(),
        ));
    }
    if config.devices != devices {
        return Err(TrainError::InvalidInput(format!(
            "the configuration records {} training devices, but {devices} were given",
            config.devices
        )));
    }
    Ok(())
}

/// The seeded fresh network, optimizer and state, replaced by the checkpoint's when resuming;
/// a new run takes its network from `--init` or its backbone from torchvision weights.
fn starting_point<B>(
    config: &TrainConfig,
    run_dir: &Path,
    resume: bool,
    device: &B::Device,
) -> Result<Start<B>>
where
    B: AutodiffBackend + TrackerBackend,
{
    B::seed(device, config.seed);
    let mut model = config.model.init::<B>(device)?;
    if !resume && config.init.is_none() {
        initialise_now(&model);
    }
    let mut optim = config.optim.init::<B>();
    let mut state = fresh_state(config)?;
    let mut backbone_load = None;
    if resume {
        let loaded =
            checkpoint::load::<B, OmniTrack<B>, TrainOptimizer<B>>(run_dir, &model, device)?;
        model = model.load_record(loaded.model);
        optim = optim.load_record(loaded.optimizer);
        state = loaded.state;
    } else if let Some(init) = &config.init {
        let record = init_network::<B>(config, init, &model, device)?;
        model = model.load_record(record);
    } else if let Some(weights) = &config.backbone_weights {
        backbone_load = Some(load_backbone(&mut model, &weights.path)?);
    }
    Ok(Start {
        model,
        optim,
        state,
        backbone_load,
    })
}

/// Draws every parameter of a fresh network now, in the module's visiting order. Burn
/// initialises a parameter when it is first read, so without this the values a seed gives
/// would depend on which code reads them first: the first forward pass on one device, or the
/// copy to the other devices when there are several.
fn initialise_now<B: AutodiffBackend>(model: &OmniTrack<B>) {
    struct Touch;
    impl<B: Backend> ModuleVisitor<B> for Touch {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<B, D>>) {
            let _ = param.val();
        }
    }
    model.visit(&mut Touch);
}

/// Makes `run_dir` and prepares the run's data in it. A folder made here goes again when its
/// data are refused, so that a refused start leaves nothing behind.
fn prepare_run_folder(config: &TrainConfig, run_dir: &Path) -> Result<RunData> {
    let new_folder = !run_dir.exists();
    std::fs::create_dir_all(run_dir).map_err(|e| TrainError::io(run_dir, e))?;
    let probe = config.score_train_sequence;
    RunData::prepare(&config.data, config.skip_bad_frames, probe, run_dir).inspect_err(|_| {
        if new_folder {
            let _ = std::fs::remove_dir_all(run_dir);
        }
    })
}

/// The training clip loader, at the position `state` records.
fn clip_loader(config: &TrainConfig, data: &RunData, state: &TrainState) -> Result<ClipLoader> {
    Ok(ClipLoader::new(
        Arc::new(data.train.clone()),
        &config.clip_config(),
        state.sampler.position,
    )?)
}

fn fresh_state(config: &TrainConfig) -> Result<TrainState> {
    let total = match config.budget {
        Budget::Steps(n) => n.max(1),
        // Refitted after the probe steps.
        Budget::Minutes(_) => 100_000,
        // Fitted to the data's size once it is loaded.
        Budget::Epochs(_) => 1,
    };
    Ok(TrainState {
        step: 0,
        sampler: SamplerState::default(),
        schedule: Schedule::new(config.schedule, total)?,
        non_finite: NonFiniteCounters::default(),
        config: config.clone(),
        seconds: 0.0,
        best: None,
    })
}

/// The network of the checkpoint folder `init`, which must have the run's architecture (that
/// of `model`, freshly initialised).
fn init_network<B: AutodiffBackend + TrackerBackend>(
    config: &TrainConfig,
    init: &Path,
    model: &OmniTrack<B>,
    device: &B::Device,
) -> Result<<OmniTrack<B> as Module<B>>::Record> {
    let source = checkpoint::read_state(&init.join(checkpoint::STATE_FILE))?;
    // Compared as JSON (the configuration has no `PartialEq`); fields added since the
    // checkpoint was written have taken their defaults when it was read.
    let theirs = serde_json::to_value(&source.config.model).ok();
    if theirs != serde_json::to_value(&config.model).ok() {
        return Err(TrainError::InvalidInput(format!(
            "{}: its network ({} preset) differs from this run's ({} preset); pass the \
             --preset and ablation flags it was trained with",
            init.display(),
            source.config.preset,
            config.preset,
        )));
    }
    checkpoint::load_network::<B, OmniTrack<B>>(init, model, device)
}

/// Loads torchvision weights into `model`'s backbone. Out of line: the backbone it moves
/// would otherwise enlarge `Trainer::new`'s frame past a test thread's stack in debug builds.
#[inline(never)]
fn load_backbone<B: AutodiffBackend>(
    model: &mut OmniTrack<B>,
    path: &Path,
) -> Result<TorchvisionLoad> {
    let (backbone, report) = model.backbone.clone().load_torchvision(path)?;
    model.backbone = backbone;
    Ok(report)
}

fn open_logs(
    run_dir: &Path,
    resume: bool,
    step: u64,
    val_columns: &[&str],
) -> Result<(CsvLog, CsvLog)> {
    let train = run_dir.join("train.csv");
    let val = run_dir.join("val.csv");
    if resume {
        // Rows of steps after the checkpoint are redone; validation rows at the checkpoint's step stay.
        let train_log = CsvLog::resume(&train, &TRAIN_COLUMNS, step.saturating_sub(1))?;
        Ok((train_log, CsvLog::resume(&val, val_columns, step)?))
    } else {
        Ok((
            CsvLog::create(&train, &TRAIN_COLUMNS)?,
            CsvLog::create(&val, val_columns)?,
        ))
    }
}
