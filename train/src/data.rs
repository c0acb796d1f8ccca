//! The training and validation sequences of a run.

use std::fmt;
use std::path::{Path, PathBuf};

use omnitrack_data::clip::{ClipConfig, ClipFrame, prepare_frame};
use omnitrack_data::dataset::split::{
    JRDB_VALIDATION, read_dataset, sequence_names, split_by_names,
};
use omnitrack_data::dataset::{Format, ReadOptions, Warnings};
use omnitrack_data::sequence::Sequence;
use omnitrack_data::synth::{SynthConfig, SynthSequence, SynthSplit};

use crate::config::{DataSource, SyntheticData};
use crate::{Result, TrainError};

/// Sequences a run tracks and scores, read from disk as `infer` reads them.
#[derive(Debug, Clone)]
pub struct ScoredSet {
    /// The sequences.
    pub sequences: Vec<Sequence>,
    /// Root of their ground truth for `eval`.
    pub root: PathBuf,
    /// Layout of `root`.
    pub format: Format,
}

/// The sequences a run trains and validates on.
#[derive(Debug, Clone)]
pub struct RunData {
    /// Training sequences.
    pub train: Vec<Sequence>,
    /// Validation sequences: the best network is chosen on them.
    pub val: ScoredSet,
    /// Synthetic data: sequences of the held-out families, scored beside validation.
    pub heldout: Option<ScoredSet>,
    /// One training sequence (the shortest), scored beside validation so that memorising
    /// shows: a network that scores far better here than on validation learned its data's look.
    pub train_probe: Option<ScoredSet>,
    /// Frames and ground-truth lines left out reading the data set (`skip_bad_frames`).
    pub skipped: Warnings,
}

impl RunData {
    /// Loads (or, for synthetic data, generates) the sequences; synthetic validation sequences
    /// are written to `<run>/val-data/` once so they can be scored like any data set. Training
    /// sequences that hold no ground-truth box are an error naming the data set: a network
    /// trained on them would learn to find nothing. With `skip_bad_frames` a missing image or a
    /// bad ground-truth line on disk is left out and counted in [`RunData::skipped`].
    /// With `probe`, one training sequence is also read back for scoring
    /// ([`RunData::train_probe`]).
    pub fn prepare(
        source: &DataSource,
        skip_bad_frames: bool,
        probe: bool,
        run_dir: &Path,
    ) -> Result<Self> {
        let options = ReadOptions {
            skip_bad_frames,
            ..ReadOptions::default()
        };
        let mut data = match source {
            DataSource::Synthetic(synth) => synthetic(synth, run_dir, &options),
            DataSource::Dir { path, format, val } => on_disk(path, format, val, &options),
        }?;
        if probe {
            data.train_probe = data.probe(source, run_dir, &options)?;
        }
        let place = match source {
            DataSource::Synthetic(_) => "synthetic data".to_string(),
            DataSource::Dir { path, .. } => path.display().to_string(),
        };
        let train = data.train_size();
        if train.sequences == 0 {
            return Err(TrainError::InvalidInput(format!(
                "{place}: no training sequence to learn from"
            )));
        }
        if train.boxes == 0 {
            return Err(TrainError::InvalidInput(format!(
                "{place}: the training sequences ({train}) hold no ground-truth box to learn from"
            )));
        }
        Ok(data)
    }

    /// How much the run trains on.
    pub fn train_size(&self) -> SplitSize {
        SplitSize::of(&self.train)
    }

    /// How much the run validates on.
    pub fn val_size(&self) -> SplitSize {
        SplitSize::of(&self.val.sequences)
    }

    /// How much of the held-out families the run scores, when it does.
    pub fn heldout_size(&self) -> Option<SplitSize> {
        self.heldout.as_ref().map(|h| SplitSize::of(&h.sequences))
    }

    /// The shortest training sequence as a scored set: for synthetic data written beside the
    /// validation sequences, for data on disk read from the data set's own root. `None` when
    /// nothing is validated.
    fn probe(
        &self,
        source: &DataSource,
        run_dir: &Path,
        options: &ReadOptions,
    ) -> Result<Option<ScoredSet>> {
        let Some((index, shortest)) = self.train.iter().enumerate().min_by_key(|(_, s)| s.len())
        else {
            return Ok(None);
        };
        if self.val.sequences.is_empty() {
            return Ok(None);
        }
        let name = shortest.name.clone();
        let root = match source {
            DataSource::Synthetic(synth) => {
                let config = synth_config(synth);
                // Training sequence i is sequence i of the training split.
                let s =
                    SynthSequence::for_split(&config, synth.seed, SynthSplit::Train, index as u32)?;
                let root = run_dir.join("probe-data");
                write_once(&s, &root)?;
                root
            }
            DataSource::Dir { path, .. } => path.clone(),
        };
        let format = self.val.format;
        let (sequences, _) = read(&root, format, &[name], options)?;
        Ok(Some(ScoredSet {
            sequences,
            root,
            format,
        }))
    }

