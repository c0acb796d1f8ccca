//! Cut-out: flat rectangles painted over the network input, like occluders in front of the
//! scene, so the network learns to find people from their visible parts.
//!
//! The targets stay as they were: the person behind a rectangle is still there, partly hidden,
//! as behind any occluder, and the tracker is expected to keep them.

use std::ops::Range;

/// One cut-out rectangle, in the coordinates of the augmented panorama (after roll and mirror).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cutout {
    /// Left edge as a fraction of the panorama's width, in `[0, 1)`. A rectangle that runs past
    /// the right edge continues at the left, across the seam, and the 360° extension repeats it
    /// as it repeats the scene.
    pub x: f32,
    /// Top edge as a fraction of the height.
    pub y: f32,
    /// Width as a fraction of the panorama's width.
    pub w: f32,
    /// Height as a fraction of the height.
    pub h: f32,
    /// Fill colour, RGB on the 0–255 scale.
    pub colour: [u8; 3],
}

impl Cutout {
    /// Paints the rectangle in `fill` over three channel planes of `height × width` pixels
    /// whose panorama repeats every `period` columns: every pixel whose centre lies inside it.
    pub(super) fn paint(
        &self,
        planes: &mut [f32],
        (height, width): (usize, usize),
        period: f64,
        fill: [f32; 3],
    ) {
        let rows = centres_in(
            f64::from(self.y) * height as f64,
            f64::from(self.y + self.h) * height as f64,
            height,
        );
        let (left, right) = (
            f64::from(self.x) * period,
            f64::from(self.x + self.w) * period,
        );
        let plane = height * width;
        for shift in [-period, 0.0, period] {
            let columns = centres_in(left + shift, right + shift, width);
            for y in rows.clone() {
                for (c, &v) in fill.iter().enumerate() {
                    let at = c * plane + y * width;
                    planes[at + columns.start..at + columns.end].fill(v);
                }
            }
        }
    }
}

/// The pixels among `0..len` whose centre `i + 0.5` lies in `[from, to)`.
fn centres_in(from: f64, to: f64, len: usize) -> Range<usize> {
    let bound = |t: f64| ((t - 0.5).ceil().max(0.0) as usize).min(len);
    let (start, end) = (bound(from), bound(to));
    start..end.max(start)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rectangle_across_the_seam_is_painted_on_both_sides_and_in_the_extension() {
        // 10 output columns, the panorama repeating every 8 (2 columns of extension).
        let (h, w) = (4, 10);
        let mut planes = vec![0f32; 3 * h * w];
        let cut = Cutout {
            x: 0.875,
            y: 0.25,
            w: 0.25,
            h: 0.5,
            colour: [0; 3],
        };
        cut.paint(&mut planes, (h, w), 8.0, [1.0, 2.0, 3.0]);
        for c in 0..3 {
            for y in 0..h {
                let row: Vec<f32> = (0..w).map(|x| planes[c * h * w + y * w + x]).collect();
                let v = (c + 1) as f32;
                let want: Vec<f32> = if (1..3).contains(&y) {
                    // Columns 7 (panorama 7), 0 (panorama 0) and 8 (its repeat).
                    (0..w)
                        .map(|x| if [0, 7, 8].contains(&x) { v } else { 0.0 })
                        .collect()
                } else {
                    vec![0.0; w]
                };
                assert_eq!(row, want, "channel {c}, row {y}");
            }
        }
    }
}
