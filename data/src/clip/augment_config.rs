//! Per-clip augmentation settings and their presets: none, light (the default: roll, mirror,
//! colour) and full (light, plus what a synthetic generator does not vary: blur, sensor noise,
//! JPEG artefacts, vertical zoom and occluding rectangles).

use std::ops::RangeInclusive;

use super::MAX_CUTOUTS;

/// Per-clip augmentation settings. Each `*_prob` is the probability that a clip gets that
/// augmentation; its strength is then drawn uniformly from the matching range.
#[derive(Debug, Clone, PartialEq)]
pub struct AugmentConfig {
    /// Rotate the panorama by a random number of columns (a change of heading; boxes wrap).
    pub roll: bool,
    /// Probability of a left–right mirror.
    pub flip_prob: f64,
    /// Brightness, contrast and saturation are scaled by `1 ± amount` (uniform).
    pub brightness: f32,
    /// See `brightness`.
    pub contrast: f32,
    /// See `brightness`.
    pub saturation: f32,
    /// Probability of a vertical zoom (the 360° stays whole; boxes follow).
    pub zoom_prob: f64,
    /// Range of the zoom: above 1 a band of rows fills the height, below 1 the panorama is
    /// squeezed and its edge rows pad it.
    pub zoom: RangeInclusive<f64>,
    /// Probability of a Gaussian blur.
    pub blur_prob: f64,
    /// Range of the blur's standard deviation, in output pixels.
    pub blur_sigma: RangeInclusive<f64>,
    /// Probability of a horizontal motion blur.
    pub motion_blur_prob: f64,
    /// Range of the motion blur's length, in output pixels (1 = none).
    pub motion_blur_length: RangeInclusive<f64>,
    /// Probability of additive Gaussian sensor noise (new noise in every frame).
    pub noise_prob: f64,
    /// Range of the noise's standard deviation, on the 0–255 scale.
    pub noise_sigma: RangeInclusive<f64>,
    /// Probability of re-encoding the source frames as JPEG.
    pub jpeg_prob: f64,
    /// Range of the JPEG quality, within 1–100.
    pub jpeg_quality: RangeInclusive<u8>,
    /// Probability of cut-out rectangles.
    pub cutout_prob: f64,
    /// Most rectangles of a clip (1 to this many), at most [`MAX_CUTOUTS`].
    pub cutout_max: usize,
    /// Range of each side of a rectangle, as a fraction of the panorama's width or height.
    pub cutout_size: RangeInclusive<f64>,
    /// Probability that a rectangle has a random flat colour rather than mid-grey.
    pub cutout_colour_prob: f64,
}

impl Default for AugmentConfig {
    /// The light augmentation: roll, mirror and colour jitter.
    fn default() -> Self {
        Self {
            roll: true,
            flip_prob: 0.5,
            brightness: 0.2,
            contrast: 0.2,
            saturation: 0.2,
            ..Self::none()
        }
    }
}

impl AugmentConfig {
    /// No augmentation (validation, inference, the reference code's setting).
    pub fn none() -> Self {
        Self {
            roll: false,
            flip_prob: 0.0,
            brightness: 0.0,
            contrast: 0.0,
            saturation: 0.0,
            zoom_prob: 0.0,
            zoom: 1.0..=1.0,
            blur_prob: 0.0,
            blur_sigma: 0.0..=0.0,
            motion_blur_prob: 0.0,
            motion_blur_length: 1.0..=1.0,
            noise_prob: 0.0,
            noise_sigma: 0.0..=0.0,
            jpeg_prob: 0.0,
            jpeg_quality: 100..=100,
            cutout_prob: 0.0,
            cutout_max: 0,
            cutout_size: 0.0..=0.0,
            cutout_colour_prob: 0.0,
        }
    }

    /// The light augmentation and every other one, each in some of the clips: zoom 0.8–1.3
    /// (half), blur σ up to 1.5 px and JPEG quality 30–95 (30 %), motion blur up to 7 px and
    /// noise σ up to 8 (20 %, 30 %), 1–4 cut-outs of 2–12 % each side (30 %).
    pub fn full() -> Self {
        Self {
            zoom_prob: 0.5,
            zoom: 0.8..=1.3,
            blur_prob: 0.3,
            blur_sigma: 0.0..=1.5,
            motion_blur_prob: 0.2,
            motion_blur_length: 1.0..=7.0,
            noise_prob: 0.3,
            noise_sigma: 0.0..=8.0,
            jpeg_prob: 0.3,
            jpeg_quality: 30..=95,
            cutout_prob: 0.3,
            cutout_max: 4,
            cutout_size: 0.02..=0.12,
            cutout_colour_prob: 0.5,
            ..Self::default()
        }
    }

