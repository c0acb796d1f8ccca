//! The tracking pipeline: a [`FrameModel`] (the network, or any scripted stand-in) gives each
//! frame's decoder outputs, the [`TrackletManager`] turns them into tracks, and the tracks of a
//! sequence become MOTChallenge result rows — for one sequence ([`track_sequence`]) or a whole
//! data set written to `<out>/<seq>.txt` ([`track_dataset`]).
//!
//! Nothing here prints: progress and visualisation go through the per-frame observer, so the
//! training crate's validation can use the same code.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use image::RgbImage;
use omnitrack_data::BBox;
use omnitrack_data::dataset::Format;
use omnitrack_data::format::mot::ResultRow;
use omnitrack_data::rng::Rng;
use omnitrack_data::sequence::{Annotation, Frame, Sequence};

use crate::branch_controller::Mode;
use crate::error::{InferError, Result};
use crate::frame_outputs::{Detection, FrameOutputs};
use crate::tracklet::Tracklet;
use crate::tracklet_manager::{FrameResult, LiveTracklet, ManagerConfig, TrackletManager};
use crate::writer;

/// What drives the Tracklet Management frame by frame: the network's adapter implements it.
pub trait FrameModel {
    /// Prepares for a new sequence of `width × height` images (clears any temporal state).
    fn begin_sequence(&mut self, width: u32, height: u32) -> Result<()>;

    /// The decoder outputs of the next frame: boxes in `image`'s pixel coordinates,
    /// `track_outputs` one per entry of `live`, in order, and `candidates` for new objects.
    fn step(&mut self, image: &RgbImage, live: &[LiveTracklet<'_>]) -> Result<FrameOutputs>;

    /// Moves past the next frame without seeing it (its image could not be read), so that
    /// whatever the model keeps per frame stays in step with the sequence.
    fn skip_frame(&mut self);

    /// Length of every output embedding.
    fn embedding_dim(&self) -> usize;
}

/// What the observer sees after each frame.
#[derive(Debug, Clone, Copy)]
pub struct FrameEvent<'a> {
    /// The sequence being tracked.
    pub sequence: &'a Sequence,
    /// Position of the frame within the sequence (0-based).
    pub index: usize,
    /// The frame.
    pub frame: &'a Frame,
    /// Its pixels, or why they could not be read (with
    /// [`TrackOptions::skip_bad_frames`]: the frame was tracked as one nothing was observed in).
    pub image: std::result::Result<&'a RgbImage, &'a InferError>,
    /// What the Tracklet Management produced for it.
    pub result: &'a FrameResult,
    /// The tracklets alive after the frame (their histories give the trajectories).
    pub tracklets: &'a [Tracklet],
}

/// Called after every frame; an error stops the run.
pub type Observer<'o> = dyn FnMut(&FrameEvent<'_>) -> Result<()> + 'o;

/// How sequences are tracked.
#[derive(Debug, Clone, Copy)]
pub struct TrackOptions {
    /// The Tracklet Management's thresholds (the embedding length is taken from the model).
    pub config: ManagerConfig,
    /// The tracking mode.
    pub mode: Mode,
    /// A frame whose image cannot be read, or has another size than its sequence, is tracked as
    /// a frame in which nothing was observed ([`TrackletManager::step_unobserved`]) instead of
    /// stopping the run.
    pub skip_bad_frames: bool,
}

impl TrackOptions {
    /// The default thresholds in `mode`, stopping at a bad frame.
    pub fn new(mode: Mode) -> Self {
        Self {
            config: ManagerConfig::default(),
            mode,
            skip_bad_frames: false,
        }
    }

    /// The thresholds `model` is tracked with: [`config`](Self::config) with the embedding
    /// length the model gives.
    pub fn config_for(&self, model: &dyn FrameModel) -> ManagerConfig {
        ManagerConfig {
            embedding_dim: model.embedding_dim(),
            ..self.config
        }
    }
}

