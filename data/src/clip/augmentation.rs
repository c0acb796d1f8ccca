//! The augmentation of one clip, drawn once from the clip's generator and applied alike to
//! every frame, so that tracking through the clip stays consistent; only the sensor noise
//! differs from frame to frame, and it too follows from the draw and the frame.

use super::AugmentConfig;
use super::cutout::Cutout;
use crate::geometry::BBox;
use crate::rng::Rng;

/// Most cut-out rectangles of one clip.
pub const MAX_CUTOUTS: usize = 8;

/// Sub-stream of a clip's generator for every draw after the roll, mirror and colour jitter.
/// Drawing them from a fork leaves the generator where the first three leave it, so a seed
/// gives the same light augmentation, and the same clips, as before the others existed.
const FURTHER_DRAWS: u64 = 0x0A06_0001;

/// The augmentation of one clip, identical for all its frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Augmentation {
    /// The panorama is rotated by `roll · W` columns (rounded down): augmented column `j`
    /// shows column `j + roll · W` (mod W) of the possibly mirrored panorama. In `[0, 1)`.
    pub roll: f64,
    /// Mirror left–right.
    pub flip: bool,
    /// Brightness multiplier (1 = unchanged).
    pub brightness: f32,
    /// Contrast multiplier about mid-grey (1 = unchanged).
    pub contrast: f32,
    /// Saturation multiplier (1 = unchanged, 0 = grey).
    pub saturation: f32,
    /// Vertical zoom s (1 = unchanged): the input shows `H / s` source rows stretched or
    /// squeezed to its full height, while every column of the 360° stays. Above 1 people look
    /// taller and nearer; below 1 the panorama is squeezed and its edge rows fill the rest.
    pub zoom: f64,
    /// Where the rows shown lie, in `[0, 1]`: 0 from the top row down, 1 up to the bottom
    /// row (for a zoom below 1: 0 pads below the panorama, 1 above it).
    pub zoom_offset: f64,
    /// Standard deviation of a Gaussian blur in output pixels (0 = none).
    pub blur_sigma: f32,
    /// Length of a horizontal motion blur in output pixels (1 or less = none).
    pub motion_blur: f32,
    /// Standard deviation of additive sensor noise on the 0–255 scale (0 = none).
    pub noise_sigma: f32,
    /// Seed of the noise: frame `f` gets the noise of `(noise_seed, f)`.
    pub noise_seed: u64,
    /// Quality (1–100) at which each source frame is JPEG-encoded again (`None`: it is not).
    pub jpeg_quality: Option<u8>,
    /// Rectangles painted over the input; `None` slots are unused.
    pub cutouts: [Option<Cutout>; MAX_CUTOUTS],
}

impl Augmentation {
    /// No change.
    pub const IDENTITY: Self = Self {
        roll: 0.0,
        flip: false,
        brightness: 1.0,
        contrast: 1.0,
        saturation: 1.0,
        zoom: 1.0,
        zoom_offset: 0.0,
        blur_sigma: 0.0,
        motion_blur: 0.0,
        noise_sigma: 0.0,
        noise_seed: 0,
        jpeg_quality: None,
        cutouts: [None; MAX_CUTOUTS],
    };

    /// Draws an augmentation.
    pub fn sample(rng: &mut Rng, config: &AugmentConfig) -> Self {
        let jitter = |rng: &mut Rng, amount: f32| 1.0 + amount * (2.0 * rng.unit() as f32 - 1.0);
        let light = Self {
            roll: if config.roll { rng.unit() } else { 0.0 },
            flip: rng.chance(config.flip_prob),
            brightness: jitter(rng, config.brightness),
            contrast: jitter(rng, config.contrast),
            saturation: jitter(rng, config.saturation),
            ..Self::IDENTITY
        };
        let mut rng = rng.fork(FURTHER_DRAWS);
        let rng = &mut rng;
        let (zoom, zoom_offset) = match maybe(rng, config.zoom_prob, &config.zoom) {
            Some(zoom) => (zoom, rng.unit()),
            None => (1.0, 0.0),
        };
        let blur_sigma = maybe(rng, config.blur_prob, &config.blur_sigma).unwrap_or(0.0);
        let motion_blur =
            maybe(rng, config.motion_blur_prob, &config.motion_blur_length).unwrap_or(0.0);
        let noise_sigma = maybe(rng, config.noise_prob, &config.noise_sigma).unwrap_or(0.0);
        Self {
            zoom,
            zoom_offset,
            blur_sigma: blur_sigma as f32,
            motion_blur: motion_blur as f32,
            noise_sigma: noise_sigma as f32,
            noise_seed: if noise_sigma > 0.0 { rng.next_u64() } else { 0 },
            jpeg_quality: rng.chance(config.jpeg_prob).then(|| {
                let (lo, hi) = (*config.jpeg_quality.start(), *config.jpeg_quality.end());
                lo + rng.below(usize::from(hi.saturating_sub(lo)) + 1) as u8
            }),
            cutouts: cutouts(rng, config),
            ..light
        }
    }

    /// The box in the augmented panorama, left edge wrapped into `[0, W)`.
    pub(crate) fn apply_to_box(&self, b: BBox, width: u32) -> BBox {
        let w = f64::from(width);
        let x = if self.flip { w - b.x - b.w } else { b.x };
        BBox {
            x: x - f64::from(self.roll_columns(width)),
            ..b
        }
        .wrapped(w)
    }

