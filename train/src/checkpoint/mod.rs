//! Atomic checkpoints. A checkpoint is the directory `<run>/checkpoint/` holding `model.mpk`,
//! `optimizer.mpk` (Burn records at full precision) and `state.json` ([`TrainState`]).
//!
//! Saving writes everything into `<run>/checkpoint.tmp/` and syncs it; the current checkpoint
//! is then renamed to `checkpoint.prev/`, the new one renamed into place, and only then the
//! previous one removed. At every instant one complete checkpoint exists: `checkpoint/`, or,
//! after a crash between the two renames, `checkpoint.prev/`, which [`load`] falls back to.
//!
//! [`save_best`] writes `<run>/best/` the same way: the network and `state.json` of the
//! validation with the highest HOTA so far, for inference (it has no optimizer state).
//!
//! `state.json` ([`state`]) also records a content hash of each record file beside it
//! (`hashes`, see [`omnitrack_model::RecordHashes`]); loading refuses a file that differs from its
//! hash, naming it. Checkpoints written before the hashes were recorded load unchecked.

mod state;

pub use state::{BestValidation, NonFiniteCounters, STATE_VERSION, SamplerState, TrainState};

use crate::{Result, TrainError};
use burn::module::{AutodiffModule, Module};
use burn::optim::Optimizer;
use burn::record::{FullPrecisionSettings, NamedMpkBytesRecorder, Record, Recorder};
use burn::tensor::backend::AutodiffBackend;
use omnitrack_data::durable::{sync_dir, write_synced};
use omnitrack_model::{RecordHashes, read_record_file};
use omnitrack_model::{decode_fitting_record, load_error_message, on_record_stack};
use std::fs;
use std::path::{Path, PathBuf};

/// Name of the complete checkpoint directory inside a run directory.
pub const CHECKPOINT_DIR: &str = "checkpoint";
/// Name of the best-validation checkpoint directory inside a run directory.
pub const BEST_DIR: &str = "best";
const TMP_DIR: &str = "checkpoint.tmp";
const PREV_DIR: &str = "checkpoint.prev";
const BEST_TMP_DIR: &str = "best.tmp";
const BEST_PREV_DIR: &str = "best.prev";
const MODEL_FILE: &str = "model.mpk";
const OPTIMIZER_FILE: &str = "optimizer.mpk";
/// The run state and configuration of a checkpoint folder.
pub const STATE_FILE: &str = "state.json";

type Bytes = NamedMpkBytesRecorder<FullPrecisionSettings>;

/// Records and state read back from a checkpoint.
#[derive(Debug)]
pub struct LoadedCheckpoint<MR, OR> {
    /// The model record; apply with `Module::load_record`.
    pub model: MR,
    /// The optimizer record; apply with `Optimizer::load_record`.
    pub optimizer: OR,
    /// The training state.
    pub state: TrainState,
    /// The directory it was read from (`checkpoint/` or `checkpoint.prev/`).
    pub dir: PathBuf,
}

/// Writes a checkpoint of `model`, `optim` and `state` into `run_dir` atomically; returns the
/// checkpoint directory.
pub fn save<B, M, O>(run_dir: &Path, model: &M, optim: &O, state: &TrainState) -> Result<PathBuf>
where
    B: AutodiffBackend,
    M: AutodiffModule<B>,
    O: Optimizer<M, B>,
{
    let tmp = fresh_dir(&run_dir.join(TMP_DIR))?;
    let network = write_record::<B, _>(&tmp.join(MODEL_FILE), model.clone().into_record())?;
    let optimizer = write_record::<B, _>(&tmp.join(OPTIMIZER_FILE), optim.to_record())?;
    let hashes = RecordHashes::of(&[(MODEL_FILE, &network), (OPTIMIZER_FILE, &optimizer)]);
    write_state(&tmp, state, hashes)?;
    commit(run_dir, &tmp, CHECKPOINT_DIR, PREV_DIR)
}

/// Writes `model` and `state` into `run_dir/best/` atomically; returns that directory.
pub fn save_best<B, M>(run_dir: &Path, model: &M, state: &TrainState) -> Result<PathBuf>
where
    B: AutodiffBackend,
    M: AutodiffModule<B>,
{
    let tmp = fresh_dir(&run_dir.join(BEST_TMP_DIR))?;
    let network = write_record::<B, _>(&tmp.join(MODEL_FILE), model.clone().into_record())?;
    write_state(&tmp, state, RecordHashes::of(&[(MODEL_FILE, &network)]))?;
    commit(run_dir, &tmp, BEST_DIR, BEST_PREV_DIR)
}

