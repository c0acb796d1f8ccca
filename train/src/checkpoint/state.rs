//! `state.json`: everything besides the network and optimizer that a run needs to continue
//! exactly, and the content hashes of the record files beside it.
//!
//! The current layout (format version [`STATE_VERSION`]) is documented in docs/development.md,
//! "The run folder". Older files still load: version 1 (no `version` field) kept the elapsed
//! seconds inside `config` as `config.seconds`, and recorded an `epoch` that never advanced and
//! an `rng_state` that was never read; both are ignored when read.

use std::path::Path;

use omnitrack_model::RecordHashes;
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::schedule::Schedule;
use crate::{Result, TrainError};

/// The `state.json` format this version writes.
pub const STATE_VERSION: u32 = 2;

/// Counters of skipped steps whose loss was NaN or infinite.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct NonFiniteCounters {
    /// Skipped steps over the whole run.
    pub total: u64,
    /// Skipped steps since the last finite one.
    pub consecutive: u64,
}

/// Where the clip loader goes on from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SamplerState {
    /// Clips drawn so far ([`omnitrack_data::clip::ClipLoader::position`]).
    pub position: u64,
}

/// The step and HOTA of the best validation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BestValidation {
    /// Step of the validation.
    pub step: u64,
    /// Its HOTA in `[0, 1]`.
    pub hota: f64,
}

/// Everything besides the network and optimizer needed to continue a run exactly.
#[derive(Debug, Clone, Serialize)]
pub struct TrainState {
    /// Number of optimizer steps done.
    pub step: u64,
    /// The clip loader's position.
    pub sampler: SamplerState,
    /// The learning-rate schedule.
    pub schedule: Schedule,
    /// Non-finite loss counters.
    pub non_finite: NonFiniteCounters,
    /// The run's full configuration (`infer` reads its `model` and `extend_fraction`).
    pub config: TrainConfig,
    /// Wall-clock seconds the run had trained when the state was saved.
    pub seconds: f64,
    /// The validation with the highest HOTA so far (its network is in `best/`).
    pub best: Option<BestValidation>,
}

/// A `state.json` as written: the format version, the state and the hashes of the record
/// files beside it.
#[derive(Serialize)]
struct StateFile<'a> {
    version: u32,
    #[serde(flatten)]
    state: &'a TrainState,
    hashes: RecordHashes,
}

/// A `state.json` of any version, as read.
#[derive(Deserialize)]
struct SavedState {
    /// Absent in version 1.
    #[serde(default = "first_version")]
    version: u32,
    step: u64,
    sampler: SamplerState,
    schedule: Schedule,
    non_finite: NonFiniteCounters,
    config: TrainConfig,
    /// Absent in version 1, which kept it in `config` ([`FirstVersionSeconds`]).
    #[serde(default)]
    seconds: Option<f64>,
    /// Absent in states written before the best validation was recorded.
    #[serde(default)]
    best: Option<BestValidation>,
    /// Absent in states written before the hashes were recorded; those load unchecked.
    #[serde(default)]
    hashes: Option<RecordHashes>,
}

/// Where version 1 kept the elapsed seconds: `config.seconds` (absent before a first save).
#[derive(Deserialize)]
struct FirstVersionSeconds {
    config: SecondsInConfig,
}

#[derive(Deserialize)]
struct SecondsInConfig {
    #[serde(default)]
    seconds: Option<f64>,
}

fn first_version() -> u32 {
    1
}

/// The JSON text of `state` with `hashes`.
pub(super) fn to_json(path: &Path, state: &TrainState, hashes: RecordHashes) -> Result<Vec<u8>> {
    let file = StateFile {
        version: STATE_VERSION,
        state,
        hashes,
    };
    serde_json::to_vec_pretty(&file).map_err(|error| TrainError::Json {
        path: path.to_path_buf(),
        error,
    })
}

/// Parses the `state.json` text read from `path`, of any version, into the current state and
/// the hashes it records.
pub(super) fn parse(path: &Path, text: &str) -> Result<(TrainState, Option<RecordHashes>)> {
    let json = |error| TrainError::Json {
        path: path.to_path_buf(),
        error,
    };
    let saved: SavedState = serde_json::from_str(text).map_err(json)?;
    if saved.version > STATE_VERSION {
        return Err(TrainError::StateVersion {
            path: path.to_path_buf(),
            version: saved.version,
        });
    }
    let seconds = match saved.seconds {
        Some(seconds) => seconds,
        None => {
            let first: FirstVersionSeconds = serde_json::from_str(text).map_err(json)?;
            first.config.seconds.unwrap_or(0.0)
        }
    };
    let state = TrainState {
        step: saved.step,
        sampler: saved.sampler,
        schedule: saved.schedule,
        non_finite: saved.non_finite,
        config: saved.config,
        seconds,
        best: saved.best,
    };
    Ok((state, saved.hashes))
}
