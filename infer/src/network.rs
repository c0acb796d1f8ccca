//! The OmniTrack++ network as a [`FrameModel`]: each frame is prepared as in training (360°
//! extension, resize, normalisation), the live tracklets become FlexiTrack instances through the
//! ExpertTrack Memory, and the decoder's last layer gives the track outputs D^F and the
//! new-object candidates D^L in source-image pixels.

use std::borrow::Cow;
use std::fs;
use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::prelude::*;
use burn::tensor::activation::sigmoid;
use image::RgbImage;
use omnitrack_data::BBox;
use omnitrack_data::clip::{AugmentConfig, ClipConfig, prepare_frame};
use omnitrack_model::TrackQueries;
use omnitrack_model::decode_fitting_record;
use omnitrack_model::host;
use omnitrack_model::ops::TrackerBackend;
use omnitrack_model::{Carried, FeedbackEntry, FeedbackLoop};
use omnitrack_model::{FrameInput, FrameOutput, OmniTrack, OmniTrackConfig};
use omnitrack_model::{RecordHashes, check_record_file};
use serde::Deserialize;

use crate::error::{InferError, Result};
use crate::frame_outputs::{Detection, FrameOutputs};
use crate::pipeline::FrameModel;
use crate::run_dir::{ResolvedCheckpoint, SHIPPED_CHECKPOINT, SHIPPED_MODEL, SHIPPED_STATE};
use crate::tracklet::TrackState;
use crate::tracklet_manager::LiveTracklet;

/// The CPU backend of the binaries (docs/architecture.md, "Crates"), or wgpu with the `wgpu`
/// feature, or CUDA with the `cuda` feature (which wins when both are on). `train` trains on
/// this backend too, so the two binaries always agree.
pub type InferBackend = backend::Selected;
/// The GPU backend [`InferBackend`] is, as its cargo feature (`wgpu` or `cuda`), or `None` for
/// the CPU default. Decided by this crate's features, not the model crate's: a workspace test
/// build turns on `model/wgpu` for the kernel tests while the binaries stay on the CPU.
pub const GPU_BACKEND: Option<&str> = backend::GPU;

mod backend {
    #[cfg(not(any(feature = "wgpu", feature = "cuda")))]
    pub(super) type Selected = burn::backend::Flex;
    #[cfg(not(any(feature = "wgpu", feature = "cuda")))]
    pub(super) const GPU: Option<&str> = None;
    #[cfg(all(feature = "wgpu", not(feature = "cuda")))]
    pub(super) type Selected = burn::backend::Wgpu;
    #[cfg(all(feature = "wgpu", not(feature = "cuda")))]
    pub(super) const GPU: Option<&str> = Some("wgpu");
    #[cfg(feature = "cuda")]
    pub(super) type Selected = burn::backend::Cuda;
    #[cfg(feature = "cuda")]
    pub(super) const GPU: Option<&str> = Some("cuda");
}

/// Which statistics the backbone's BatchNorms normalise a frame with at inference.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum NormStatistics {
    /// The frame's own, as batch-1 training normalised every frame. On worlds unlike the
    /// training frames this scores far higher (docs/results.md, "BatchNorm at batch 1").
    #[default]
    Frame,
    /// The running averages saved with the network, folded into the convolutions: one pass
    /// fewer per layer, the same function on frames like the training ones.
    Running,
}

/// The part of a run's configuration inference needs (written by `train` in `state.json`).
#[derive(Debug, Clone, Deserialize)]
pub struct NetworkSettings {
    /// The network configuration.
    pub model: OmniTrackConfig,
    /// Columns added by the 360° extension, as a fraction of the panorama width.
    pub extend_fraction: f64,
}

#[derive(Deserialize)]
struct StateFile {
    config: NetworkSettings,
    /// Hashes of the record files; checkpoints written before they were recorded have none.
    #[serde(default)]
    hashes: Option<RecordHashes>,
}

/// Drives an [`OmniTrack`] network frame by frame.
pub struct NetworkTracker<B: Backend> {
    model: OmniTrack<B>,
    clip: ClipConfig,
    device: B::Device,
    feedback: FeedbackLoop<B>,
    width: f64,
    height: f64,
}