/// What [`track_dataset`] wrote for one sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackedSequence {
    /// Sequence name.
    pub name: String,
    /// Frames processed.
    pub frames: usize,
    /// Result rows written.
    pub rows: usize,
    /// Frames whose image could not be read (tracked as unobserved).
    pub unreadable_frames: usize,
    /// The result file.
    pub path: PathBuf,
}

/// A tracked sequence: its result rows and how many of its frames could not be read.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceTracks {
    /// The result rows, with the sequence's frame numbers and boxes wrapped into `[0, W)`.
    pub rows: Vec<ResultRow>,
    /// Frames tracked as unobserved because their image could not be read.
    pub unreadable_frames: usize,
}

/// Tracks one sequence from a fresh Tracklet Management (identities restart at 1).
pub fn track_sequence(
    model: &mut dyn FrameModel,
    sequence: &Sequence,
    options: &TrackOptions,
    observer: &mut Observer<'_>,
) -> Result<SequenceTracks> {
    let config = options.config_for(model);
    let mut manager = TrackletManager::new(config, options.mode, f64::from(sequence.width))?;
    model.begin_sequence(sequence.width, sequence.height)?;
    let mut tracks = SequenceTracks {
        rows: Vec::new(),
        unreadable_frames: 0,
    };
    for (index, frame) in sequence.frames.iter().enumerate() {
        let image = match load_frame(sequence, frame) {
            Err(e) if !options.skip_bad_frames => return Err(e),
            image => image,
        };
        let result = match &image {
            Ok(image) => manager.step(model.step(image, &manager.live_tracklets())?)?,
            Err(_) => {
                model.skip_frame();
                tracks.unreadable_frames += 1;
                manager.step_unobserved()
            }
        };
        tracks.rows.extend(result.tracks.iter().map(|t| ResultRow {
            frame: frame.number,
            id: i64::try_from(t.id).unwrap_or(i64::MAX),
            bbox: t.bbox,
            conf: t.score,
        }));
        observer(&FrameEvent {
            sequence,
            index,
            frame,
            image: image.as_ref(),
            result: &result,
            tracklets: manager.tracklets(),
        })?;
    }
    Ok(tracks)
}

/// Tracks every sequence in turn and writes `<out_dir>/<seq>.txt` in `format` as each one
/// finishes (atomically: an interrupted run leaves only complete files).
pub fn track_dataset(
    model: &mut dyn FrameModel,
    sequences: &[Sequence],
    options: &TrackOptions,
    out_dir: &Path,
    format: Format,
    observer: &mut Observer<'_>,
) -> Result<Vec<TrackedSequence>> {
    sequences
        .iter()
        .map(|sequence| {
            let tracks = track_sequence(model, sequence, options, observer)?;
            let path = writer::write_sequence(out_dir, &sequence.name, &tracks.rows, format)?;
            Ok(TrackedSequence {
                name: sequence.name.clone(),
                frames: sequence.len(),
                rows: tracks.rows.len(),
                unreadable_frames: tracks.unreadable_frames,
                path,
            })
        })
        .collect()
}

/// A [`FrameModel`] that answers with the ground truth of the sequences it was given, in
/// order (each [`begin_sequence`](FrameModel::begin_sequence) moves to the next one): the
/// Tracklet Management's result with perfect detections, an upper bound for the network.
///
/// Candidates are every annotated box, shifted by up to `jitter` times its size. Each live
/// tracklet follows one annotated identity, as a FlexiTrack instance carries its identity:
/// the one its anchor overlapped most when it was first seen; its output is that identity's
/// box, or its anchor with a low score while the identity is absent (or when it found none).
/// Scores are 0.9; embeddings are two zeros.
#[derive(Debug, Clone)]
pub struct GroundTruthModel {
    truth: Vec<Vec<Vec<Annotation>>>,
    jitter: f64,
    sequence: Option<usize>,
    frame: usize,
    width: f64,
    rng: Rng,
    follows: HashMap<u64, u64>,
}

/// Overlap with the anchor below which a live tracklet counts as unobserved.
const FOLLOW_IOU: f64 = 0.3;
/// Score of the output of an unobserved tracklet.
const MISS_SCORE: f64 = 0.05;

