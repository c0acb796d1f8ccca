//! Synthetic equirectangular panoramas seen from a legged robot: the embedded default data set.
//!
//! Each sequence is drawn from one seed: people walk straight paths (with sway and pauses)
//! through a ring of distances around the camera, so they enter and leave, pass in front of
//! each other and cross the 0/360° seam; their image height varies about
//! `max_distance / min_distance` = 5× with the default knobs. The camera turns (yaw, which
//! also rotates the textured backdrop), pitches, rolls and bobs as a quadruped (QuadTrack) or a
//! wheel-legged robot (BipTrack) does. Rendering is a pure function of (seed, frame index), so
//! frames can be made in any order, in memory for training or written in the MOTChallenge
//! layout.
//!
//! # Knobs ([`SynthConfig`]; defaults in parentheses)
//! - `width`×`height` (512×128): the full 360° at 0.70°/px, 90° vertical field of view. This
//!   is the `small` preset's input size, so its clips need no down-scaling beyond the 360°
//!   extension; pass 1024×256 or 3760×480 for sharper or JRDB-sized frames.
//! - `frames` (150) at `frame_rate` (15 fps, as JRDB): 10 s per sequence.
//! - `crowd` (6): mean number of people present at once.
//! - `min_distance`..`max_distance` (1.5..7.5 m): the ring people walk through.
//! - `camera_height` (0.7 m), `motion_scale` (1; 0 gives a still camera).
//!
//! # Splits
//! Training and test sequences come from disjoint seeds: sequence `i` of a split uses
//! [`sequence_seed`]`(base, split, i)`, an injective function of `(split, i)` for one `base`
//! ([`DEFAULT_SEED`]). The default split is [`DEFAULT_TRAIN_SEQUENCES`] training and
//! [`DEFAULT_TEST_SEQUENCES`] test sequences, named `synth-train-0000`…, `synth-test-0000`….

mod backdrop;
mod noise;
mod render;
mod scene;

use std::fmt;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use image::RgbImage;

use crate::error::{DataError, Result};
use crate::format::mot::{GtRow, SeqInfo, write_gt, write_seqinfo};
use crate::rng::{Rng, mix64};
use crate::sequence::{Annotation, Frame, ImageSource, RenderFrame, Sequence};
use backdrop::Backdrop;
use render::Camera;
use scene::Scene;

/// Base seed of the default synthetic data set.
pub const DEFAULT_SEED: u64 = 2025;
/// Number of sequences of the default training split.
pub const DEFAULT_TRAIN_SEQUENCES: u32 = 8;
/// Number of sequences of the default test split.
pub const DEFAULT_TEST_SEQUENCES: u32 = 4;
/// JPEG quality of written frames.
const JPEG_QUALITY: u8 = 92;

/// The knobs of the generator (see the module documentation for what each does).
#[derive(Debug, Clone, PartialEq)]
pub struct SynthConfig {
    /// Image width in pixels (the full 360°).
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Frames per sequence.
    pub frames: usize,
    /// Frames per second.
    pub frame_rate: f64,
    /// Mean number of people present at once.
    pub crowd: f64,
    /// Closest approach of a path to the camera (metres).
    pub min_distance: f64,
    /// Radius of the ring where people enter and leave (metres).
    pub max_distance: f64,
    /// Camera height above the ground (metres).
    pub camera_height: f64,
    /// Scale of the camera's yaw, pitch, roll and bobbing (0 = still camera).
    pub motion_scale: f64,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            width: 512,
            height: 128,
            frames: 150,
            frame_rate: 15.0,
            crowd: 6.0,
            min_distance: 1.5,
            max_distance: 7.5,
            camera_height: 0.7,
            motion_scale: 1.0,
        }
    }
}