    /// The full augmentation with every effect in every clip, for tests that need each one.
    #[cfg(test)]
    pub(crate) fn every_effect() -> Self {
        Self {
            zoom_prob: 1.0,
            blur_prob: 1.0,
            motion_blur_prob: 1.0,
            noise_prob: 1.0,
            jpeg_prob: 1.0,
            cutout_prob: 1.0,
            ..Self::full()
        }
    }

    /// Checks the settings; the message names the wrong one.
    pub fn validate(&self) -> Result<(), String> {
        let probabilities = [
            (self.flip_prob, "flip"),
            (self.zoom_prob, "zoom"),
            (self.blur_prob, "blur"),
            (self.motion_blur_prob, "motion blur"),
            (self.noise_prob, "noise"),
            (self.jpeg_prob, "JPEG"),
            (self.cutout_prob, "cut-out"),
            (self.cutout_colour_prob, "cut-out colour"),
        ];
        if let Some((_, name)) = probabilities.iter().find(|(p, _)| !(0.0..=1.0).contains(p)) {
            return Err(format!("{name} probability must be in [0, 1]"));
        }
        let amounts = [
            (self.brightness, "brightness"),
            (self.contrast, "contrast"),
            (self.saturation, "saturation"),
        ];
        if let Some((_, name)) = amounts.iter().find(|(a, _)| !(a.is_finite() && *a >= 0.0)) {
            return Err(format!("{name} jitter must be finite and non-negative"));
        }
        let ranges = [
            (&self.zoom, 0.1, 10.0, "zoom"),
            (&self.blur_sigma, 0.0, 10.0, "blur sigma"),
            (&self.motion_blur_length, 1.0, 100.0, "motion blur length"),
            (&self.noise_sigma, 0.0, 255.0, "noise sigma"),
            (&self.cutout_size, 0.0, 1.0, "cut-out size"),
        ];
        for (range, lo, hi, name) in ranges {
            let (a, b) = (*range.start(), *range.end());
            if !(a.is_finite() && b.is_finite() && lo <= a && a <= b && b <= hi) {
                return Err(format!(
                    "{name} range {a}..={b} must be finite, ordered and within [{lo}, {hi}]"
                ));
            }
        }
        let (q0, q1) = (*self.jpeg_quality.start(), *self.jpeg_quality.end());
        if !(1 <= q0 && q0 <= q1 && q1 <= 100) {
            return Err(format!(
                "JPEG quality range {q0}..={q1} must be ordered and within [1, 100]"
            ));
        }
        if self.cutout_max > MAX_CUTOUTS {
            return Err(format!(
                "cut-out count {} must be at most {MAX_CUTOUTS}",
                self.cutout_max
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid_and_nested() {
        for preset in [
            AugmentConfig::none(),
            AugmentConfig::default(),
            AugmentConfig::full(),
        ] {
            preset.validate().unwrap();
        }
        let full = AugmentConfig::full();
        let light = AugmentConfig::default();
        assert_eq!(
            (full.roll, full.flip_prob, full.brightness),
            (light.roll, light.flip_prob, light.brightness)
        );
        assert_eq!(light.zoom_prob + light.blur_prob + light.cutout_prob, 0.0);
    }

    #[test]
    fn bad_settings_name_the_knob() {
        let bad = |c: AugmentConfig| c.validate().unwrap_err();
        let full = AugmentConfig::full;
        assert!(
            bad(AugmentConfig {
                noise_prob: 1.5,
                ..full()
            })
            .contains("noise probability")
        );
        assert!(
            bad(AugmentConfig {
                jpeg_prob: f64::NAN,
                ..full()
            })
            .contains("JPEG probability")
        );
        assert!(
            bad(AugmentConfig {
                zoom: 1.3..=0.8,
                ..full()
            })
            .contains("zoom range")
        );
        assert!(
            bad(AugmentConfig {
                blur_sigma: 0.0..=f64::INFINITY,
                ..full()
            })
            .contains("blur sigma")
        );
        assert!(
            bad(AugmentConfig {
                jpeg_quality: 0..=50,
                ..full()
            })
            .contains("JPEG quality")
        );
        assert!(
            bad(AugmentConfig {
                cutout_max: 99,
                ..full()
            })
            .contains("cut-out count")
        );
        assert!(
            bad(AugmentConfig {
                contrast: -0.1,
                ..full()
            })
            .contains("contrast")
        );
        assert!(
            bad(AugmentConfig {
                motion_blur_length: 0.0..=3.0,
                ..full()
            })
            .contains("motion blur length")
        );
    }
}