    /// The roll in whole columns of a panorama `width` wide.
    pub(crate) fn roll_columns(&self, width: u32) -> u32 {
        ((self.roll * f64::from(width)).floor() as u32).min(width.saturating_sub(1))
    }

    /// Source column under the centre of augmented column `j` (any integer; wraps).
    pub(super) fn source_column(&self, j: i64, width: u32) -> u32 {
        let w = i64::from(width);
        let k = (j + i64::from(self.roll_columns(width))).rem_euclid(w);
        (if self.flip { w - 1 - k } else { k }) as u32
    }

    /// The source rows the input shows, of a panorama `height` high: `(first, count)`, the
    /// window `[first, first + count)` (beyond the panorama for a zoom below 1).
    pub(super) fn row_window(&self, height: u32) -> (f64, f64) {
        let h = f64::from(height);
        let count = h / self.zoom;
        (self.zoom_offset * (h - count), count)
    }

    /// Where source row position `y` lands under the zoom, on the source's scale (0 the top
    /// of the input, `height` its bottom).
    pub(super) fn zoomed_row(&self, y: f64, height: u32) -> f64 {
        (y - self.row_window(height).0) * self.zoom
    }

    /// Whether anything needs the resampled image as a whole (blur, noise, cut-out), rather
    /// than one pixel at a time.
    pub(super) fn has_image_effects(&self) -> bool {
        self.blur_sigma > 0.0
            || self.motion_blur > 1.0
            || self.noise_sigma > 0.0
            || self.cutouts.iter().any(Option::is_some)
    }
}

/// With probability `p`, a value drawn uniformly from `range`.
fn maybe(rng: &mut Rng, p: f64, range: &std::ops::RangeInclusive<f64>) -> Option<f64> {
    rng.chance(p)
        .then(|| rng.uniform(*range.start(), *range.end()))
}

/// With probability `cutout_prob`, 1 to `cutout_max` rectangles, each side a random fraction
/// of the panorama's width or height, filled with a random colour or else mid-grey.
fn cutouts(rng: &mut Rng, config: &AugmentConfig) -> [Option<Cutout>; MAX_CUTOUTS] {
    let mut out = [None; MAX_CUTOUTS];
    let most = config.cutout_max.min(MAX_CUTOUTS);
    if most == 0 || !rng.chance(config.cutout_prob) {
        return out;
    }
    let (lo, hi) = (*config.cutout_size.start(), *config.cutout_size.end());
    for slot in out.iter_mut().take(1 + rng.below(most)) {
        let (w, h) = (rng.uniform(lo, hi), rng.uniform(lo, hi));
        let colour = if rng.chance(config.cutout_colour_prob) {
            [0; 3].map(|_: u8| rng.below(256) as u8)
        } else {
            [128; 3]
        };
        *slot = Some(Cutout {
            x: rng.unit() as f32,
            y: (rng.unit() * (1.0 - h)) as f32,
            w: w as f32,
            h: h as f32,
            colour,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_further_draws_leave_the_light_ones_and_the_generator_as_they_were() {
        for seed in 0..50 {
            let (mut a, mut b) = (Rng::new(seed), Rng::new(seed));
            let light = Augmentation::sample(&mut a, &AugmentConfig::default());
            let full = Augmentation::sample(&mut b, &AugmentConfig::every_effect());
            assert_eq!(a, b, "the generator moved on alike");
            let first_three = |x: &Augmentation| Augmentation {
                roll: x.roll,
                flip: x.flip,
                brightness: x.brightness,
                contrast: x.contrast,
                saturation: x.saturation,
                ..Augmentation::IDENTITY
            };
            assert_eq!(first_three(&full), first_three(&light));
            assert_eq!(
                light,
                first_three(&light),
                "nothing else in the light preset"
            );
        }
    }

    #[test]
    fn draws_lie_in_their_ranges() {
        let config = AugmentConfig::every_effect();
        let mut rng = Rng::new(3);
        for _ in 0..200 {
            let a = Augmentation::sample(&mut rng, &config);
            assert!(config.zoom.contains(&a.zoom) && (0.0..1.0).contains(&a.zoom_offset));
            assert!((0.0..=1.5).contains(&a.blur_sigma) && (1.0..=7.0).contains(&a.motion_blur));
            assert!((0.0..=8.0).contains(&a.noise_sigma));
            assert!(
                a.jpeg_quality
                    .is_some_and(|q| config.jpeg_quality.contains(&q))
            );
            let cuts: Vec<&Cutout> = a.cutouts.iter().flatten().collect();
            assert!((1..=4).contains(&cuts.len()));
            for c in cuts {
                assert!((0.02..=0.12).contains(&c.w) && (0.02..=0.12).contains(&c.h));
                assert!(c.y >= 0.0 && c.y + c.h <= 1.0 + 1e-6 && (0.0..1.0).contains(&c.x));
            }
            assert!(a.has_image_effects());
        }
        let light = Augmentation::sample(&mut rng, &AugmentConfig::default());
        assert!(!light.has_image_effects() && light.jpeg_quality.is_none() && light.zoom == 1.0);
    }
}
