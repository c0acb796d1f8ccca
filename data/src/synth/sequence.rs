//! One synthetic sequence: its world (its family, people's paths and the backdrop) drawn from
//! one seed, ready to render any frame, in memory or on demand.

use std::sync::Arc;

use image::RgbImage;

use super::backdrop::Backdrop;
use super::config::{SynthConfig, SynthSplit, sequence_name, sequence_seed};
use super::render::{self, Camera, World};
use super::scene::Scene;
use super::style::WorldStyle;
use crate::error::{DataError, Result};
use crate::rng::{Rng, mix64};
use crate::sequence::{Annotation, Frame, ImageSource, RenderFrame, Sequence};

/// One synthetic sequence: its world, ready to render any frame.
#[derive(Debug, Clone)]
pub struct SynthSequence {
    name: String,
    config: SynthConfig,
    seed: u64,
    style: WorldStyle,
    scene: Scene,
    backdrop: Backdrop,
}

impl SynthSequence {
    /// The sequence drawn from `seed`, named `name`, in the training sequences' families.
    /// Fails on invalid knobs.
    pub fn new(config: &SynthConfig, seed: u64, name: impl Into<String>) -> Result<Self> {
        Self::drawn(config, seed, name.into(), SynthSplit::Train)
    }

    /// The sequence drawn from `seed` in the families of `split`.
    fn drawn(config: &SynthConfig, seed: u64, name: String, split: SynthSplit) -> Result<Self> {
        config
            .validate()
            .map_err(|m| DataError::invalid("synthetic data settings", m))?;
        let rng = Rng::new(seed);
        // The family has its own stream, so the classic world's draws are as they were.
        let style = WorldStyle::sample(&mut rng.fork(30), config, split);
        let scene = Scene::sample(&mut rng.fork(10), config, &style);
        let backdrop = Backdrop::sample(&mut rng.fork(20), style.scenery);
        Ok(Self {
            name,
            config: config.clone(),
            seed,
            style,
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
        Self::drawn(
            config,
            sequence_seed(base, split, index),
            sequence_name(split, index),
            split,
        )
    }

    /// The world family it was drawn in, as `data synth --style` names it: `classic` for the
    /// generator's first world (whose scenery is a campus), else its surroundings family.
    pub fn family(&self) -> &'static str {
        if self.style.classic {
            "classic"
        } else {
            self.style.scenery.name()
        }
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

    fn world(&self) -> World<'_> {
        World {
            scene: &self.scene,
            backdrop: &self.backdrop,
            style: &self.style,
            camera: Camera {
                width: self.config.width,
                height: self.config.height,
                max_distance: self.style.people.max_distance,
                projection: self.style.camera.projection,
            },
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
        let anns = render::render(&self.world(), t, self.frame_seed(index), Some(&mut image));
        let quality = self.style.sensor.jpeg_quality;
        if quality < 100 {
            // The camera's own compression, before any file is written.
            image = crate::jpeg::reencode(&image, quality)?;
        }
        Ok((image, anns))
    }

    /// The ground truth of frame `index` alone (no pixels drawn; the same boxes as [`Self::frame`]).
    pub fn annotations(&self, index: usize) -> Result<Vec<Annotation>> {
        let t = self.check_index(index)?;
        Ok(render::render(
            &self.world(),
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
}

impl RenderFrame for SynthSequence {
    fn render(&self, index: usize) -> Result<RgbImage> {
        Ok(self.frame(index)?.0)
    }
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
    use std::path::Path;

    use crate::synth::config::small_test_config as small;
    use crate::synth::style::{Scenery, StyleChoice};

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

    #[test]
    fn the_family_names_the_classic_world_and_the_surroundings() {
        let classic = SynthConfig {
            style: StyleChoice::Classic,
            ..small()
        };
        let sequence = SynthSequence::for_split(&classic, 3, SynthSplit::Test, 0).unwrap();
        assert_eq!(sequence.family(), "classic");
        let wall = SynthConfig {
            style: StyleChoice::Scenery(Scenery::Wall),
            ..small()
        };
        let sequence = SynthSequence::for_split(&wall, 3, SynthSplit::Test, 0).unwrap();
        assert_eq!(sequence.family(), "wall");
    }

    #[test]
    fn occluders_hide_people_without_moving_their_boxes() {
        let cfg = SynthConfig {
            frames: 60,
            ..SynthConfig::default()
        };
        let mut hidden = SynthSequence::for_split(&cfg, 5, SynthSplit::Train, 1).unwrap();
        let mut rng = Rng::new(8);
        hidden.scene.occluders = (0..24)
            .map(|_| super::super::scene::Occluder::sample(&mut rng, &hidden.style.people))
            .collect();
        let mut open = hidden.clone();
        open.scene.occluders.clear();
        let (mut less, mut total) = (0, 0);
        for i in (0..60).step_by(3) {
            let (a, b) = (hidden.annotations(i).unwrap(), open.annotations(i).unwrap());
            // Every person keeps its box; an occluder in front of one lowers its visibility.
            for h in &a {
                let o = b.iter().find(|o| o.id == h.id).unwrap();
                assert_eq!(h.bbox, o.bbox);
                assert!(h.visibility <= o.visibility + 1e-6);
                less += usize::from(h.visibility + 1e-3 < o.visibility);
            }
            total += b.len();
        }
        assert!(
            less > 0 && total > 0,
            "{less} of {total} boxes hidden in part"
        );
        // The images differ where occluders stand.
        assert_ne!(hidden.frame(30).unwrap().0, open.frame(30).unwrap().0);
    }
}