impl<B: TrackerBackend> NetworkTracker<B> {
    /// Wraps a network whose frames are extended by `extend_fraction` of their width; its
    /// BatchNorms normalise with the `norm` statistics.
    pub fn new(
        model: OmniTrack<B>,
        extend_fraction: f64,
        norm: NormStatistics,
        device: B::Device,
    ) -> Self {
        let model = match norm {
            NormStatistics::Frame => model.with_frame_statistics(),
            NormStatistics::Running => model.fold_batchnorm(),
        };
        let [h, w] = model.input_size();
        let clip = ClipConfig {
            input_height: h,
            input_width: w,
            extend_fraction,
            augment: AugmentConfig::none(),
            ..ClipConfig::small()
        };
        Self {
            model,
            clip,
            device,
            feedback: FeedbackLoop::default(),
            width: 0.0,
            height: 0.0,
        }
    }

    /// Source-image width of the extended panorama.
    fn extended_width(&self) -> f64 {
        omnitrack_data::clip::extended_width(&self.clip, self.width as u32) as f64
    }

    fn image(&self, image: &RgbImage) -> Result<Tensor<B, 4>> {
        let prepared = prepare_frame(image, &[], &self.clip).map_err(network_error)?;
        host::image_tensor(prepared.image, self.model.input_size(), &self.device)
            .map_err(network_error)
    }