    /// What a user should know before the run: validation sequences without a single box
    /// score 0 at every validation, so they cannot pick the best network.
    pub fn warning(&self) -> Option<String> {
        let val = self.val_size();
        (val.sequences > 0 && val.boxes == 0).then(|| {
            format!(
                "the validation sequences ({val}) hold no ground-truth box: every validation \
                 scores 0, and best/ is the latest validated network"
            )
        })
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

/// Sequences, frames and ground-truth boxes of one side of a run's data.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SplitSize {
    /// Number of sequences.
    pub sequences: usize,
    /// Frames over all of them.
    pub frames: usize,
    /// Ground-truth boxes over all of them.
    pub boxes: usize,
}

impl SplitSize {
    fn of(sequences: &[Sequence]) -> Self {
        Self {
            sequences: sequences.len(),
            frames: sequences.iter().map(Sequence::len).sum(),
            boxes: sequences.iter().map(Sequence::annotation_count).sum(),
        }
    }
}

impl fmt::Display for SplitSize {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} sequence(s), {} frames, {} boxes",
            self.sequences, self.frames, self.boxes
        )
    }
}

fn synth_config(synth: &SyntheticData) -> SynthConfig {
    SynthConfig {
        frames: synth.frames,
        style: synth.style,
        classic_share: synth.classic_share,
        ..SynthConfig::default()
    }
}

/// Writes `s` under `root` unless an earlier invocation of the run already did.
fn write_once(s: &SynthSequence, root: &Path) -> Result<()> {
    let dir = root.join(s.name());
    if !dir.join("seqinfo.ini").is_file() {
        s.write_mot(&dir, &|_| {})?;
    }
    Ok(())
}

/// Synthetic sequences `indices` of `split`, written under `root` and read back.
fn written(
    config: &SynthConfig,
    seed: u64,
    split: SynthSplit,
    indices: std::ops::Range<u32>,
    root: PathBuf,
    options: &ReadOptions,
) -> Result<(ScoredSet, Warnings)> {
    let mut names = Vec::new();
    for i in indices {
        let s = SynthSequence::for_split(config, seed, split, i)?;
        write_once(&s, &root)?;
        names.push(s.name().to_string());
    }
    let (sequences, skipped) = read(&root, Format::Mot, &names, options)?;
    let set = ScoredSet {
        sequences,
        root,
        format: Format::Mot,
    };
    Ok((set, skipped))
}

/// Training sequences in memory; validation and held-out sequences written to
/// `<run>/val-data/` and `<run>/heldout-data/` once, so they can be scored like any data set.
fn synthetic(synth: &SyntheticData, run_dir: &Path, options: &ReadOptions) -> Result<RunData> {
    let SyntheticData {
        train,
        val,
        seed,
        heldout,
        ..
    } = *synth;
    let config = synth_config(synth);
    let train_seqs = (0..train)
        .map(|i| {
            Ok(SynthSequence::for_split(&config, seed, SynthSplit::Train, i)?.into_sequence()?)
        })
        .collect::<Result<Vec<_>>>()?;
    // Validation continues the training split's seeds, so it shares its families.
    let val_root = run_dir.join("val-data");
    let (val, mut skipped) = written(
        &config,
        seed,
        SynthSplit::Train,
        train..train + val,
        val_root,
        options,
    )?;
    let heldout = if heldout > 0 {
        let root = run_dir.join("heldout-data");
        let (set, more) = written(
            &config,
            seed,
            SynthSplit::Heldout,
            0..heldout,
            root,
            options,
        )?;
        skipped.merge(more);
        Some(set)
    } else {
        None
    };
    Ok(RunData {
        train: train_seqs,
        val,
        heldout,
        train_probe: None,
        skipped,
    })
}

