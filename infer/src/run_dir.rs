//! Finding the checkpoint to run and the folder to write to.
//!
//! A checkpoint folder holds `state.json` (with the weights next to it); a training run folder
//! holds the latest one as `checkpoint/` and the one of its best validation as `best/`. A run
//! folder resolves to `best/` when there is one (the network that validated best), else to
//! `checkpoint/`. Without `--checkpoint` the newest run under `runs/` with a checkpoint is used,
//! else the checkpoint shipped with the repository, whose files are built into the binaries
//! so that it is found from any working folder (and after `cargo install`).
//!
//! A checkpoint folder may also hold `tracker-<mode>.json`: Tracklet Management thresholds tuned
//! for that network in that mode, used when the user gives none (the shipped checkpoint has
//! `tracker-e2e.json`, docs/tracker.md "Thresholds shipped with a checkpoint").

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use crate::branch_controller::Mode;
use crate::error::{InferError, Result};
use crate::tracklet_manager::ManagerConfig;

/// Where training runs are written, relative to the working folder.
pub const RUNS_DIR: &str = "runs";
/// The checkpoint shipped with the repository, relative to the repository root.
pub(crate) const SHIPPED_CHECKPOINT: &str = "checkpoints/small-synth";
/// The shipped checkpoint's `state.json`, built in.
pub(crate) const SHIPPED_STATE: &str = include_str!("../../checkpoints/small-synth/state.json");
/// The shipped checkpoint's `model.mpk`, built in (about 5 MB).
pub(crate) static SHIPPED_MODEL: &[u8] = include_bytes!("../../checkpoints/small-synth/model.mpk");
/// The shipped checkpoint's thresholds for `--mode e2e`, built in.
const SHIPPED_TRACKER_E2E: &str = include_str!("../../checkpoints/small-synth/tracker-e2e.json");
/// The file that marks a checkpoint folder.
pub const STATE_FILE: &str = "state.json";
/// The latest checkpoint folder inside a run folder.
pub const CHECKPOINT_DIR: &str = "checkpoint";
/// The best-validation checkpoint folder inside a run folder.
pub const BEST_DIR: &str = "best";

/// How the checkpoint was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CheckpointOrigin {
    /// Given on the command line.
    Given,
    /// The newest run under the runs folder.
    LatestRun,
    /// The checkpoint shipped with the repository, built into the binary.
    Shipped,
}

impl std::fmt::Display for CheckpointOrigin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Given => "given",
            Self::LatestRun => "newest run",
            Self::Shipped => "shipped, built in",
        })
    }
}

/// A checkpoint to load and how it was found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ResolvedCheckpoint {
    /// A checkpoint folder (the one holding `state.json`) given on the command line.
    Given(PathBuf),
    /// The checkpoint folder of the newest run under the runs folder.
    LatestRun(PathBuf),
    /// The checkpoint shipped with the repository (`checkpoints/small-synth`), built into the
    /// binary.
    Shipped,
}

impl ResolvedCheckpoint {
    /// The checkpoint folder on disk; `None` for the built-in shipped checkpoint.
    pub fn folder(&self) -> Option<&Path> {
        match self {
            Self::Given(path) | Self::LatestRun(path) => Some(path),
            Self::Shipped => None,
        }
    }

    /// The thresholds this checkpoint ships for `mode` (`tracker-<mode>.json` in its folder)
    /// and the file they came from; `None` when it ships none. A file that is there but
    /// unreadable or invalid is an error naming it.
    pub fn tracker_config(&self, mode: Mode) -> Result<Option<(PathBuf, ManagerConfig)>> {
        let name = format!("tracker-{mode}.json");
        let Some(folder) = self.folder() else {
            let path = Path::new(SHIPPED_CHECKPOINT).join(&name);
            return match mode {
                Mode::E2e => Ok(Some((
                    path.clone(),
                    ManagerConfig::from_json(SHIPPED_TRACKER_E2E, &path)?,
                ))),
                _ => Ok(None),
            };
        };
        let path = folder.join(name);
        if !path.exists() {
            return Ok(None);
        }
        let config = ManagerConfig::from_json_file(&path)?;
        Ok(Some((path, config)))
    }

    /// How it was found.
    pub(crate) fn origin(&self) -> CheckpointOrigin {
        match self {
            Self::Given(_) => CheckpointOrigin::Given,
            Self::LatestRun(_) => CheckpointOrigin::LatestRun,
            Self::Shipped => CheckpointOrigin::Shipped,
        }
    }
}

impl std::fmt::Display for ResolvedCheckpoint {
    /// The folder (or the shipped checkpoint's name) and, in brackets, how it was found.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let folder = self.folder().unwrap_or(Path::new(SHIPPED_CHECKPOINT));
        write!(f, "{} ({})", folder.display(), self.origin())
    }
}