    /// The frame's FlexiTrack instances from the live tracklets.
    fn track_queries(&mut self, live: &[LiveTracklet<'_>]) -> Result<Option<TrackQueries<B>>> {
        let carried = self.carried(live);
        self.feedback
            .track_queries(&self.model, carried, None)
            .map_err(network_error)
    }

    /// What the live tracklets carry into the frame: their embeddings (observed ones are new
    /// observations for the memory) and their predicted boxes as anchors; `None` without
    /// tracklets or FlexiTrack instances.
    fn carried(&self, live: &[LiveTracklet<'_>]) -> Option<Carried<B>> {
        if live.is_empty() || !self.model.uses_flexitrack() {
            return None;
        }
        let d = self.embedding_dim();
        let entries: Vec<FeedbackEntry> = live
            .iter()
            .map(|t| FeedbackEntry {
                id: t.id,
                observed: t.state == TrackState::Tracked || t.state == TrackState::Tentative,
                confidence: t.score as f32,
            })
            .collect();
        let flat: Vec<f32> = live
            .iter()
            .flat_map(|t| embedding_or_zero(t.embedding, d))
            .collect();
        let embeddings = Tensor::from_data(TensorData::new(flat, [live.len(), d]), &self.device);
        let ext = self.extended_width();
        let anchors: Vec<f32> = live
            .iter()
            .flat_map(|t| normalised(t.anchor, ext, self.width, self.height))
            .collect();
        let anchors = Tensor::from_data(TensorData::new(anchors, [live.len(), 4]), &self.device);
        Some(Carried {
            entries,
            embeddings,
            anchors,
        })
    }

    fn outputs(&self, out: &FrameOutput<B>) -> Result<FrameOutputs> {
        let last = out.last();
        let [_, q, _] = last.logits.dims();
        let scores = host::values(sigmoid(last.logits.clone().max_dim(2)).reshape([q]));
        let boxes = host::values(last.boxes.clone().reshape([q, 4]));
        let d = self.embedding_dim();
        let hidden = host::values(out.hidden.clone().reshape([q, d]));
        let ext = self.extended_width();
        let output = |i: usize| {
            let b = &boxes[4 * i..4 * i + 4];
            let bbox = pixels([b[0], b[1], b[2], b[3]], ext, self.width, self.height);
            Detection::new(
                bbox,
                f64::from(scores[i]),
                hidden[d * i..d * (i + 1)].to_vec(),
            )
        };
        Ok(FrameOutputs::new(
            out.layout.flexi_range().map(output).collect(),
            out.layout.learnable_range().map(output).collect(),
        ))
    }
}

impl<B: TrackerBackend> FrameModel for NetworkTracker<B> {
    fn begin_sequence(&mut self, width: u32, height: u32) -> Result<()> {
        self.feedback.start();
        self.width = f64::from(width);
        self.height = f64::from(height);
        Ok(())
    }

    fn step(&mut self, image: &RgbImage, live: &[LiveTracklet<'_>]) -> Result<FrameOutputs> {
        let tracks = self.track_queries(live)?;
        let input = FrameInput {
            image: self.image(image)?,
            tracks,
            denoising: None,
        };
        let out = self.model.forward(input).map_err(network_error)?;
        self.feedback.next_frame();
        let mut outputs = self.outputs(&out)?;
        if !self.model.uses_flexitrack() {
            outputs.track_outputs = untracked(live, self.embedding_dim());
        }
        Ok(outputs)
    }

    fn skip_frame(&mut self) {
        // The tracklets miss this frame.
        self.feedback.next_frame();
    }

    fn embedding_dim(&self) -> usize {
        self.model.hidden_dim()
    }
}

/// The track outputs of a network without FlexiTrack instances (the ablation): nothing follows
/// a tracklet, so each gets a zero-score output at its anchor and is continued only through the
/// candidates (TBD association, E2E re-entry).
fn untracked(live: &[LiveTracklet<'_>], d: usize) -> Vec<Detection> {
    live.iter()
        .map(|t| Detection::new(t.anchor, 0.0, vec![0.0; d]))
        .collect()
}

/// An embedding of the right length (a tracklet born from a scripted source may have none).
fn embedding_or_zero(e: &[f32], d: usize) -> Vec<f32> {
    if e.len() == d {
        e.to_vec()
    } else {
        vec![0.0; d]
    }
}

/// A source-pixel box (x in `[0, W)`) as a normalised cxcywh box of the extended input.
fn normalised(b: BBox, ext: f64, width: f64, height: f64) -> [f32; 4] {
    let (cx, cy) = b.center();
    BBox::centred(cx.rem_euclid(width), cy, b.w, b.h).to_cxcywh(ext, height)
}

/// A normalised cxcywh box of the extended input in source pixels, its centre wrapped into
/// `[0, W)`. The extended input is wider than the panorama, so the network can predict a box
/// wider than it; no object is, so the size is clamped to the panorama's.
fn pixels(b: [f32; 4], ext: f64, width: f64, height: f64) -> BBox {
    let [cx, cy, w, h] = b.map(f64::from);
    let (w, h) = ((w * ext).min(width), (h * height).min(height));
    BBox::centred((cx * ext).rem_euclid(width), cy * height, w, h)
}

fn network_error(e: impl std::fmt::Display) -> InferError {
    InferError::Model(e.to_string())
}

/// Loads the network of a checkpoint (`model.mpk` + `state.json`, as `train` writes them) on
/// the binaries' backend, normalising with the `norm` statistics.
pub fn load(checkpoint: &ResolvedCheckpoint, norm: NormStatistics) -> Result<Box<dyn FrameModel>> {
    let device = Default::default();
    if let Some(gpu) = GPU_BACKEND {
        omnitrack_model::device::probe::<InferBackend>(gpu, &device).map_err(network_error)?;
    }
    let files = match checkpoint.folder() {
        Some(folder) => CheckpointFiles::read(folder)?,
        None => CheckpointFiles::shipped(),
    };
    Ok(Box::new(files.tracker::<InferBackend>(norm, &device)?))
}

/// Loads a checkpoint folder's network on any backend.
pub fn load_tracker<B: TrackerBackend>(
    checkpoint: &Path,
    norm: NormStatistics,
    device: &B::Device,
) -> Result<NetworkTracker<B>> {
    CheckpointFiles::read(checkpoint)?.tracker(norm, device)
}

/// The two files of a checkpoint, read, with the paths their errors name.
#[derive(Debug, Clone)]
pub struct CheckpointFiles {
    /// Where `state.json` was read from.
    pub state_path: PathBuf,
    /// Its text.
    pub state: Cow<'static, str>,
    /// Where `model.mpk` was read from.
    pub model_path: PathBuf,
    /// Its bytes.
    pub model: Cow<'static, [u8]>,
}

impl CheckpointFiles {
    /// Reads the files of the checkpoint folder `dir`.
    pub fn read(dir: &Path) -> Result<Self> {
        let state_path = dir.join("state.json");
        let state = omnitrack_data::read_text(&state_path)?;
        let model_path = dir.join("model.mpk");
        let model = fs::read(&model_path).map_err(|e| InferError::io(&model_path, &e))?;
        Ok(Self {
            state_path,
            state: state.into(),
            model_path,
            model: model.into(),
        })
    }

    /// The shipped checkpoint, built into the binary.
    pub fn shipped() -> Self {
        let dir = Path::new(SHIPPED_CHECKPOINT);
        Self {
            state_path: dir.join("state.json"),
            state: SHIPPED_STATE.into(),
            model_path: dir.join("model.mpk"),
            model: SHIPPED_MODEL.into(),
        }
    }

    /// The network these files describe and hold, on `device`, normalising with `norm`.
    pub fn tracker<B: TrackerBackend>(
        self,
        norm: NormStatistics,
        device: &B::Device,
    ) -> Result<NetworkTracker<B>> {
        let fail = |path: &Path, message: String| InferError::Network {
            path: path.to_path_buf(),
            message,
        };
        let state: StateFile =
            serde_json::from_str(&self.state).map_err(|e| fail(&self.state_path, e.to_string()))?;
        let model = state
            .config
            .model
            .init::<B>(device)
            .map_err(|e| fail(&self.state_path, e.to_string()))?;
        check_record_file(&self.model_path, &self.model, state.hashes.as_ref())
            .map_err(|e| fail(&e.path, e.problem.to_string()))?;
        let record = decode_fitting_record(&model, self.model.into_owned(), device)
            .map_err(|e| fail(&self.model_path, e.to_string()))?;
        let model = model.load_record(record);
        Ok(NetworkTracker::new(
            model,
            state.config.extend_fraction,
            norm,
            device.clone(),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;
    use burn::record::{FullPrecisionSettings, NamedMpkBytesRecorder, Recorder};
    use omnitrack_model::Preset;
    use omnitrack_model::on_record_stack;

    #[test]
    fn without_flexitrack_every_live_tracklet_still_gets_a_track_output() {
        let mut config = Preset::Tiny.config();
        config.use_flexitrack = false;
        let device = Default::default();
        let model = config.init::<NdArray<f32>>(&device).unwrap();
        let mut tracker = NetworkTracker::new(model, 0.1, NormStatistics::Running, device);
        tracker.begin_sequence(256, 64).unwrap();
        let anchor = BBox::new(40.0, 10.0, 12.0, 30.0);
        let live: Vec<LiveTracklet<'_>> = (1..=2)
            .map(|id| LiveTracklet {
                id,
                state: TrackState::Tracked,
                anchor,
                embedding: &[],
                score: 0.9,
            })
            .collect();
        let out = tracker.step(&RgbImage::new(256, 64), &live).unwrap();
        assert_eq!(out.track_outputs.len(), 2);
        let d = tracker.embedding_dim();
        for o in &out.track_outputs {
            assert_eq!((o.bbox, o.score, o.embedding.len()), (anchor, 0.0, d));
        }
        assert!(!out.candidates.is_empty());
    }

    fn load_on_cpu(dir: &Path) -> Result<NetworkTracker<NdArray<f32>>> {
        load_tracker(dir, NormStatistics::Frame, &Default::default())
    }

    /// A checkpoint folder whose `state.json` describes `described` and whose `model.mpk` holds
    /// a network of `saved`.
    fn checkpoint(dir: &Path, described: &OmniTrackConfig, saved: &OmniTrackConfig) {
        let state = serde_json::json!({
            "config": {"model": described, "extend_fraction": 0.1}
        });
        fs::write(dir.join("state.json"), state.to_string()).unwrap();
        let model = saved.init::<NdArray<f32>>(&Default::default()).unwrap();
        let recorder = NamedMpkBytesRecorder::<FullPrecisionSettings>::default();
        let bytes = on_record_stack(|| recorder.record(model.into_record(), ()))
            .unwrap()
            .unwrap();
        fs::write(dir.join("model.mpk"), bytes).unwrap();
    }

    #[test]
    fn the_shipped_checkpoint_loads_and_is_built_in_as_it_is_on_disk() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let on_disk = CheckpointFiles::read(&root.join(SHIPPED_CHECKPOINT)).unwrap();
        let built_in = CheckpointFiles::shipped();
        assert!(on_disk.state == built_in.state && on_disk.model == built_in.model);
        if let Err(e) = built_in.tracker::<NdArray<f32>>(NormStatistics::Frame, &Default::default())
        {
            panic!("{e}");
        }
    }

    #[test]
    fn a_network_record_that_does_not_fit_its_configuration_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let tiny = Preset::Tiny.config();
        checkpoint(dir.path(), &tiny, &tiny);
        assert!(load_on_cpu(dir.path()).is_ok());
        // One decoder layer more: Burn's own loading would panic on the list length.
        let mut deeper = tiny.clone();
        deeper.decoder.layers += 1;
        // Another class count: the head's tensors change shape.
        let mut classes = tiny.clone();
        classes.num_classes += 1;
        classes.decoder.num_classes += 1;
        classes.denoising.num_classes += 1;
        for saved in [deeper, classes] {
            checkpoint(dir.path(), &tiny, &saved);
            let Err(err) = load_on_cpu(dir.path()) else {
                panic!("a record of another network was loaded");
            };
            let msg = err.to_string();
            assert!(
                msg.contains("model.mpk") && msg.contains("does not fit"),
                "{msg}"
            );
        }
        fs::write(dir.path().join("model.mpk"), b"not a record").unwrap();
        let Err(err) = load_on_cpu(dir.path()) else {
            panic!("garbage was loaded");
        };
        assert!(err.to_string().contains("not a network record"), "{err}");
    }

    #[test]
    fn a_damaged_network_record_is_refused_by_its_hash() {
        let dir = tempfile::tempdir().unwrap();
        let tiny = Preset::Tiny.config();
        checkpoint(dir.path(), &tiny, &tiny);
        let path = dir.path().join("model.mpk");
        let mut bytes = fs::read(&path).unwrap();
        let state = serde_json::json!({
            "config": {"model": tiny, "extend_fraction": 0.1},
            "hashes": RecordHashes::of(&[("model.mpk", &bytes)]),
        });
        fs::write(dir.path().join("state.json"), state.to_string()).unwrap();
        assert!(load_on_cpu(dir.path()).is_ok());
        // A bit in the middle of the weights: the layout still fits.
        let middle = bytes.len() / 2;
        bytes[middle] ^= 0x10;
        fs::write(&path, &bytes).unwrap();
        let Err(err) = load_on_cpu(dir.path()) else {
            panic!("a damaged record was loaded");
        };
        let msg = err.to_string();
        assert!(
            msg.contains("model.mpk") && msg.contains("differs"),
            "{msg}"
        );
        // Only the hash tells: without it the damaged record loads.
        fs::write(
            dir.path().join("state.json"),
            serde_json::json!({"config": {"model": tiny, "extend_fraction": 0.1}}).to_string(),
        )
        .unwrap();
        assert!(load_on_cpu(dir.path()).is_ok());
    }

    #[test]
    fn boxes_map_to_source_pixels_and_never_exceed_the_panorama() {
        // A 512×128 panorama extended to 560 px: the centre wraps, the size is clamped.
        let b = pixels([0.95, 0.5, 0.1, 0.25], 560.0, 512.0, 128.0);
        assert!(
            (b.x + b.w / 2.0 - (0.95 * 560.0 - 512.0)).abs() < 1e-3,
            "{b:?}"
        );
        assert!(
            (b.w - 56.0).abs() < 1e-3 && (b.h - 32.0).abs() < 1e-3,
            "{b:?}"
        );
        let wide = pixels([0.5, 0.5, 1.0, 1.2], 560.0, 512.0, 128.0);
        assert_eq!((wide.w, wide.h), (512.0, 128.0));
    }
}