impl GroundTruthModel {
    /// A model answering for `sequences`, in order, with boxes jittered by `jitter` (a
    /// fraction of the box size).
    pub fn new(sequences: &[Sequence], jitter: f64) -> Self {
        let truth = sequences
            .iter()
            .map(|s| s.frames.iter().map(|f| f.annotations.clone()).collect())
            .collect();
        Self {
            truth,
            jitter,
            sequence: None,
            frame: 0,
            width: 1.0,
            rng: Rng::new(0),
            follows: HashMap::new(),
        }
    }

    fn output(&mut self, b: BBox) -> Detection {
        let (dx, dy) = (
            self.jitter * b.w * self.rng.uniform(-1.0, 1.0),
            self.jitter * b.h * self.rng.uniform(-1.0, 1.0),
        );
        Detection::new(BBox::new(b.x + dx, b.y + dy, b.w, b.h), 0.9, vec![0.0; 2])
    }

    /// The output of `live`: the annotation of the identity it follows, which is the one its
    /// anchor overlapped most when it was first seen.
    fn follow(&mut self, live: &LiveTracklet<'_>, truth: &[Annotation]) -> Detection {
        let width = self.width;
        let target = match self.follows.get(&live.id) {
            Some(id) => truth.iter().find(|a| a.id == *id),
            None => truth
                .iter()
                .map(|a| (a.bbox.wrap_iou(&live.anchor, width), a))
                .filter(|(iou, _)| *iou > FOLLOW_IOU)
                .max_by(|a, b| a.0.total_cmp(&b.0))
                .map(|(_, a)| a),
        };
        match target {
            Some(a) => {
                self.follows.insert(live.id, a.id);
                self.output(a.bbox)
            }
            None => Detection::new(live.anchor, MISS_SCORE, vec![0.0; 2]),
        }
    }
}

impl FrameModel for GroundTruthModel {
    fn begin_sequence(&mut self, width: u32, _height: u32) -> Result<()> {
        let next = self.sequence.map_or(0, |s| s + 1);
        if next >= self.truth.len() {
            return Err(InferError::Model(
                "ground truth: more sequences than it was given".into(),
            ));
        }
        self.sequence = Some(next);
        self.frame = 0;
        self.width = f64::from(width);
        // Every sequence starts from the same seed, so a run repeats exactly.
        self.rng = Rng::new(0);
        self.follows.clear();
        Ok(())
    }