impl SynthConfig {
    /// Checks the knobs; the message says which one is wrong.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let finite = [
            self.frame_rate,
            self.crowd,
            self.min_distance,
            self.max_distance,
            self.camera_height,
            self.motion_scale,
        ];
        if finite.iter().any(|v| !v.is_finite()) {
            return Err("every knob must be a finite number".into());
        }
        let checks = [
            (
                self.width >= 16 && self.width <= 16_384,
                "width must be in 16..=16384",
            ),
            (
                self.height >= 8 && self.height <= self.width,
                "height must be in 8..=width",
            ),
            (
                self.frames >= 1 && self.frames <= 1_000_000,
                "frames must be in 1..=1000000",
            ),
            (self.frame_rate > 0.0, "frame rate must be positive"),
            (
                self.crowd >= 0.0 && self.crowd <= 200.0,
                "crowd must be in 0..=200",
            ),
            (
                self.min_distance >= 0.5,
                "min distance must be at least 0.5 m",
            ),
            (
                self.max_distance > self.min_distance,
                "max distance must exceed min distance",
            ),
            (
                self.camera_height > 0.0 && self.camera_height < 1.4,
                "camera height must be in (0, 1.4) m",
            ),
            (
                self.motion_scale >= 0.0 && self.motion_scale <= 5.0,
                "motion scale must be in 0..=5",
            ),
        ];
        checks
            .iter()
            .find(|(ok, _)| !ok)
            .map_or(Ok(()), |(_, m)| Err((*m).to_string()))
    }
}

/// Which split a synthetic sequence belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SynthSplit {
    /// Training sequences.
    Train,
    /// Held-out test sequences.
    Test,
}

impl fmt::Display for SynthSplit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Train => "train",
            Self::Test => "test",
        })
    }
}

/// The seed of sequence `index` of `split`. For one `base`, distinct `(split, index)` give
/// distinct seeds: the inner value differs in bit 63 between splits and in the low 32 bits
/// within one, and [`mix64`] is a bijection.
pub fn sequence_seed(base: u64, split: SynthSplit, index: u32) -> u64 {
    let split_bit = u64::from(split == SynthSplit::Test) << 63;
    mix64(mix64(base) ^ split_bit ^ u64::from(index))
}

/// The folder name of sequence `index` of `split`.
pub fn sequence_name(split: SynthSplit, index: u32) -> String {
    format!("synth-{split}-{index:04}")
}

/// One synthetic sequence: its world, ready to render any frame.
#[derive(Debug, Clone)]
pub struct SynthSequence {
    name: String,
    config: SynthConfig,
    seed: u64,
    scene: Scene,
    backdrop: Backdrop,
}

impl SynthSequence {
    /// The sequence drawn from `seed`, named `name`. Fails on invalid knobs.
    pub fn new(config: &SynthConfig, seed: u64, name: impl Into<String>) -> Result<Self> {
        config
            .validate()
            .map_err(|m| DataError::invalid("synthetic data settings", m))?;
        let rng = Rng::new(seed);
        let scene = Scene::sample(&mut rng.fork(10), config);
        let backdrop = Backdrop::sample(&mut rng.fork(20));
        Ok(Self {
            name: name.into(),
            config: config.clone(),
            seed,
            scene,
            backdrop,
        })
    }

    /// Sequence `index` of `split` of the data set with base seed `base`.
    pub fn for_split(
        config: &SynthConfig,
        base: u64,
        split: SynthSplit,
        index: u32,
    ) -> Result<Self> {
        Self::new(
            config,
            sequence_seed(base, split, index),
            sequence_name(split, index),
        )
    }

    /// The sequence name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The knobs it was made with.
    pub fn config(&self) -> &SynthConfig {
        &self.config
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.config.frames
    }

    /// `true` when there are no frames (never, for a validated configuration).
    pub fn is_empty(&self) -> bool {
        self.config.frames == 0
    }

    fn camera(&self) -> Camera {
        Camera {
            width: self.config.width,
            height: self.config.height,
            max_distance: self.config.max_distance,
        }
    }

    fn check_index(&self, index: usize) -> Result<f64> {
        if index >= self.len() {
            let m = format!(
                "frame index {index} outside the sequence's {} frames",
                self.len()
            );
            return Err(DataError::invalid(&self.name, m));
        }
        Ok(index as f64 / self.config.frame_rate)
    }

    /// The image and ground truth of frame `index` (0-based).
    pub fn frame(&self, index: usize) -> Result<(RgbImage, Vec<Annotation>)> {
        let t = self.check_index(index)?;
        let mut image = RgbImage::new(self.config.width, self.config.height);
        let anns = render::render(
            &self.scene,
            &self.backdrop,
            self.camera(),
            t,
            self.frame_seed(index),
            Some(&mut image),
        );
        Ok((image, anns))
    }