/// An empty `dir`; one left by a crash during an earlier save was never the checkpoint of
/// record, so it is removed.
fn fresh_dir(dir: &Path) -> Result<PathBuf> {
    if dir.exists() {
        fs::remove_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;
    }
    fs::create_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;
    Ok(dir.to_path_buf())
}

fn write_state(dir: &Path, state: &TrainState, hashes: RecordHashes) -> Result<()> {
    let state_path = dir.join(STATE_FILE);
    write_synced(&state_path, &state::to_json(&state_path, state, hashes)?)?;
    Ok(sync_dir(dir)?)
}

/// Swaps the finished temporary directory in as `name`, keeping the previous one as `prev`
/// until the new one is in place.
fn commit(run_dir: &Path, tmp: &Path, name: &str, prev: &str) -> Result<PathBuf> {
    let current = run_dir.join(name);
    let prev = run_dir.join(prev);
    if current.exists() {
        if prev.exists() {
            fs::remove_dir_all(&prev).map_err(|e| TrainError::io(&prev, e))?;
        }
        fs::rename(&current, &prev).map_err(|e| TrainError::io(&current, e))?;
    }
    fs::rename(tmp, &current).map_err(|e| TrainError::io(tmp, e))?;
    sync_dir(run_dir)?;
    if prev.exists() {
        fs::remove_dir_all(&prev).map_err(|e| TrainError::io(&prev, e))?;
    }
    Ok(current)
}

/// Reads the checkpoint of `run_dir`: `checkpoint/`, or `checkpoint.prev/` when a save was
/// interrupted between its renames. A leftover `checkpoint.tmp/` is ignored. The model record
/// must fit `model`, the freshly initialised network it will be loaded into.
pub fn load<B, M, O>(
    run_dir: &Path,
    model: &M,
    device: &B::Device,
) -> Result<LoadedCheckpoint<<M as Module<B>>::Record, O::Record>>
where
    B: AutodiffBackend,
    M: AutodiffModule<B>,
    O: Optimizer<M, B>,
{
    let dir = [CHECKPOINT_DIR, PREV_DIR]
        .iter()
        .map(|name| run_dir.join(name))
        .find(|d| d.is_dir())
        .ok_or_else(|| TrainError::NoCheckpoint(run_dir.to_path_buf()))?;
    let (state, hashes) = read_state_and_hashes(&dir.join(STATE_FILE))?;
    let hashes = hashes.as_ref();
    Ok(LoadedCheckpoint {
        model: read_network::<B, _>(&dir, hashes, model, device)?,
        optimizer: read_record::<B, _>(&dir, OPTIMIZER_FILE, hashes, device)?,
        state,
        dir,
    })
}

/// Reads the network record of a checkpoint folder (`model.mpk` beside its `state.json`), for
/// a run that starts from it; it must fit `model`. The optimizer state, if any, is not read.
pub fn load_network<B, M>(dir: &Path, model: &M, device: &B::Device) -> Result<M::Record>
where
    B: AutodiffBackend,
    M: Module<B>,
{
    let (_, hashes) = read_state_and_hashes(&dir.join(STATE_FILE))?;
    read_network::<B, _>(dir, hashes.as_ref(), model, device)
}

/// Reads and parses a `state.json` of any format version.
pub fn read_state(path: &Path) -> Result<TrainState> {
    read_state_and_hashes(path).map(|(state, _)| state)
}

/// A `state.json`'s state and the hashes of its record files, if it records them.
fn read_state_and_hashes(path: &Path) -> Result<(TrainState, Option<RecordHashes>)> {
    let text = omnitrack_data::read_text(path)?;
    state::parse(path, &text)
}

/// Encodes `record` into `path`; returns the bytes written.
fn write_record<B: AutodiffBackend, R: Record<B>>(path: &Path, record: R) -> Result<Vec<u8>> {
    let error = |message| TrainError::Record {
        path: path.to_path_buf(),
        message,
    };
    let bytes = on_record_stack(|| Recorder::<B>::record(&Bytes::default(), record, ()))
        .map_err(error)?
        .map_err(|e| error(e.to_string()))?;
    write_synced(path, &bytes)?;
    Ok(bytes)
}