/// The checkpoint to use: `given` (a run folder or a checkpoint folder), else the newest run
/// under `runs` with a checkpoint, else the shipped one; an error when `given` is not a
/// checkpoint.
pub fn resolve_checkpoint(given: Option<&Path>, runs: &Path) -> Result<ResolvedCheckpoint> {
    if let Some(path) = given {
        return given_checkpoint(path).map(ResolvedCheckpoint::Given);
    }
    Ok(latest_run(runs)?.map_or(ResolvedCheckpoint::Shipped, ResolvedCheckpoint::LatestRun))
}

/// The checkpoint folder of `dir`: `dir/best`, else `dir/checkpoint` for a run folder, `dir`
/// itself for a checkpoint folder.
pub(crate) fn checkpoint_in(dir: &Path) -> Option<PathBuf> {
    [
        dir.join(BEST_DIR),
        dir.join(CHECKPOINT_DIR),
        dir.to_path_buf(),
    ]
    .into_iter()
    .find(|d| d.join(STATE_FILE).is_file())
}

/// The checkpoint folder of a run or checkpoint folder named by the user (`--checkpoint`,
/// `train --init`); an error naming `path` when it is neither.
pub fn given_checkpoint(path: &Path) -> Result<PathBuf> {
    let fail = |message: String| InferError::Checkpoint {
        path: path.to_path_buf(),
        message,
    };
    if !path.exists() {
        return Err(fail("no such checkpoint or run folder".into()));
    }
    if !path.is_dir() {
        return Err(fail(
            "not a folder (expected a run or checkpoint folder)".into(),
        ));
    }
    checkpoint_in(path).ok_or_else(|| {
        fail(format!(
            "neither a run folder ({CHECKPOINT_DIR}/{STATE_FILE}) nor a checkpoint folder \
             ({STATE_FILE})"
        ))
    })
}

/// The checkpoint of the run under `runs` whose `state.json` was written last (ties: the last
/// name); `None` when `runs` does not exist or has no checkpoint.
fn latest_run(runs: &Path) -> Result<Option<PathBuf>> {
    let entries = match std::fs::read_dir(runs) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(InferError::io(runs, &e)),
    };
    let mut best: Option<(SystemTime, PathBuf)> = None;
    for entry in entries {
        let dir = entry.map_err(|e| InferError::io(runs, &e))?.path();
        let state = dir.join(CHECKPOINT_DIR).join(STATE_FILE);
        let Ok(modified) = state.metadata().and_then(|m| m.modified()) else {
            continue; // not a run with a checkpoint
        };
        let candidate = (modified, dir);
        if best.as_ref().is_none_or(|b| candidate >= *b) {
            best = Some(candidate);
        }
    }
    Ok(best.and_then(|(_, dir)| checkpoint_in(&dir)))
}

