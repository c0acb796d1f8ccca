//! The training and validation sequences of a run.

use std::path::{Path, PathBuf};

use omnitrack_data::clip::{ClipConfig, ClipFrame, prepare_frame};
use omnitrack_data::dataset::split::{
    JRDB_VALIDATION, read_dataset, sequence_names, split_by_names,
};
use omnitrack_data::dataset::{Format, ReadOptions};
use omnitrack_data::sequence::Sequence;
use omnitrack_data::synth::{SynthConfig, SynthSequence, SynthSplit};

use crate::config::DataSource;
use crate::{Result, TrainError};

/// The sequences a run trains and validates on.
#[derive(Debug, Clone)]
pub struct RunData {
    /// Training sequences.
    pub train: Vec<Sequence>,
    /// Validation sequences (read from disk, as `infer` reads them).
    pub val: Vec<Sequence>,
    /// Root of the validation ground truth for `eval`.
    pub val_root: PathBuf,
    /// Layout of `val_root`.
    pub format: Format,
}

impl RunData {
    /// Loads (or, for synthetic data, generates) the sequences; synthetic validation sequences
    /// are written to `<run>/val-data/` once so they can be scored like any data set.
    pub fn prepare(source: &DataSource, run_dir: &Path) -> Result<Self> {
        match source {
            DataSource::Synthetic {
                train,
                val,
                frames,
                seed,
            } => synthetic(*train, *val, *frames, *seed, run_dir),
            DataSource::Dir { path, format, val } => on_disk(path, format, val),
        }
    }

    /// `n` training frames spread evenly over all training sequences (or every frame when there
    /// are fewer), each loaded and prepared as inference prepares it: extended, resized and
    /// normalised, without augmentation. For re-estimating the BatchNorm statistics.
    pub fn calibration_frames<'a>(
        &'a self,
        n: usize,
        config: &'a ClipConfig,
    ) -> impl Iterator<Item = Result<ClipFrame>> + 'a {
        let frames: Vec<_> = self.train.iter().flat_map(|s| &s.frames).collect();
        let n = n.min(frames.len());
        (0..n).map(move |i| {
            let frame = frames[i * frames.len() / n];
            Ok(prepare_frame(&frame.image.load()?, &[], config)?)
        })
    }
}

fn synthetic(train: u32, val: u32, frames: usize, seed: u64, run_dir: &Path) -> Result<RunData> {
    let config = SynthConfig {
        frames,
        ..SynthConfig::default()
    };
    let sequence = |i: u32| SynthSequence::for_split(&config, seed, SynthSplit::Train, i);
    let train_seqs = (0..train)
        .map(|i| Ok(sequence(i)?.into_sequence()?))
        .collect::<Result<Vec<_>>>()?;
    let val_root = run_dir.join("val-data");
    let mut names = Vec::new();
    for i in train..train + val {
        let s = sequence(i)?;
        let dir = val_root.join(s.name());
        if !dir.join("seqinfo.ini").is_file() {
            s.write_mot(&dir, &|_| {})?;
        }
        names.push(s.name().to_string());
    }
    let val_seqs = read(&val_root, Format::Mot, &names)?;
    Ok(RunData {
        train: train_seqs,
        val: val_seqs,
        val_root,
        format: Format::Mot,
    })
}

fn on_disk(root: &Path, format: &str, val: &[String]) -> Result<RunData> {
    let format: Format = format.parse().map_err(TrainError::InvalidInput)?;
    let names = sequence_names(root, format, &ReadOptions::default())?;
    let val = if val.is_empty() {
        default_validation(format, &names)
    } else {
        val.to_vec()
    };
    let split = split_by_names(root, &names, &val)?;
    Ok(RunData {
        train: read(root, format, &split.train)?,
        val: read(root, format, &split.val)?,
        val_root: root.to_path_buf(),
        format,
    })
}

/// JRDB's official validation sequences when present, else the last sequence.
fn default_validation(format: Format, names: &[String]) -> Vec<String> {
    let jrdb: Vec<String> = JRDB_VALIDATION
        .iter()
        .map(|s| s.to_string())
        .filter(|s| names.contains(s))
        .collect();
    if format == Format::Jrdb && !jrdb.is_empty() && jrdb.len() < names.len() {
        return jrdb;
    }
    names
        .last()
        .filter(|_| names.len() > 1)
        .cloned()
        .into_iter()
        .collect()
}

fn read(root: &Path, format: Format, names: &[String]) -> Result<Vec<Sequence>> {
    let loaded = read_dataset(root, format, Some(names), &ReadOptions::default())?;
    Ok(loaded.into_iter().map(|l| l.sequence).collect())
}