/// Reads the network record of checkpoint folder `dir`, checked against its hash, after
/// checking that it fits `model` (Burn's loading would panic on a list of another length).
fn read_network<B: AutodiffBackend, M: Module<B>>(
    dir: &Path,
    hashes: Option<&RecordHashes>,
    model: &M,
    device: &B::Device,
) -> Result<M::Record> {
    let bytes = read_record_file(dir, MODEL_FILE, hashes)?;
    decode_fitting_record(model, bytes, device).map_err(|e| TrainError::Record {
        path: dir.join(MODEL_FILE),
        message: e.to_string(),
    })
}

/// Reads the record file `name` of checkpoint folder `dir`, checked against its hash.
fn read_record<B: AutodiffBackend, R: Record<B>>(
    dir: &Path,
    name: &str,
    hashes: Option<&RecordHashes>,
    device: &B::Device,
) -> Result<R> {
    let bytes = read_record_file(dir, name, hashes)?;
    let error = |message| TrainError::Record {
        path: dir.join(name),
        message,
    };
    on_record_stack(|| Recorder::<B>::load(&Bytes::default(), bytes, device))
        .map_err(error)?
        .map_err(|e| error(load_error_message(&e)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::TrainConfig;
    use crate::schedule::{Schedule, ScheduleConfig};
    use burn::backend::{Autodiff, NdArray};
    use burn::nn::{Linear, LinearConfig};
    use burn::optim::adaptor::OptimizerAdaptor;
    use burn::optim::{AdamW, AdamWConfig, GradientsParams};
    use burn::tensor::Tensor;
    use omnitrack_model::OmniTrackConfig;
    use omnitrack_model::Preset;

    type B = Autodiff<NdArray<f32>>;
    type Opt = OptimizerAdaptor<AdamW, Linear<B>, B>;

    fn state(step: u64) -> TrainState {
        let config = ScheduleConfig {
            base_lr: 1e-2,
            warmup_steps: 0,
            min_lr_ratio: 0.1,
            backbone_lr_multiplier: 1.0,
        };
        TrainState {
            step,
            sampler: SamplerState { position: 2 * step },
            schedule: Schedule::new(config, 6).unwrap(),
            non_finite: NonFiniteCounters::default(),
            config: TrainConfig::for_preset(Preset::Tiny),
            seconds: 1.5 * step as f64,
            best: None,
        }
    }

    /// A state as JSON, to compare states (the network configuration has no `PartialEq`).
    fn json(state: &TrainState) -> serde_json::Value {
        serde_json::to_value(state).unwrap()
    }

    fn optimizer() -> Opt {
        AdamWConfig::new()
            .with_epsilon(1e-8)
            .with_weight_decay(1e-2)
            .init()
    }

    fn train(mut model: Linear<B>, optim: &mut Opt, steps: std::ops::Range<u64>) -> Linear<B> {
        let device = Default::default();
        let x = Tensor::<B, 2>::from_data(
            [[0.5, -1.0, 2.0], [1.5, 0.3, -0.7], [0.1, 0.2, 0.3]],
            &device,
        );
        let y = Tensor::<B, 2>::from_data([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]], &device);
        let schedule = state(0).schedule;
        for step in steps {
            let loss = (model.forward(x.clone()) - y.clone())
                .powf_scalar(2.0)
                .mean();
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optim.step(schedule.lr_at(step), model, grads);
        }
        model
    }

    fn weights(model: &Linear<B>) -> Vec<f32> {
        let mut w = model.weight.val().into_data().to_vec::<f32>().unwrap();
        w.extend(
            model
                .bias
                .as_ref()
                .unwrap()
                .val()
                .into_data()
                .to_vec::<f32>()
                .unwrap(),
        );
        w
    }

    #[test]
    fn resume_equals_uninterrupted() {
        let device = Default::default();
        let run = tempfile::tempdir().unwrap();
        let start = LinearConfig::new(3, 2).init::<B>(&device);
        // Reading the weights initialises Burn's lazy parameters; clones made before that would
        // each draw their own random initial values.
        let initial = weights(&start);
        let mut optim = optimizer();
        let straight = train(start.clone(), &mut optim, 0..6);

        let mut optim = optimizer();
        let half = train(start, &mut optim, 0..3);
        save(run.path(), &half, &optim, &state(3)).unwrap();
        // A second save exercises the rename of an existing checkpoint.
        let dir = save(run.path(), &half, &optim, &state(3)).unwrap();
        assert_eq!(dir, run.path().join(CHECKPOINT_DIR));
        assert!(!run.path().join(PREV_DIR).exists());
        assert!(!run.path().join(TMP_DIR).exists());

        let shape = LinearConfig::new(3, 2).init::<B>(&device);
        let loaded = load::<B, Linear<B>, Opt>(run.path(), &shape, &device).unwrap();
        assert_eq!(json(&loaded.state), json(&state(3)));
        let fresh = LinearConfig::new(3, 2)
            .init::<B>(&device)
            .load_record(loaded.model);
        let mut fresh_optim = optimizer().load_record(loaded.optimizer);
        let resumed = train(fresh, &mut fresh_optim, 3..6);
        let (a, b) = (weights(&straight), weights(&resumed));
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() <= 1e-6, "{a:?} vs {b:?}");
        }
        assert_ne!(weights(&half), initial, "training must change the weights");
        assert_ne!(weights(&half), a);
    }

    #[test]
    fn a_state_file_with_a_byte_order_mark_is_read() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(STATE_FILE);
        let s = state(4);
        let text = serde_json::to_string(&s).unwrap();
        fs::write(&path, format!("\u{feff}{text}")).unwrap();
        assert_eq!(json(&read_state(&path).unwrap()), json(&s));
    }

    #[test]
    fn best_checkpoint_holds_the_network_and_its_state() {
        let run = tempfile::tempdir().unwrap();
        let model = LinearConfig::new(3, 2).init::<B>(&Default::default());
        let mut s = state(4);
        s.best = Some(BestValidation { step: 4, hota: 0.4 });
        save_best(run.path(), &model, &s).unwrap();
        let dir = save_best(run.path(), &model, &s).unwrap();
        assert_eq!(dir, run.path().join(BEST_DIR));
        assert!(dir.join(MODEL_FILE).is_file() && !dir.join(OPTIMIZER_FILE).exists());
        assert!(!run.path().join(BEST_TMP_DIR).exists());
        assert!(!run.path().join(BEST_PREV_DIR).exists());
        assert_eq!(json(&read_state(&dir.join(STATE_FILE)).unwrap()), json(&s));
        // It is not a checkpoint to resume from.
        assert!(load_state(run.path()).is_err());
    }

    #[test]
    fn states_written_before_best_was_recorded_still_load() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(STATE_FILE);
        let mut saved = json(&state(2));
        saved.as_object_mut().unwrap().remove("best");
        fs::write(&path, saved.to_string()).unwrap();
        assert_eq!(json(&read_state(&path).unwrap()), json(&state(2)));
    }

    #[test]
    fn a_state_round_trips_through_its_file() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = state(7);
        s.best = Some(BestValidation {
            step: 6,
            hota: 0.25,
        });
        s.non_finite = NonFiniteCounters {
            total: 3,
            consecutive: 1,
        };
        let hashes = RecordHashes::of(&[(MODEL_FILE, b"network")]);
        write_state(dir.path(), &s, hashes.clone()).unwrap();
        let path = dir.path().join(STATE_FILE);
        let written: serde_json::Value = serde_json::from_slice(&fs::read(&path).unwrap()).unwrap();
        assert_eq!(written["version"], STATE_VERSION);
        let (back, read_hashes) = read_state_and_hashes(&path).unwrap();
        assert_eq!(json(&back), json(&s));
        assert_eq!(read_hashes, Some(hashes));
    }

    /// The shipped checkpoint's two earlier runs saved `state.json` in the first format: its
    /// elapsed seconds are inside `config`, with the unused `epoch` and `rng_state` beside them.
    #[test]
    fn the_first_format_state_loads_through_the_migration() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../checkpoints/small-synth");
        for path in [
            root.join("classic-ft").join(STATE_FILE),
            root.join("long-run").join(STATE_FILE),
        ] {
            let text = fs::read_to_string(&path).unwrap();
            let raw: serde_json::Value = serde_json::from_str(&text).unwrap();
            assert!(raw.get("version").is_none(), "{}", path.display());
            let (state, hashes) = read_state_and_hashes(&path).unwrap();
            assert_eq!(state.step, raw["step"].as_u64().unwrap());
            assert_eq!(
                state.sampler.position,
                raw["sampler"]["position"].as_u64().unwrap()
            );
            assert_eq!(state.seconds, raw["config"]["seconds"].as_f64().unwrap());
            assert_eq!(state.config.preset, "small");
            // As `infer` reads it (fields added since take their defaults in both).
            let model: OmniTrackConfig =
                serde_json::from_value(raw["config"]["model"].clone()).unwrap();
            assert_eq!(
                serde_json::to_value(&state.config.model).unwrap(),
                serde_json::to_value(&model).unwrap()
            );
            assert_eq!(hashes, None, "it was written before the hashes");
            // Saved again, it is of the current format and reads back the same.
            let dir = tempfile::tempdir().unwrap();
            write_state(dir.path(), &state, RecordHashes::of(&[])).unwrap();
            let again = read_state(&dir.path().join(STATE_FILE)).unwrap();
            assert_eq!(json(&again), json(&state));
        }
        let classic = read_state(&root.join("classic-ft").join(STATE_FILE)).unwrap();
        assert_eq!(classic.step, 1620);
        assert_eq!(classic.seconds, 1499.205811861);
        assert_eq!(
            classic.best,
            Some(BestValidation {
                step: 1620,
                hota: 0.6431789033308211
            })
        );
    }

    #[test]
    fn a_state_of_a_newer_format_is_refused_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(STATE_FILE);
        let mut saved = json(&state(1));
        saved["version"] = serde_json::json!(STATE_VERSION + 1);
        fs::write(&path, saved.to_string()).unwrap();
        let err = read_state(&path).unwrap_err();
        assert!(matches!(err, TrainError::StateVersion { .. }), "{err}");
        assert!(
            err.to_string().contains(&path.display().to_string()),
            "{err}"
        );
    }

    fn saved_run() -> tempfile::TempDir {
        let run = tempfile::tempdir().unwrap();
        let model = LinearConfig::new(3, 2).init::<B>(&Default::default());
        save(run.path(), &model, &optimizer(), &state(5)).unwrap();
        run
    }

    fn load_state(run: &Path) -> Result<TrainState> {
        let device = Default::default();
        let shape = LinearConfig::new(3, 2).init::<B>(&device);
        load::<B, Linear<B>, Opt>(run, &shape, &device).map(|c| c.state)
    }

    #[test]
    fn a_model_record_of_another_network_is_refused_naming_the_file() {
        let run = saved_run();
        let device = Default::default();
        let wider = LinearConfig::new(3, 4).init::<B>(&device);
        let Err(err) = load::<B, Linear<B>, Opt>(run.path(), &wider, &device) else {
            panic!("a record of another network was loaded");
        };
        let msg = err.to_string();
        assert!(matches!(err, TrainError::Record { .. }), "{msg}");
        assert!(
            msg.contains(MODEL_FILE) && msg.contains("shape is [2] where the network has [4]"),
            "{msg}"
        );
        let dir = run.path().join(CHECKPOINT_DIR);
        assert!(load_network::<B, _>(&dir, &wider, &device).is_err());
    }

    #[test]
    fn half_written_tmp_does_not_break_loading_or_saving() {
        let run = saved_run();
        let tmp = run.path().join(TMP_DIR);
        fs::create_dir_all(&tmp).unwrap();
        fs::write(tmp.join(MODEL_FILE), b"trunc").unwrap();
        assert_eq!(load_state(run.path()).unwrap().step, 5);
        let model = LinearConfig::new(3, 2).init::<B>(&Default::default());
        save(run.path(), &model, &optimizer(), &state(6)).unwrap();
        assert_eq!(load_state(run.path()).unwrap().step, 6);
    }

    #[test]
    fn crash_between_renames_falls_back_to_prev() {
        let run = saved_run();
        fs::rename(run.path().join(CHECKPOINT_DIR), run.path().join(PREV_DIR)).unwrap();
        assert_eq!(load_state(run.path()).unwrap().step, 5);
    }

    #[test]
    fn corrupt_state_names_the_file() {
        let run = saved_run();
        let path = run.path().join(CHECKPOINT_DIR).join(STATE_FILE);
        fs::write(&path, b"{\"step\": 5,").unwrap();
        let err = load_state(run.path()).unwrap_err();
        assert!(matches!(err, TrainError::Json { .. }));
        assert!(
            err.to_string().contains(&path.display().to_string()),
            "{err}"
        );
    }

    #[test]
    fn corrupt_record_names_the_file() {
        let run = saved_run();
        let path = run.path().join(CHECKPOINT_DIR).join(OPTIMIZER_FILE);
        fs::write(&path, b"not a record").unwrap();
        let err = load_state(run.path()).unwrap_err();
        assert!(err.to_string().contains(OPTIMIZER_FILE), "{err}");
    }

    /// Changes one bit of the first weight of the saved network: the record still decodes and
    /// fits, only a value differs.
    fn flip_a_weight(run: &Path) {
        let device = Default::default();
        let shape = LinearConfig::new(3, 2).init::<B>(&device);
        let loaded = load::<B, Linear<B>, Opt>(run, &shape, &device).unwrap();
        let first = weights(&shape.load_record(loaded.model))[0].to_le_bytes();
        let path = run.join(CHECKPOINT_DIR).join(MODEL_FILE);
        let mut bytes = fs::read(&path).unwrap();
        let at = bytes.windows(4).position(|w| w == first).unwrap();
        bytes[at] ^= 1;
        fs::write(&path, bytes).unwrap();
    }

    /// Removes the hashes from a checkpoint's `state.json`, as in one written before them.
    fn forget_hashes(run: &Path) {
        let path = run.join(CHECKPOINT_DIR).join(STATE_FILE);
        let mut json: serde_json::Value =
            serde_json::from_slice(&fs::read(&path).unwrap()).unwrap();
        assert!(json.as_object_mut().unwrap().remove("hashes").is_some());
        fs::write(&path, json.to_string()).unwrap();
    }

    #[test]
    fn a_changed_network_record_is_refused_naming_the_file() {
        let run = saved_run();
        flip_a_weight(run.path());
        let err = load_state(run.path()).unwrap_err().to_string();
        assert!(
            err.contains(MODEL_FILE) && err.contains("differs from the sha256"),
            "{err}"
        );
        let dir = run.path().join(CHECKPOINT_DIR);
        let shape = LinearConfig::new(3, 2).init::<B>(&Default::default());
        let Err(err) = load_network::<B, _>(&dir, &shape, &Default::default()) else {
            panic!("a changed record was loaded");
        };
        assert!(err.to_string().contains(MODEL_FILE), "{err}");
        // Without its hashes the same checkpoint loads, as those of older runs do.
        forget_hashes(run.path());
        assert_eq!(load_state(run.path()).unwrap().step, 5);
    }

    #[test]
    fn a_truncated_optimizer_record_is_named_in_one_line() {
        let run = saved_run();
        let path = run.path().join(CHECKPOINT_DIR).join(OPTIMIZER_FILE);
        let bytes = fs::read(&path).unwrap();
        fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let err = load_state(run.path()).unwrap_err().to_string();
        assert!(
            err.contains(OPTIMIZER_FILE) && err.contains("differs"),
            "{err}"
        );
        forget_hashes(run.path());
        for len in [bytes.len() / 2, bytes.len() - 1, bytes.len() - 40, 16, 0] {
            fs::write(&path, &bytes[..len]).unwrap();
            let err = load_state(run.path()).unwrap_err().to_string();
            assert!(
                err.contains(OPTIMIZER_FILE) && err.contains("truncated"),
                "{len}: {err}"
            );
            assert_eq!(err.lines().count(), 1, "{len}: {err}");
            assert!(!err.contains("0.14"), "{len}: {err}");
        }
    }

    #[test]
    fn state_json_records_the_hashes_of_its_records() {
        let run = saved_run();
        let dir = run.path().join(CHECKPOINT_DIR);
        let json: serde_json::Value =
            serde_json::from_slice(&fs::read(dir.join(STATE_FILE)).unwrap()).unwrap();
        let hashes: RecordHashes = serde_json::from_value(json["hashes"].clone()).unwrap();
        let expected = RecordHashes::of(&[
            (MODEL_FILE, &fs::read(dir.join(MODEL_FILE)).unwrap()),
            (OPTIMIZER_FILE, &fs::read(dir.join(OPTIMIZER_FILE)).unwrap()),
        ]);
        assert_eq!(hashes, expected);
    }

    #[test]
    fn missing_checkpoint_is_an_error() {
        let run = tempfile::tempdir().unwrap();
        assert!(matches!(
            load_state(run.path()),
            Err(TrainError::NoCheckpoint(_))
        ));
    }
}