/// A fresh output folder `runs/infer-<unix seconds>` (with `-2`, `-3`… if taken); not created.
pub fn default_out_dir(runs: &Path) -> PathBuf {
    let secs = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let base = runs.join(format!("infer-{secs}"));
    if !base.exists() {
        return base;
    }
    (2u32..)
        .map(|n| runs.join(format!("infer-{secs}-{n}")))
        .find(|p| !p.exists())
        .unwrap_or(base)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn make_checkpoint(dir: &Path) {
        std::fs::create_dir_all(dir).unwrap();
        std::fs::write(dir.join(STATE_FILE), "{}").unwrap();
    }

    fn touch_later(path: &Path, secs: u64) {
        let t = SystemTime::now() + std::time::Duration::from_secs(secs);
        let f = std::fs::File::options().write(true).open(path).unwrap();
        f.set_modified(t).unwrap();
    }

    #[test]
    fn given_run_or_checkpoint_folder_is_resolved() {
        let root = tempfile::tempdir().unwrap();
        let run = root.path().join("run-a");
        make_checkpoint(&run.join(CHECKPOINT_DIR));
        let none = root.path().join("none");
        let r = resolve_checkpoint(Some(&run), &none).unwrap();
        assert_eq!(r, ResolvedCheckpoint::Given(run.join(CHECKPOINT_DIR)));
        assert_eq!(r.origin(), CheckpointOrigin::Given);
        let r = resolve_checkpoint(Some(&run.join(CHECKPOINT_DIR)), &none).unwrap();
        assert_eq!(r.folder(), Some(run.join(CHECKPOINT_DIR).as_path()));
        // Once the run has a best-validation checkpoint, the run folder means that one; the
        // latest stays reachable by its own folder.
        make_checkpoint(&run.join(BEST_DIR));
        let r = resolve_checkpoint(Some(&run), &none).unwrap();
        assert_eq!(r.folder(), Some(run.join(BEST_DIR).as_path()));
        let r = resolve_checkpoint(Some(&run.join(CHECKPOINT_DIR)), &none).unwrap();
        assert_eq!(r.folder(), Some(run.join(CHECKPOINT_DIR).as_path()));
    }

    #[test]
    fn bad_given_paths_are_named() {
        let root = tempfile::tempdir().unwrap();
        let missing = root.path().join("missing");
        let err = resolve_checkpoint(Some(&missing), root.path()).unwrap_err();
        assert!(err.to_string().contains("missing"), "{err}");
        let empty = root.path().join("empty");
        std::fs::create_dir(&empty).unwrap();
        let err = resolve_checkpoint(Some(&empty), root.path()).unwrap_err();
        assert!(err.to_string().contains("empty") && err.to_string().contains(STATE_FILE));
        let file = root.path().join("file.bin");
        std::fs::write(&file, "x").unwrap();
        assert!(resolve_checkpoint(Some(&file), root.path()).is_err());
    }

    #[test]
    fn newest_run_wins_else_the_shipped_checkpoint() {
        let root = tempfile::tempdir().unwrap();
        let runs = root.path().join("runs");
        // No runs folder, wherever the working folder is: the built-in shipped checkpoint.
        let r = resolve_checkpoint(None, &runs).unwrap();
        assert_eq!((r.folder(), r.origin()), (None, CheckpointOrigin::Shipped));
        assert_eq!(r.to_string(), "checkpoints/small-synth (shipped, built in)");
        // A run without a checkpoint does not count.
        std::fs::create_dir_all(runs.join("empty-run")).unwrap();
        assert_eq!(
            resolve_checkpoint(None, &runs).unwrap(),
            ResolvedCheckpoint::Shipped
        );
        make_checkpoint(&runs.join("b").join(CHECKPOINT_DIR));
        make_checkpoint(&runs.join("a").join(CHECKPOINT_DIR));
        touch_later(&runs.join("a").join(CHECKPOINT_DIR).join(STATE_FILE), 60);
        let r = resolve_checkpoint(None, &runs).unwrap();
        assert_eq!(
            r,
            ResolvedCheckpoint::LatestRun(runs.join("a").join(CHECKPOINT_DIR))
        );
        assert_eq!(r.origin().to_string(), "newest run");
        make_checkpoint(&runs.join("a").join(BEST_DIR));
        let r = resolve_checkpoint(None, &runs).unwrap();
        assert_eq!(r.folder(), Some(runs.join("a").join(BEST_DIR).as_path()));
    }

    #[test]
    fn a_checkpoint_ships_thresholds_per_mode() {
        let root = tempfile::tempdir().unwrap();
        let dir = root.path().join("ck");
        make_checkpoint(&dir);
        let given = ResolvedCheckpoint::Given(dir.clone());
        assert!(given.tracker_config(Mode::E2e).unwrap().is_none());
        let file = dir.join("tracker-e2e.json");
        std::fs::write(&file, r#"{"e2e": {"init_thresh": 0.6}}"#).unwrap();
        let (path, config) = given.tracker_config(Mode::E2e).unwrap().unwrap();
        assert_eq!((path, config.e2e.init_thresh), (file.clone(), 0.6));
        assert!(given.tracker_config(Mode::Auto).unwrap().is_none());
        std::fs::write(&file, r#"{"e2e": {"init": 0.6}}"#).unwrap();
        let err = given.tracker_config(Mode::E2e).unwrap_err().to_string();
        assert!(
            err.contains("tracker-e2e.json") && err.contains("init"),
            "{err}"
        );
        // The built-in copy of the shipped checkpoint carries its E2E thresholds only.
        let shipped = ResolvedCheckpoint::Shipped;
        let (path, config) = shipped.tracker_config(Mode::E2e).unwrap().unwrap();
        assert_eq!(path, Path::new(SHIPPED_CHECKPOINT).join("tracker-e2e.json"));
        assert_eq!(
            (config.e2e.init_thresh, config.e2e.update_thresh),
            (0.7, 0.7)
        );
        assert_eq!(
            (config.lifecycle.confirm_hits, config.duplicate_iou),
            (1, 0.5)
        );
        for mode in [Mode::Tbd, Mode::Ensemble, Mode::Auto] {
            assert!(shipped.tracker_config(mode).unwrap().is_none());
        }
    }

    #[test]
    fn default_out_dir_is_fresh() {
        let root = tempfile::tempdir().unwrap();
        let first = default_out_dir(root.path());
        assert!(first.starts_with(root.path()));
        assert!(
            first
                .file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("infer-")
        );
        std::fs::create_dir_all(&first).unwrap();
        let second = default_out_dir(root.path());
        assert_ne!(first, second);
        assert!(!second.exists());
    }
}