    /// The ground truth of frame `index` alone (no pixels drawn; the same boxes as [`Self::frame`]).
    pub fn annotations(&self, index: usize) -> Result<Vec<Annotation>> {
        let t = self.check_index(index)?;
        Ok(render::render(
            &self.scene,
            &self.backdrop,
            self.camera(),
            t,
            self.frame_seed(index),
            None,
        ))
    }

    fn frame_seed(&self, index: usize) -> u64 {
        mix64(self.seed ^ (index as u64).wrapping_mul(0xA24B_AED4_963E_E407))
    }

    /// An in-memory [`Sequence`] whose frames render on demand (frame numbers 1-based, as
    /// written to disk).
    pub fn into_sequence(self) -> Result<Sequence> {
        let renderer = Arc::new(self);
        let frames = (0..renderer.len())
            .map(|i| {
                Ok(Frame {
                    number: i as u32 + 1,
                    timestamp: i as f64 / renderer.config.frame_rate,
                    image: ImageSource::Rendered {
                        renderer: renderer.clone(),
                        index: i,
                    },
                    annotations: renderer.annotations(i)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let c = &renderer.config;
        Ok(Sequence {
            name: renderer.name.clone(),
            width: c.width,
            height: c.height,
            frame_rate: c.frame_rate,
            frames,
        })
    }

    /// Writes the sequence in the MOTChallenge layout under `dir` (`img1/000001.jpg…`,
    /// `gt/gt.txt`, `seqinfo.ini`), rendering frames on all cores. `progress` is called with
    /// the number of frames done so far.
    pub fn write_mot(&self, dir: &Path, progress: &(dyn Fn(usize) + Sync)) -> Result<()> {
        let img_dir = dir.join("img1");
        std::fs::create_dir_all(&img_dir).map_err(|e| DataError::io(&img_dir, e))?;
        let workers = std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .min(self.len());
        let next = AtomicUsize::new(0);
        let done = AtomicUsize::new(0);
        let per_worker = std::thread::scope(|s| {
            let handles: Vec<_> = (0..workers)
                .map(|_| s.spawn(|| self.write_frames(&img_dir, &next, &done, progress)))
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join()
                        .unwrap_or_else(|_| Err(DataError::invalid(dir, "a frame writer crashed")))
                })
                .collect::<Result<Vec<_>>>()
        })?;
        let mut rows: Vec<GtRow> = per_worker.into_iter().flatten().collect();
        rows.sort_by_key(|r| (r.frame, r.id));
        write_gt(&dir.join("gt").join("gt.txt"), &rows)?;
        write_seqinfo(&dir.join("seqinfo.ini"), &self.seqinfo())
    }

    /// Writes frames taken from the shared counter `next` until none are left; returns their
    /// ground-truth rows.
    fn write_frames(
        &self,
        img_dir: &Path,
        next: &AtomicUsize,
        done: &AtomicUsize,
        progress: &(dyn Fn(usize) + Sync),
    ) -> Result<Vec<GtRow>> {
        let mut rows = Vec::new();
        loop {
            let i = next.fetch_add(1, Ordering::Relaxed);
            if i >= self.len() {
                return Ok(rows);
            }
            let (image, anns) = self.frame(i)?;
            let path = img_dir.join(format!("{:06}.jpg", i + 1));
            write_jpeg(&path, &image)?;
            rows.extend(anns.iter().map(|a| GtRow {
                frame: i as u32 + 1,
                id: a.id as i64,
                bbox: a.bbox,
                flag: 1,
                class: 1,
                visibility: f64::from(a.visibility),
            }));
            progress(done.fetch_add(1, Ordering::Relaxed) + 1);
        }
    }

    fn seqinfo(&self) -> SeqInfo {
        SeqInfo {
            name: Some(self.name.clone()),
            im_dir: Some("img1".into()),
            frame_rate: Some(self.config.frame_rate),
            seq_length: Some(self.len() as u32),
            im_width: Some(self.config.width),
            im_height: Some(self.config.height),
            im_ext: Some(".jpg".into()),
        }
    }
}

impl RenderFrame for SynthSequence {
    fn render(&self, index: usize) -> Result<RgbImage> {
        Ok(self.frame(index)?.0)
    }
}

/// Encodes `image` as a JPEG file at `path`.
pub fn write_jpeg(path: &Path, image: &RgbImage) -> Result<()> {
    let mut bytes = Vec::with_capacity(image.as_raw().len() / 8);
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, JPEG_QUALITY)
        .encode_image(image)
        .map_err(|e| DataError::invalid(path, format!("cannot encode JPEG: {e}")))?;
    std::fs::write(path, bytes).map_err(|e| DataError::io(path, e))
}

/// The first `count` sequences of `split`, in memory, rendering on demand.
pub fn synth_split(
    config: &SynthConfig,
    base: u64,
    split: SynthSplit,
    count: u32,
) -> Result<Vec<Sequence>> {
    (0..count)
        .map(|i| SynthSequence::for_split(config, base, split, i)?.into_sequence())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    fn small() -> SynthConfig {
        SynthConfig {
            width: 256,
            height: 64,
            frames: 40,
            ..SynthConfig::default()
        }
    }

    #[test]
    fn seeds_are_disjoint_across_splits() {
        let mut seen = HashSet::new();
        for split in [SynthSplit::Train, SynthSplit::Test] {
            for i in 0..1000 {
                assert!(seen.insert(sequence_seed(DEFAULT_SEED, split, i)));
            }
        }
        assert_eq!(sequence_name(SynthSplit::Test, 3), "synth-test-0003");
    }

    #[test]
    fn bad_knobs_are_rejected() {
        for bad in [
            SynthConfig {
                width: 4,
                ..small()
            },
            SynthConfig {
                frames: 0,
                ..small()
            },
            SynthConfig {
                min_distance: 8.0,
                ..small()
            },
            SynthConfig {
                frame_rate: f64::NAN,
                ..small()
            },
        ] {
            let err = SynthSequence::new(&bad, 1, "x").unwrap_err().to_string();
            assert!(err.contains("synthetic data settings"), "{err}");
        }
    }

    #[test]
    fn same_seed_same_frames_and_different_seed_differs() {
        let a = SynthSequence::new(&small(), 42, "a").unwrap();
        let b = SynthSequence::new(&small(), 42, "b").unwrap();
        let c = SynthSequence::new(&small(), 43, "c").unwrap();
        let (ia, aa) = a.frame(17).unwrap();
        let (ib, ab) = b.frame(17).unwrap();
        assert_eq!(ia, ib);
        assert_eq!(aa, ab);
        assert_ne!(ia, c.frame(17).unwrap().0);
        assert_eq!(
            a.annotations(17).unwrap(),
            aa,
            "annotation-only pass must match the render"
        );
        assert!(a.frame(40).is_err());
    }

    #[test]
    fn frames_have_plausible_boxes_and_texture() {
        let s = SynthSequence::new(&small(), 7, "s").unwrap();
        let mut heights = Vec::new();
        for i in (0..40).step_by(5) {
            let (img, anns) = s.frame(i).unwrap();
            for a in &anns {
                let b = a.bbox;
                assert!(b.x >= 0.0 && b.x < 256.0 && b.w > 0.0 && b.h > 0.0, "{b:?}");
                assert!(b.y >= 0.0 && b.bottom() <= 64.0 + 1e-9, "{b:?}");
                assert!((0.0..=1.0).contains(&a.visibility));
                heights.push(b.h);
            }
            let distinct: HashSet<[u8; 3]> = img.pixels().map(|p| p.0).collect();
            assert!(
                distinct.len() > 500,
                "background too flat: {} colours",
                distinct.len()
            );
        }
        assert!(!heights.is_empty());
    }

    #[test]
    fn sizes_vary_people_cross_the_seam_and_occlude() {
        // A longer sequence at the default size, annotations only.
        let cfg = SynthConfig {
            frames: 450,
            ..SynthConfig::default()
        };
        let s = SynthSequence::new(&cfg, 3, "long").unwrap();
        let (mut hmin, mut hmax, mut seam, mut occluded) = (f64::MAX, 0.0f64, 0, 0);
        let mut ids = HashSet::new();
        for i in 0..cfg.frames {
            for a in s.annotations(i).unwrap() {
                if a.visibility > 0.9 {
                    hmin = hmin.min(a.bbox.h);
                    hmax = hmax.max(a.bbox.h);
                }
                seam += usize::from(a.bbox.right() > 512.0);
                occluded += usize::from(a.visibility < 0.5);
                ids.insert(a.id);
            }
        }
        assert!(hmax / hmin > 3.0, "size range {hmin}..{hmax}");
        assert!(seam > 0 && occluded > 0, "seam {seam}, occluded {occluded}");
        assert!(ids.len() > 8, "only {} identities", ids.len());
    }

    /// Every file under `dir`, relative path → bytes.
    fn files(dir: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
        let mut out = std::collections::BTreeMap::new();
        let mut stack = vec![dir.to_path_buf()];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    stack.push(p);
                } else {
                    out.insert(
                        p.strip_prefix(dir).unwrap().display().to_string(),
                        std::fs::read(&p).unwrap(),
                    );
                }
            }
        }
        out
    }

    #[test]
    fn written_files_are_byte_identical_for_one_seed_and_read_back() {
        let cfg = SynthConfig {
            frames: 12,
            ..small()
        };
        let (a, b, c) = (
            tempfile::tempdir().unwrap(),
            tempfile::tempdir().unwrap(),
            tempfile::tempdir().unwrap(),
        );
        let count = AtomicUsize::new(0);
        let progress = |n: usize| {
            count.fetch_max(n, Ordering::Relaxed);
        };
        SynthSequence::new(&cfg, 99, "s")
            .unwrap()
            .write_mot(a.path(), &progress)
            .unwrap();
        assert_eq!(count.load(Ordering::Relaxed), 12);
        SynthSequence::new(&cfg, 99, "s")
            .unwrap()
            .write_mot(b.path(), &|_| {})
            .unwrap();
        SynthSequence::new(&cfg, 100, "s")
            .unwrap()
            .write_mot(c.path(), &|_| {})
            .unwrap();
        let (fa, fb, fc) = (files(a.path()), files(b.path()), files(c.path()));
        assert_eq!(fa.len(), 12 + 2);
        assert!(fa.contains_key("img1/000012.jpg") && fa.contains_key("gt/gt.txt"));
        assert_eq!(fa, fb, "same seed, same bytes");
        assert_ne!(fa["gt/gt.txt"], fc["gt/gt.txt"]);

        // Round trip: the MOT reader gives back the generator's annotations.
        let s = SynthSequence::new(&cfg, 99, "s").unwrap();
        let read = crate::dataset::mot::read_mot_sequence(
            a.path(),
            &crate::dataset::ReadOptions::default(),
        )
        .unwrap();
        assert!(read.warnings.is_empty());
        assert_eq!(
            (
                read.sequence.width,
                read.sequence.height,
                read.sequence.len()
            ),
            (256, 64, 12)
        );
        for (i, frame) in read.sequence.frames.iter().enumerate() {
            assert_eq!(frame.annotations, s.annotations(i).unwrap(), "frame {i}");
        }
        let decoded = read.sequence.frames[3].image.load().unwrap();
        let rendered = s.frame(3).unwrap().0;
        let mean_abs: f64 = decoded
            .as_raw()
            .iter()
            .zip(rendered.as_raw())
            .map(|(&x, &y)| (f64::from(x) - f64::from(y)).abs())
            .sum::<f64>()
            / rendered.as_raw().len() as f64;
        assert!(
            mean_abs < 6.0,
            "JPEG differs from the render by {mean_abs} on average"
        );
    }

    #[test]
    fn in_memory_sequence_matches_frames() {
        let s = SynthSequence::new(&small(), 5, "m").unwrap();
        let (img, anns) = s.frame(3).unwrap();
        let seq = s.into_sequence().unwrap();
        assert_eq!(seq.len(), 40);
        assert_eq!(seq.frames[3].number, 4);
        assert_eq!(seq.frames[3].annotations, anns);
        assert_eq!(seq.frames[3].image.load().unwrap(), img);
        seq.validate(Path::new("m")).unwrap();
    }
}
