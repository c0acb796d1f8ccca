//! Gaussian blur (defocus) and horizontal motion blur (a turning or shaking camera) of the
//! resampled input, as separable passes of filter taps on the 0–255 pixels: one horizontal
//! pass with the two kernels convolved into one, and one vertical pass for the Gaussian.
//!
//! Horizontally the neighbours beyond the first and last columns are found across the seam,
//! one panorama turn (`period` output columns) away, so both sides of the seam, and the
//! extension that repeats the left edge, are blurred alike. Vertically the edge rows repeat.

use super::Augmentation;
use super::taps::{Taps, box_kernel, convolution, convolve, gaussian_kernel};

/// The blur passes of one augmentation and output size.
#[derive(Debug, Clone)]
pub(crate) struct Blur {
    columns: Option<Taps>,
    rows: Option<Taps>,
}

impl Blur {
    /// The passes of `augmentation` on `height × width` outputs whose panorama repeats every
    /// `period` columns.
    pub(crate) fn new(
        augmentation: &Augmentation,
        (height, width): (usize, usize),
        period: f64,
    ) -> Self {
        let gaussian =
            (augmentation.blur_sigma > 0.0).then(|| gaussian_kernel(augmentation.blur_sigma));
        let motion = (augmentation.motion_blur > 1.0).then(|| box_kernel(augmentation.motion_blur));
        let horizontal = match (&gaussian, motion) {
            (Some(g), Some(m)) => Some(convolve(g, &m)),
            (g, m) => g.clone().or(m),
        };
        let last = width as f64 - 1.0;
        let across_the_seam = move |j: i64| {
            let j = j as f64;
            if j < 0.0 {
                j + period
            } else if j > last {
                j - period
            } else {
                j
            }
        };
        Self {
            columns: horizontal.map(|k| convolution(&k, width, across_the_seam)),
            rows: gaussian.map(|k| convolution(&k, height, |j| j as f64)),
        }
    }

    /// Whether there is anything to blur.
    pub(crate) fn is_active(&self) -> bool {
        self.columns.is_some() || self.rows.is_some()
    }

    /// Blurs `pixels`, rows of `width` pixels, in place.
    pub(crate) fn apply(&self, pixels: &mut [[f32; 3]], width: usize) {
        if let Some(columns) = &self.columns {
            let mut line = vec![[0f32; 3]; width];
            for row in pixels.chunks_exact_mut(width) {
                columns.apply(&mut line, |c| row[c]);
                row.copy_from_slice(&line);
            }
        }
        if let Some(rows) = &self.rows {
            let source = pixels.to_vec();
            for (o, line) in pixels.chunks_exact_mut(width).enumerate() {
                rows.filter_row(o, &source, line);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blurred(aug: Augmentation, (h, w): (usize, usize), at: (usize, usize)) -> Vec<f32> {
        let mut pixels = vec![[0f32; 3]; h * w];
        pixels[at.0 * w + at.1] = [255.0, 0.0, 0.0];
        Blur::new(&aug, (h, w), w as f64).apply(&mut pixels, w);
        pixels.iter().map(|p| p[0]).collect()
    }

    #[test]
    fn gaussian_blur_spreads_a_point_and_keeps_its_intensity() {
        let aug = Augmentation {
            blur_sigma: 1.2,
            ..Augmentation::IDENTITY
        };
        let red = blurred(aug, (15, 15), (7, 7));
        assert!((red.iter().sum::<f32>() - 255.0).abs() < 0.5);
        assert!(
            red[7 * 15 + 7] < 40.0,
            "the peak spreads: {}",
            red[7 * 15 + 7]
        );
        // Round: as far up as to the right, and nothing beyond 3σ.
        assert!((red[5 * 15 + 7] - red[7 * 15 + 9]).abs() < 1e-3);
        assert!(red[7 * 15 + 9] > 1.0 && red[7 * 15 + 12] == 0.0);
    }

    #[test]
    fn motion_blur_is_horizontal_and_wraps_across_the_seam() {
        let aug = Augmentation {
            motion_blur: 5.0,
            ..Augmentation::IDENTITY
        };
        let red = blurred(aug, (3, 12), (1, 0));
        assert!((red.iter().sum::<f32>() - 255.0).abs() < 0.5);
        let row = |y: usize| red[y * 12..(y + 1) * 12].to_vec();
        assert!(
            row(0).iter().chain(&row(2)).all(|&v| v == 0.0),
            "not vertical"
        );
        // A 5-pixel box: columns −2..=2 around column 0, the left two across the seam.
        for x in [0, 1, 2, 10, 11] {
            assert!((row(1)[x] - 51.0).abs() < 1e-3, "column {x}: {:?}", row(1));
        }
        assert!(row(1)[3..10].iter().all(|&v| v == 0.0));
    }

    #[test]
    fn nothing_to_blur_is_inactive() {
        assert!(!Blur::new(&Augmentation::IDENTITY, (4, 4), 4.0).is_active());
    }
}