fn on_disk(root: &Path, format: &str, val: &[String], options: &ReadOptions) -> Result<RunData> {
    let format: Format = format.parse().map_err(TrainError::InvalidInput)?;
    let names = sequence_names(root, format, options)?;
    let val = if val.is_empty() {
        default_validation(format, &names)
    } else {
        val.to_vec()
    };
    let split = split_by_names(root, &names, &val)?;
    let (train, mut skipped) = read(root, format, &split.train, options)?;
    let (val, val_skipped) = read(root, format, &split.val, options)?;
    skipped.merge(val_skipped);
    Ok(RunData {
        train,
        val: ScoredSet {
            sequences: val,
            root: root.to_path_buf(),
            format,
        },
        heldout: None,
        train_probe: None,
        skipped,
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

/// The sequences `names` and what was left out reading them.
fn read(
    root: &Path,
    format: Format,
    names: &[String],
    options: &ReadOptions,
) -> Result<(Vec<Sequence>, Warnings)> {
    let mut skipped = Warnings::default();
    let sequences = read_dataset(root, format, Some(names), options)?
        .into_iter()
        .map(|l| {
            skipped.merge(l.warnings);
            l.sequence
        })
        .collect();
    Ok((sequences, skipped))
}

#[cfg(test)]
mod tests {
    use super::*;
    use omnitrack_data::synth::StyleChoice;

    /// Two synthetic training-split sequences of 4 frames under `root`; returns their names.
    fn two_sequences(root: &Path) -> Vec<String> {
        let config = SynthConfig {
            frames: 4,
            ..SynthConfig::default()
        };
        (0..2)
            .map(|i| {
                let s = SynthSequence::for_split(&config, 7, SynthSplit::Train, i).unwrap();
                s.write_mot(&root.join(s.name()), &|_| {}).unwrap();
                s.name().to_string()
            })
            .collect()
    }

    fn source(root: &Path, val: &str) -> DataSource {
        DataSource::Dir {
            path: root.to_path_buf(),
            format: "mot".into(),
            val: vec![val.to_string()],
        }
    }

    fn gt_lines(root: &Path, name: &str) -> usize {
        let gt = std::fs::read_to_string(root.join(name).join("gt/gt.txt")).unwrap();
        gt.lines().filter(|l| !l.trim().is_empty()).count()
    }

    #[test]
    fn sizes_count_the_sequences_frames_and_boxes_of_each_side() {
        let dir = tempfile::tempdir().unwrap();
        let names = two_sequences(dir.path());
        let data =
            RunData::prepare(&source(dir.path(), &names[1]), false, false, dir.path()).unwrap();
        let (train, val) = (data.train_size(), data.val_size());
        assert_eq!((train.sequences, train.frames), (1, 4));
        assert_eq!(train.boxes, gt_lines(dir.path(), &names[0]));
        assert_eq!(val.boxes, gt_lines(dir.path(), &names[1]));
        assert!(train.boxes > 0 && val.boxes > 0);
        assert_eq!(
            train.to_string(),
            format!("1 sequence(s), 4 frames, {} boxes", train.boxes)
        );
        assert_eq!(data.warning(), None);
    }

    #[test]
    fn a_missing_image_stops_the_run_unless_bad_frames_are_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let names = two_sequences(dir.path());
        std::fs::remove_file(dir.path().join(&names[0]).join("img1/000002.jpg")).unwrap();
        let err = RunData::prepare(&source(dir.path(), &names[1]), false, false, dir.path())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("000002.jpg") && err.contains("missing image"),
            "{err}"
        );
        let data =
            RunData::prepare(&source(dir.path(), &names[1]), true, false, dir.path()).unwrap();
        assert_eq!((data.train_size().frames, data.skipped.skipped), (3, 1));
    }

    #[test]
    fn training_sequences_without_a_box_are_refused_naming_the_data_set() {
        let dir = tempfile::tempdir().unwrap();
        let names = two_sequences(dir.path());
        std::fs::write(dir.path().join(&names[0]).join("gt/gt.txt"), "").unwrap();
        let err =
            RunData::prepare(&source(dir.path(), &names[1]), false, false, dir.path()).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains(&dir.path().display().to_string())
                && msg.contains("1 sequence(s), 4 frames, 0 boxes")
                && msg.contains("no ground-truth box"),
            "{msg}"
        );
        // Validating on the empty sequence instead, the run can train, with a warning.
        let data =
            RunData::prepare(&source(dir.path(), &names[0]), false, false, dir.path()).unwrap();
        let warning = data.warning().unwrap();
        assert!(warning.contains("validation sequences (1 sequence(s), 4 frames, 0 boxes)"));
    }

    #[test]
    fn synthetic_runs_score_the_held_out_families_and_a_training_sequence() {
        let dir = tempfile::tempdir().unwrap();
        let synth = SyntheticData {
            train: 2,
            val: 1,
            frames: 3,
            seed: 7,
            heldout: 1,
            style: StyleChoice::Random,
            classic_share: 0.0,
        };
        let source = DataSource::Synthetic(synth);
        let data = RunData::prepare(&source, false, true, dir.path()).unwrap();
        let names = |set: &ScoredSet| -> Vec<String> {
            set.sequences.iter().map(|s| s.name.clone()).collect()
        };
        assert_eq!(names(&data.val), ["synth-train-0002"]);
        let heldout = data.heldout.as_ref().unwrap();
        assert_eq!(names(heldout), ["synth-heldout-0000"]);
        assert!(heldout.root.join("synth-heldout-0000/gt/gt.txt").is_file());
        assert_eq!(data.heldout_size().unwrap().frames, 3);
        let probe = data.train_probe.as_ref().unwrap();
        assert_eq!(names(probe), ["synth-train-0000"]);
        // The probe on disk is the training sequence the run learns from, box for box.
        assert_eq!(
            probe.sequences[0].frames[2].annotations,
            data.train[0].frames[2].annotations
        );
        // Without validation there is nothing to score it beside.
        let quiet = DataSource::Synthetic(SyntheticData {
            val: 0,
            heldout: 0,
            ..synth
        });
        let data = RunData::prepare(&quiet, false, true, dir.path()).unwrap();
        assert!(data.train_probe.is_none() && data.heldout.is_none());
    }
}