    fn step(&mut self, _image: &RgbImage, live: &[LiveTracklet<'_>]) -> Result<FrameOutputs> {
        let frames = self.sequence.and_then(|s| self.truth.get(s));
        let Some(truth) = frames.and_then(|f| f.get(self.frame)).cloned() else {
            return Err(InferError::Model(
                "ground truth: more frames than the sequence has".into(),
            ));
        };
        self.frame += 1;
        let track_outputs = live.iter().map(|l| self.follow(l, &truth)).collect();
        let candidates = truth.iter().map(|a| self.output(a.bbox)).collect();
        Ok(FrameOutputs::new(track_outputs, candidates))
    }

    fn skip_frame(&mut self) {
        self.frame += 1;
    }

    fn embedding_dim(&self) -> usize {
        2
    }
}

/// The frame's pixels ([`Sequence::load_frame`]: they must have the sequence's size). Every
/// error is an [`InferError::Frame`].
fn load_frame(sequence: &Sequence, frame: &Frame) -> Result<RgbImage> {
    sequence.load_frame(frame).map_err(|e| InferError::Frame {
        sequence: sequence.name.clone(),
        frame: frame.number,
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use omnitrack_data::sequence::ImageSource;
    use omnitrack_data::synth::{self, SynthConfig, SynthSequence, SynthSplit};
    use omnitrack_eval::{Format as EvalFormat, Options, evaluate_dirs};
    use std::sync::Arc;

    /// The classic world: these tests pin the pipeline's behaviour on a scene whose people
    /// walk alone, not the tracker's on pairs walking side by side.
    fn config() -> SynthConfig {
        SynthConfig {
            width: 256,
            height: 64,
            frames: 40,
            style: synth::StyleChoice::Classic,
            ..SynthConfig::default()
        }
    }

    fn synthetic() -> Vec<Sequence> {
        synth::synth_split(&config(), synth::DEFAULT_SEED, SynthSplit::Test, 1).unwrap()
    }

    fn no_observer() -> impl FnMut(&FrameEvent<'_>) -> Result<()> {
        |_| Ok(())
    }

    #[test]
    fn oracle_tracks_keep_their_identities() {
        let sequence = &synthetic()[0];
        let mut model = GroundTruthModel::new(std::slice::from_ref(sequence), 0.03);
        let tracks = track_sequence(
            &mut model,
            sequence,
            &TrackOptions::new(Mode::Auto),
            &mut no_observer(),
        )
        .unwrap();
        let rows = tracks.rows;
        assert!(!rows.is_empty() && tracks.unreadable_frames == 0);
        // Each ground-truth identity is matched (IoU > 0.5) to one output identity nearly always.
        let mut votes: HashMap<u64, HashMap<i64, usize>> = HashMap::new();
        for frame in &sequence.frames {
            for a in &frame.annotations {
                let hit = rows
                    .iter()
                    .filter(|r| r.frame == frame.number)
                    .find(|r| r.bbox.wrap_iou(&a.bbox, 256.0) > 0.5);
                if let Some(r) = hit {
                    *votes.entry(a.id).or_default().entry(r.id).or_default() += 1;
                }
            }
        }
        assert!(!votes.is_empty());
        for (gt, ids) in &votes {
            let total: usize = ids.values().sum();
            let main = ids.values().max().copied().unwrap_or(0);
            assert!(main * 10 >= total * 9, "gt {gt} split over {ids:?}");
        }
        // Boxes come back wrapped and frame numbers are the sequence's.
        assert!(rows.iter().all(|r| (0.0..256.0).contains(&r.bbox.x)));
        assert!(rows.iter().all(|r| (1..=40).contains(&r.frame)));
    }

    #[test]
    fn dataset_files_evaluate_well_in_every_mode() {
        let dir = tempfile::tempdir().unwrap();
        let gt_root = dir.path().join("gt");
        let seq =
            SynthSequence::for_split(&config(), synth::DEFAULT_SEED, SynthSplit::Test, 0).unwrap();
        seq.write_mot(&gt_root.join(seq.name()), &|_| {}).unwrap();
        let sequences = synthetic();
        for mode in [Mode::E2e, Mode::Tbd, Mode::Ensemble, Mode::Auto] {
            let out = dir.path().join(mode.to_string());
            let mut model = GroundTruthModel::new(&sequences, 0.03);
            let mut frames = 0;
            let mut count = |_: &FrameEvent<'_>| -> Result<()> {
                frames += 1;
                Ok(())
            };
            let written = track_dataset(
                &mut model,
                &sequences,
                &TrackOptions::new(mode),
                &out,
                Format::Mot,
                &mut count,
            )
            .unwrap();
            assert_eq!(frames, 40);
            assert_eq!(written.len(), 1);
            assert!(written[0].path.is_file());
            let opts = Options {
                format: EvalFormat::Mot,
                preproc: None,
                seqs: vec![],
                threads: 1,
            };
            let eval = evaluate_dirs(&gt_root, &out, &opts).unwrap();
            let hota = eval.combined.summary().hota;
            assert!(hota > 0.7, "{mode}: HOTA {hota}");
        }
    }

    #[test]
    fn a_second_sequence_restarts_identities() {
        let sequence = &synthetic()[0];
        let mut model = GroundTruthModel::new(&[sequence.clone(), sequence.clone()], 0.03);
        let opts = TrackOptions::new(Mode::E2e);
        let first = track_sequence(&mut model, sequence, &opts, &mut no_observer());
        let second = track_sequence(&mut model, sequence, &opts, &mut no_observer());
        assert_eq!(first.unwrap(), second.unwrap());
        // The model was given two sequences: a third is an error, not a panic.
        let third = track_sequence(&mut model, sequence, &opts, &mut no_observer());
        assert!(matches!(third, Err(InferError::Model(_))));
    }

    #[test]
    fn observer_errors_and_bad_images_stop_the_run() {
        let mut sequence = synthetic().remove(0);
        let mut model = GroundTruthModel::new(&[sequence.clone(), sequence.clone()], 0.03);
        let opts = TrackOptions::new(Mode::Tbd);
        let mut fail = |e: &FrameEvent<'_>| -> Result<()> {
            if e.index == 3 {
                Err(InferError::Data("stop".into()))
            } else {
                Ok(())
            }
        };
        let err = track_sequence(&mut model, &sequence, &opts, &mut fail);
        assert_eq!(err.unwrap_err(), InferError::Data("stop".into()));
        sequence.frames[2].image = ImageSource::Memory(Arc::new(RgbImage::new(10, 10)));
        let err = track_sequence(&mut model, &sequence, &opts, &mut no_observer());
        let msg = err.unwrap_err().to_string();
        assert!(msg.contains("frame 3") && msg.contains("10x10"), "{msg}");
    }

    /// The output identity matched (IoU > 0.5) to ground-truth identity `gt` in frame `number`.
    fn matched_id(rows: &[ResultRow], sequence: &Sequence, number: u32, gt: u64) -> Option<i64> {
        let frame = sequence.frames.iter().find(|f| f.number == number)?;
        let truth = frame.annotations.iter().find(|a| a.id == gt)?;
        let width = f64::from(sequence.width);
        rows.iter()
            .filter(|r| r.frame == number)
            .find(|r| r.bbox.wrap_iou(&truth.bbox, width) > 0.5)
            .map(|r| r.id)
    }

    #[test]
    fn bad_frames_are_tracked_unobserved_when_asked() {
        let mut sequence = synthetic().remove(0);
        let missing = PathBuf::from("/nonexistent/000006.png");
        sequence.frames[5].image = ImageSource::Path(missing);
        sequence.frames[6].image = ImageSource::Memory(Arc::new(RgbImage::new(10, 10)));
        let mut model = GroundTruthModel::new(&[sequence.clone(), sequence.clone()], 0.03);
        let mut opts = TrackOptions::new(Mode::Auto);
        let err = track_sequence(&mut model, &sequence, &opts, &mut no_observer()).unwrap_err();
        assert!(matches!(err, InferError::Frame { frame: 6, .. }), "{err}");
        assert!(err.to_string().contains("000006.png"), "{err}");

        opts.skip_bad_frames = true;
        let mut unobserved = Vec::new();
        let mut observe = |e: &FrameEvent<'_>| -> Result<()> {
            if e.image.is_err() {
                unobserved.push((e.frame.number, e.result.branch, e.result.tracks.len()));
            }
            Ok(())
        };
        let tracks = track_sequence(&mut model, &sequence, &opts, &mut observe).unwrap();
        assert_eq!(tracks.unreadable_frames, 2);
        assert_eq!(unobserved, [(6, None, 0), (7, None, 0)]);
        assert!(tracks.rows.iter().all(|r| r.frame != 6 && r.frame != 7));
        // The model stayed in step: it has answered for every frame of the sequence.
        assert!(model.step(&RgbImage::new(1, 1), &[]).is_err());
        // The model stayed in step (its boxes still fit) and the targets seen on both sides of
        // the gap kept their identities.
        let gts: Vec<u64> = sequence.frames[4]
            .annotations
            .iter()
            .map(|a| a.id)
            .collect();
        let across = gts
            .iter()
            .filter_map(|&gt| {
                let before = matched_id(&tracks.rows, &sequence, 5, gt)?;
                Some((before, matched_id(&tracks.rows, &sequence, 9, gt)?))
            })
            .collect::<Vec<_>>();
        assert!(!across.is_empty());
        assert!(across.iter().all(|(a, b)| a == b), "{across:?}");
    }
}
