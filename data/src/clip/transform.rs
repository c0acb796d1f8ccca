//! One frame into network input: the 360° horizontal extension (the leftmost columns repeated
//! on the right), resampling to the input size under the clip's [`Augmentation`], ImageNet
//! normalisation into a CHW `f32` buffer, and the matching targets (boxes cloned across the
//! seam under the same identity, normalised cxcywh).
//!
//! Geometry and resampling are one pass: each output pixel is a filtered sum of source pixels
//! found through the column map (roll, mirror, wrap) and the row map (the vertical zoom), so
//! the extended image is never built.
//!
//! The order follows how a frame comes to be — scene, optics, sensor, storage — with the
//! augmentations that need neighbourhoods kept off the path that has none:
//! 1. JPEG re-encoding of the source ([`jpeg`](super::jpeg): compression is at source scale);
//! 2. resampling with roll, mirror and vertical zoom (one pass, the targets mapped alike);
//! 3. blur and motion blur of the resampled 0–255 pixels ([`Blur`]): optical, so before the
//!    sensor's response; being linear, they also commute with the resampling;
//! 4. colour jitter, then sensor noise (noise is added to what the sensor measured, so the
//!    jitter does not scale it), each pixel clamped to 0–255;
//! 5. ImageNet normalisation;
//! 6. cut-out rectangles in their normalised flat colour, last, so nothing blurs, tints or
//!    noises them: they stand for an occluder hiding the scene, not part of it.
//!
//! Without blur, noise or cut-out (validation, inference, the light preset) steps 2, 4 and 5
//! are one pass straight into the output, as they always were.

use image::RgbImage;

use super::blur::Blur;
use super::noise::Noise;
use super::taps::{Taps, resampling};
use super::{Augmentation, ClipConfig};
use crate::error::{DataError, Result};
use crate::geometry::BBox;
use crate::jpeg::reencode;
use crate::sequence::Annotation;

/// ImageNet channel means on the 0–255 scale (RGB), as the reference pipeline uses.
pub(crate) const IMAGENET_MEAN: [f32; 3] = [123.675, 116.28, 103.53];
/// ImageNet channel standard deviations on the 0–255 scale (RGB).
pub(crate) const IMAGENET_STD: [f32; 3] = [58.395, 57.12, 57.375];

/// A network-ready frame: a CHW image and its targets.
#[derive(Debug, Clone, PartialEq)]
pub struct ClipFrame {
    /// `3 × height × width` values, channel-major (R, G, B planes), ImageNet-normalised.
    pub image: Vec<f32>,
    /// Targets in the extended, resized image.
    pub targets: Vec<Target>,
    /// Frame number as the data set writes it.
    pub number: u32,
    /// Seconds since the start of the sequence.
    pub timestamp: f64,
}

/// One training target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    /// Track identity (a seam clone carries the identity of its original).
    pub id: u64,
    /// `[cx, cy, w, h]`, normalised by the extended image's width and height, in `[0, 1]`.
    pub cxcywh: [f32; 4],
    /// Visible fraction of the object.
    pub visibility: f32,
    /// `true` for the copy of a box made by the 360° extension (the piece at the left edge of a
    /// box crossing the seam, or the repeat of a box inside the extension).
    pub is_clone: bool,
}

/// Colour jitter and ImageNet normalisation of one pixel.
struct Normaliser {
    jitter: bool,
    saturation: f32,
    gain: f32,
    offset: f32,
    scale: [f32; 3],
    shift: [f32; 3],
}

impl Normaliser {
    fn apply(&self, rgb: [f32; 3]) -> [f32; 3] {
        self.normalise(self.colour(rgb))
    }

    /// Saturation, contrast and brightness, clamped to 0–255.
    fn colour(&self, rgb: [f32; 3]) -> [f32; 3] {
        if self.jitter {
            let grey = 0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2];
            rgb.map(|v| {
                ((grey + self.saturation * (v - grey)) * self.gain + self.offset).clamp(0.0, 255.0)
            })
        } else {
            rgb
        }
    }

    fn normalise(&self, rgb: [f32; 3]) -> [f32; 3] {
        [0, 1, 2].map(|c| rgb[c] * self.scale[c] + self.shift[c])
    }
}

/// The resampling plan for one source size, output size and augmentation.
#[derive(Debug, Clone)]
pub struct Plan {
    source: (u32, u32),
    extended_width: u32,
    out: (usize, usize),
    columns: Taps,
    rows: Taps,
    /// One panorama turn in output columns: the blur and the cut-outs repeat with it.
    period: f64,
    blur: Blur,
    augmentation: Augmentation,
}

impl Plan {
    /// A plan for `width`×`height` sources under `config` and `augmentation`; an empty source
    /// or output size is an error.
    pub fn new(
        config: &ClipConfig,
        width: u32,
        height: u32,
        augmentation: Augmentation,
    ) -> Result<Self> {
        let (out_h, out_w) = (config.input_height, config.input_width);
        if width == 0 || height == 0 || out_h == 0 || out_w == 0 {
            let m = format!("cannot resample {width}x{height} images to {out_w}x{out_h}");
            return Err(DataError::invalid("clip pipeline", m));
        }
        if !(augmentation.zoom.is_finite() && augmentation.zoom > 0.0) {
            let m = format!("zoom {} is not a positive number", augmentation.zoom);
            return Err(DataError::invalid("clip pipeline", m));
        }
        let extended_width = extended_width(config, width);
        let columns = resampling(f64::from(extended_width), 0.0, out_w, |j| {
            augmentation.source_column(j, width)
        });
        let (first_row, row_count) = augmentation.row_window(height);
        let rows = resampling(row_count, first_row, out_h, |j| {
            j.clamp(0, i64::from(height) - 1) as u32
        });
        let period = out_w as f64 * f64::from(width) / f64::from(extended_width);
        Ok(Self {
            source: (width, height),
            extended_width,
            out: (out_h, out_w),
            columns,
            rows,
            period,
            blur: Blur::new(&augmentation, (out_h, out_w), period),
            augmentation,
        })
    }

    /// Width of the panorama after the 360° extension.
    pub fn extended_width(&self) -> u32 {
        self.extended_width
    }

    /// Resamples `image` into a normalised CHW buffer, with the sensor noise of frame 0; an
    /// image of another size than the plan's is an error.
    pub fn image(&self, image: &RgbImage) -> Result<Vec<f32>> {
        self.frame_image(image, 0)
    }

    /// Resamples `image`, frame `frame` of its clip, into a normalised CHW buffer: `frame`
    /// chooses the sensor noise, so each frame has its own and building a frame again gives
    /// the same values. An image of another size than the plan's is an error.
    pub fn frame_image(&self, image: &RgbImage, frame: u64) -> Result<Vec<f32>> {
        let (w, h) = self.source;
        if image.dimensions() != (w, h) {
            let m = format!(
                "image is {}x{}, the plan is for {w}x{h}",
                image.width(),
                image.height()
            );
            return Err(DataError::invalid("clip pipeline", m));
        }
        let reencoded = match self.augmentation.jpeg_quality {
            Some(quality) => Some(reencode(image, quality)?),
            None => None,
        };
        let image = reencoded.as_ref().unwrap_or(image);
        let (out_h, out_w) = self.out;
        let plane = out_h * out_w;
        let mut out = vec![0f32; 3 * plane];
        let norm = self.normaliser();
        if !self.augmentation.has_image_effects() {
            let (red, rest) = out.split_at_mut(plane);
            let (green, blue) = rest.split_at_mut(plane);
            self.resample(image, |oy, line| {
                let at = oy * out_w;
                let planes = red[at..at + out_w]
                    .iter_mut()
                    .zip(&mut green[at..at + out_w])
                    .zip(&mut blue[at..at + out_w]);
                for (((r, g), b), px) in planes.zip(line) {
                    [*r, *g, *b] = norm.apply(*px);
                }
            });
            return Ok(out);
        }
        let mut pixels = vec![[0f32; 3]; plane];
        self.resample(image, |oy, line| {
            pixels[oy * out_w..(oy + 1) * out_w].copy_from_slice(line);
        });
        if self.blur.is_active() {
            self.blur.apply(&mut pixels, out_w);
        }
        let mut noise = Noise::of_frame(&self.augmentation, frame);
        for (i, px) in pixels.into_iter().enumerate() {
            let rgb = norm.colour(px);
            let rgb = noise.as_mut().map_or(rgb, |n| n.add(rgb));
            let [r, g, b] = norm.normalise(rgb);
            [out[i], out[plane + i], out[2 * plane + i]] = [r, g, b];
        }
        for cut in self.augmentation.cutouts.iter().flatten() {
            let fill = norm.normalise(cut.colour.map(f32::from));
            cut.paint(&mut out, self.out, self.period, fill);
        }
        Ok(out)
    }

    /// The geometry pass: each output row of `image` (0–255, before any colour change), in
    /// order, to `emit`.
    fn resample(&self, image: &RgbImage, mut emit: impl FnMut(usize, &[[f32; 3]])) {
        let (w, h) = self.source;
        let out_w = self.out.1;
        let source_rows: Vec<&[[u8; 3]]> = image
            .as_raw()
            .chunks_exact(w as usize * 3)
            .map(|row| row.as_chunks::<3>().0)
            .collect();
        let resample_row = |r: usize, dst: &mut [[f32; 3]]| {
            let pixels = source_rows[r];
            self.columns.apply(dst, |c| pixels[c].map(f32::from));
        };
        let mut line = vec![[0f32; 3]; out_w];
        if let Some(picks) = self.rows.single_sources() {
            // No vertical filtering (e.g. the paper preset's unscaled height): one pass per row.
            for (oy, r) in picks.enumerate() {
                resample_row(r, &mut line);
                emit(oy, &line);
            }
            return;
        }
        // Horizontal pass over every source row, then the vertical filter.
        let mut rows = vec![[0f32; 3]; h as usize * out_w];
        for (r, dst) in rows.chunks_exact_mut(out_w).enumerate() {
            resample_row(r, dst);
        }
        for oy in 0..self.out.0 {
            self.rows.filter_row(oy, &rows, &mut line);
            emit(oy, &line);
        }
    }

    fn normaliser(&self) -> Normaliser {
        let a = &self.augmentation;
        let jitter = !(a.brightness == 1.0 && a.contrast == 1.0 && a.saturation == 1.0);
        Normaliser {
            jitter,
            saturation: a.saturation,
            // Contrast about mid-grey, then brightness: v ↦ ((v − 128)·c + 128)·b.
            gain: a.contrast * a.brightness,
            offset: 128.0 * (1.0 - a.contrast) * a.brightness,
            scale: IMAGENET_STD.map(|s| 1.0 / s),
            shift: [0, 1, 2].map(|c| -IMAGENET_MEAN[c] / IMAGENET_STD[c]),
        }
    }

    /// Targets of `annotations`: each box augmented, then its pieces in the extended image
    /// (the box itself, its repeat shifted by ±W where that lands in view), clipped to the
    /// image; pieces narrower than `min_piece_width` source pixels, and boxes the vertical
    /// zoom moves out of the image, are left out.
    pub fn targets(&self, annotations: &[Annotation], config: &ClipConfig) -> Vec<Target> {
        let (w, h) = (f64::from(self.source.0), f64::from(self.source.1));
        let we = f64::from(self.extended_width);
        let zoomed = |y: f64| self.augmentation.zoomed_row(y, self.source.1);
        let mut out = Vec::new();
        for a in annotations
            .iter()
            .filter(|a| a.visibility >= config.min_visibility)
        {
            let b = self.augmentation.apply_to_box(a.bbox, self.source.0);
            let (top, bottom) = (zoomed(b.y).max(0.0), zoomed(b.bottom()).min(h));
            if bottom <= top {
                continue;
            }
            for shift in [0.0, -w, w] {
                let (left, right) = ((b.x + shift).max(0.0), (b.right() + shift).min(we));
                if right - left < config.min_piece_width {
                    continue;
                }
                let piece = BBox::new(left, top, right - left, bottom - top);
                out.push(Target {
                    id: a.id,
                    cxcywh: piece.to_cxcywh(we, h),
                    visibility: a.visibility,
                    is_clone: shift != 0.0,
                });
            }
        }
        out
    }
}

/// Width after the extension: `W + round(W · extend_fraction)`.
pub fn extended_width(config: &ClipConfig, width: u32) -> u32 {
    width + (f64::from(width) * config.extend_fraction).round() as u32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clip::Cutout;
    use image::Rgb;

    fn config(h: usize, w: usize, fraction: f64) -> ClipConfig {
        ClipConfig {
            input_height: h,
            input_width: w,
            extend_fraction: fraction,
            min_piece_width: 1.0,
            ..ClipConfig::small()
        }
    }

    fn ann(x: f64, w: f64) -> Annotation {
        Annotation {
            id: 9,
            bbox: BBox::new(x, 2.0, w, 4.0),
            visibility: 1.0,
        }
    }

    #[test]
    fn identity_plan_normalises_exactly() {
        let c = config(4, 8, 0.0);
        let mut img = RgbImage::new(8, 4);
        img.put_pixel(3, 1, Rgb([255, 0, 10]));
        let out = Plan::new(&c, 8, 4, Augmentation::IDENTITY)
            .unwrap()
            .image(&img)
            .unwrap();
        assert_eq!(out.len(), 3 * 4 * 8);
        let at = |ch: usize, y: usize, x: usize| out[ch * 32 + y * 8 + x];
        assert!((at(0, 1, 3) - (255.0 - IMAGENET_MEAN[0]) / IMAGENET_STD[0]).abs() < 1e-5);
        assert!((at(2, 1, 3) - (10.0 - IMAGENET_MEAN[2]) / IMAGENET_STD[2]).abs() < 1e-5);
        assert!((at(1, 0, 0) - (0.0 - IMAGENET_MEAN[1]) / IMAGENET_STD[1]).abs() < 1e-5);
    }

    #[test]
    fn extension_copies_the_leftmost_columns() {
        // 8 wide + 25% = 10 columns, no resize: columns 8 and 9 repeat columns 0 and 1.
        let c = config(2, 10, 0.25);
        let img = RgbImage::from_fn(8, 2, |x, _| Rgb([x as u8 * 20, 0, 0]));
        let plan = Plan::new(&c, 8, 2, Augmentation::IDENTITY).unwrap();
        assert_eq!(plan.extended_width(), 10);
        let out = plan.image(&img).unwrap();
        let red = |x: usize| out[x] * IMAGENET_STD[0] + IMAGENET_MEAN[0];
        for (x, want) in [(0, 0.0), (7, 140.0), (8, 0.0), (9, 20.0)] {
            assert!((red(x) - want).abs() < 1e-3, "column {x}: {}", red(x));
        }
    }

    #[test]
    fn seam_box_yields_two_pieces_with_one_id() {
        // Source 100 wide, extended to 110. A box from 95 to 105 (crossing the seam).
        let c = config(10, 110, 0.1);
        let plan = Plan::new(&c, 100, 10, Augmentation::IDENTITY).unwrap();
        let t = plan.targets(&[ann(95.0, 10.0)], &c);
        assert_eq!(t.len(), 2, "{t:?}");
        assert!(t.iter().all(|t| t.id == 9));
        let px = |t: &Target| {
            (
                t.cxcywh[0] * 110.0 - t.cxcywh[2] * 55.0,
                t.cxcywh[2] * 110.0,
            )
        };
        let (orig, clone) = (
            t.iter().find(|t| !t.is_clone).unwrap(),
            t.iter().find(|t| t.is_clone).unwrap(),
        );
        assert!((px(orig).0 - 95.0).abs() < 1e-4 && (px(orig).1 - 10.0).abs() < 1e-4);
        assert!((px(clone).0 - 0.0).abs() < 1e-4 && (px(clone).1 - 5.0).abs() < 1e-4);
        // A box inside the leftmost columns is repeated in the extension.
        let t = plan.targets(&[ann(2.0, 4.0)], &c);
        assert_eq!(t.len(), 2);
        let clone = t.iter().find(|t| t.is_clone).unwrap();
        assert!((px(clone).0 - 102.0).abs() < 1e-4 && (px(clone).1 - 4.0).abs() < 1e-4);
        // A box far from the seam stays single.
        assert_eq!(plan.targets(&[ann(40.0, 4.0)], &c).len(), 1);
    }

    /// A red object crossing the seam, rows 2–6 of a 64×16 panorama: under `aug`, after the
    /// extension and resize, its pixels lie inside the target boxes.
    fn assert_object_inside_targets(aug: Augmentation) {
        let (w, h) = (64u32, 16u32);
        let object = ann(58.0, 10.0);
        let img = RgbImage::from_fn(w, h, |x, y| {
            let inside = !(4..58).contains(&x) && (2..6).contains(&y);
            if inside {
                Rgb([255, 0, 0])
            } else {
                Rgb([0, 0, 255])
            }
        });
        let c = config(16, 36, 0.125);
        let plan = Plan::new(&c, w, h, aug).unwrap();
        let out = plan.image(&img).unwrap();
        let targets = plan.targets(&[object], &c);
        let (ow, oh) = (36usize, 16usize);
        for y in 0..oh {
            for x in 0..ow {
                let r = out[y * ow + x] * IMAGENET_STD[0] + IMAGENET_MEAN[0];
                let inside = targets.iter().any(|t| {
                    let (cx, cy, tw, th) = (
                        t.cxcywh[0] * ow as f32,
                        t.cxcywh[1] * oh as f32,
                        t.cxcywh[2] * ow as f32,
                        t.cxcywh[3] * oh as f32,
                    );
                    let (fx, fy) = (x as f32 + 0.5, y as f32 + 0.5);
                    (fx - cx).abs() <= 0.5 * tw + 1.0 && (fy - cy).abs() <= 0.5 * th + 0.5
                });
                assert!(
                    r < 40.0 || inside,
                    "{aug:?}: red at ({x},{y}) outside {targets:?}"
                );
            }
        }
    }

    #[test]
    fn augmented_targets_cover_the_object() {
        // After roll, flip, extension and resize the object's pixels lie inside the target
        // boxes.
        for aug in [
            Augmentation::IDENTITY,
            Augmentation {
                roll: 20.0 / 64.0,
                ..Augmentation::IDENTITY
            },
            Augmentation {
                roll: 5.0 / 64.0,
                flip: true,
                ..Augmentation::IDENTITY
            },
        ] {
            assert_object_inside_targets(aug);
        }
    }

    #[test]
    fn colour_jitter_scales_about_mid_grey() {
        let c = config(1, 1, 0.0);
        let grey = RgbImage::from_pixel(1, 1, Rgb([100, 100, 100]));
        let value = |aug: Augmentation| {
            let out = Plan::new(&c, 1, 1, aug).unwrap().image(&grey).unwrap();
            out[0] * IMAGENET_STD[0] + IMAGENET_MEAN[0]
        };
        let brighter = value(Augmentation {
            brightness: 1.2,
            ..Augmentation::IDENTITY
        });
        assert!((brighter - 120.0).abs() < 1e-3, "{brighter}");
        let flatter = value(Augmentation {
            contrast: 0.5,
            ..Augmentation::IDENTITY
        });
        assert!((flatter - 114.0).abs() < 1e-3, "{flatter}");
        let grey_stays = value(Augmentation {
            saturation: 0.0,
            ..Augmentation::IDENTITY
        });
        assert!((grey_stays - 100.0).abs() < 1e-3, "{grey_stays}");
    }

    #[test]
    fn size_mismatches_are_errors() {
        let c = config(4, 8, 0.0);
        assert!(Plan::new(&c, 0, 4, Augmentation::IDENTITY).is_err());
        let flat = Augmentation {
            zoom: 0.0,
            ..Augmentation::IDENTITY
        };
        assert!(
            Plan::new(&c, 8, 4, flat)
                .unwrap_err()
                .to_string()
                .contains("zoom")
        );
        let plan = Plan::new(&c, 8, 4, Augmentation::IDENTITY).unwrap();
        assert!(
            plan.image(&RgbImage::new(9, 4))
                .unwrap_err()
                .to_string()
                .contains("9x4")
        );
    }

    #[test]
    fn vertical_downscaling_averages() {
        let c = config(2, 3, 0.0);
        let img = RgbImage::from_fn(3, 4, |_, y| {
            if y % 2 == 0 {
                Rgb([200, 200, 200])
            } else {
                Rgb([0, 0, 0])
            }
        });
        let out = Plan::new(&c, 3, 4, Augmentation::IDENTITY)
            .unwrap()
            .image(&img)
            .unwrap();
        for v in &out[..6] {
            let v = v * IMAGENET_STD[0] + IMAGENET_MEAN[0];
            assert!((v - 100.0).abs() < 30.0, "{v}");
        }
    }

    #[test]
    fn downscaling_averages() {
        let c = config(1, 2, 0.0);
        let img = RgbImage::from_fn(8, 1, |x, _| {
            if x % 2 == 0 {
                Rgb([200, 200, 200])
            } else {
                Rgb([0, 0, 0])
            }
        });
        let out = Plan::new(&c, 8, 1, Augmentation::IDENTITY)
            .unwrap()
            .image(&img)
            .unwrap();
        let v = out[0] * IMAGENET_STD[0] + IMAGENET_MEAN[0];
        assert!((v - 100.0).abs() < 15.0, "{v}");
    }

    #[test]
    fn low_visibility_boxes_are_filtered() {
        let c = ClipConfig {
            min_visibility: 0.5,
            ..config(10, 100, 0.0)
        };
        let plan = Plan::new(&c, 100, 10, Augmentation::IDENTITY).unwrap();
        let hidden = Annotation {
            visibility: 0.2,
            ..ann(40.0, 4.0)
        };
        assert!(plan.targets(&[hidden], &c).is_empty());
    }

    #[test]
    fn box_augmentation_round_trips() {
        let a = Augmentation {
            roll: 0.3,
            flip: true,
            ..Augmentation::IDENTITY
        };
        assert_eq!(a.roll_columns(100), 30);
        let b = a.apply_to_box(BBox::new(10.0, 0.0, 5.0, 1.0), 100);
        // Mirror: 100 − 10 − 5 = 85, then roll 30 → 55.
        assert!((b.x - 55.0).abs() < 1e-12 && b.w == 5.0);
    }

    /// `out` (normalised CHW) back on the 0–255 scale.
    fn to_255(out: &[f32], plane: usize) -> Vec<f32> {
        out.iter()
            .enumerate()
            .map(|(i, v)| v * IMAGENET_STD[i / plane] + IMAGENET_MEAN[i / plane])
            .collect()
    }

    /// A grey panorama with a brighter stripe, 64×16.
    fn striped() -> RgbImage {
        RgbImage::from_fn(64, 16, |x, y| {
            if (20..30).contains(&x) || y == 9 {
                Rgb([200, 180, 40])
            } else {
                Rgb([90, 100, 110])
            }
        })
    }

    #[test]
    fn vertical_zoom_maps_boxes_through_the_same_rows() {
        // 40 rows; zoom 2 at the middle shows rows 10..30 over the full height.
        let c = config(20, 100, 0.0);
        let zoom_in = Augmentation {
            zoom: 2.0,
            zoom_offset: 0.5,
            ..Augmentation::IDENTITY
        };
        let plan = Plan::new(&c, 100, 40, zoom_in).unwrap();
        let rows = |y: f64, h: f64| {
            let a = Annotation {
                id: 1,
                bbox: BBox::new(40.0, y, 5.0, h),
                visibility: 0.7,
            };
            plan.targets(&[a], &c)
                .iter()
                .map(|t| {
                    (
                        t.cxcywh[1] - 0.5 * t.cxcywh[3],
                        t.cxcywh[1] + 0.5 * t.cxcywh[3],
                    )
                })
                .collect::<Vec<_>>()
        };
        let close = |got: Vec<(f32, f32)>, want: (f32, f32)| {
            assert_eq!(got.len(), 1, "{got:?}");
            assert!((got[0].0 - want.0).abs() < 1e-6 && (got[0].1 - want.1).abs() < 1e-6);
        };
        close(rows(10.0, 10.0), (0.0, 0.5));
        close(rows(25.0, 10.0), (0.75, 1.0)); // clipped at the bottom
        assert!(rows(32.0, 6.0).is_empty(), "below the rows shown");
        assert!(rows(2.0, 6.0).is_empty(), "above the rows shown");
        let in_view = Annotation {
            bbox: BBox::new(40.0, 12.0, 5.0, 4.0),
            ..ann(0.0, 0.0)
        };
        let t = plan.targets(&[in_view], &c);
        assert_eq!(
            (t[0].visibility, t[0].cxcywh[0]),
            (1.0, 0.425),
            "x untouched"
        );
        // Zoom 0.8 from the top: 50 rows, so row y lands at 0.8·y and the bottom is padded.
        let zoom_out = Augmentation {
            zoom: 0.8,
            ..Augmentation::IDENTITY
        };
        let plan = Plan::new(&c, 100, 40, zoom_out).unwrap();
        let t = plan.targets(&[ann(40.0, 5.0)], &c);
        let (cy, th) = (t[0].cxcywh[1], t[0].cxcywh[3]);
        assert!((cy - 0.8 * 4.0 / 40.0).abs() < 1e-6 && (th - 0.8 * 4.0 / 40.0).abs() < 1e-6);
    }

    #[test]
    fn zoomed_targets_cover_the_object() {
        for aug in [
            Augmentation {
                zoom: 1.3,
                ..Augmentation::IDENTITY
            },
            Augmentation {
                zoom: 1.25,
                zoom_offset: 0.3,
                roll: 20.0 / 64.0,
                flip: true,
                ..Augmentation::IDENTITY
            },
            Augmentation {
                zoom: 0.8,
                zoom_offset: 1.0,
                roll: 5.0 / 64.0,
                ..Augmentation::IDENTITY
            },
        ] {
            assert_object_inside_targets(aug);
        }
    }

    #[test]
    fn the_whole_image_path_matches_the_one_pass_path() {
        // An empty cut-out sends the frame through the path for blur, noise and cut-out without
        // changing anything: the values must be the one-pass path's, bit for bit.
        let c = config(12, 40, 0.125);
        let light = Augmentation {
            roll: 0.3,
            flip: true,
            brightness: 1.1,
            contrast: 0.9,
            saturation: 1.2,
            ..Augmentation::IDENTITY
        };
        let mut empty = light;
        empty.cutouts[0] = Some(Cutout {
            x: 0.5,
            y: 0.5,
            w: 0.0,
            h: 0.0,
            colour: [0; 3],
        });
        let image = striped();
        let one_pass = Plan::new(&c, 64, 16, light).unwrap().image(&image).unwrap();
        let whole = Plan::new(&c, 64, 16, empty).unwrap().image(&image).unwrap();
        assert_eq!(one_pass, whole);
    }

    #[test]
    fn blur_in_the_plan_spreads_a_point_and_keeps_its_intensity() {
        let c = config(16, 32, 0.0);
        let mut image = RgbImage::new(32, 16);
        image.put_pixel(12, 8, Rgb([255, 255, 255]));
        let total = |aug: Augmentation| {
            let out = Plan::new(&c, 32, 16, aug).unwrap().image(&image).unwrap();
            let red = to_255(&out[..16 * 32], 16 * 32);
            (red.iter().sum::<f32>(), red[8 * 32 + 12])
        };
        let (sharp, peak) = total(Augmentation::IDENTITY);
        let (blurred, spread) = total(Augmentation {
            blur_sigma: 1.0,
            motion_blur: 3.0,
            ..Augmentation::IDENTITY
        });
        assert!(
            (sharp - 255.0).abs() < 0.1 && (blurred - sharp).abs() < 0.5,
            "{blurred}"
        );
        assert!(peak > 254.0 && spread < 0.5 * peak, "{spread}");
    }

    #[test]
    fn noise_has_its_spread_differs_per_frame_and_repeats() {
        let c = config(32, 64, 0.0);
        let grey = RgbImage::from_pixel(64, 32, Rgb([100, 120, 140]));
        let noisy = Augmentation {
            noise_sigma: 6.0,
            noise_seed: 42,
            ..Augmentation::IDENTITY
        };
        let plan = Plan::new(&c, 64, 32, noisy).unwrap();
        let plane = 32 * 64;
        let clean = to_255(
            &Plan::new(&c, 64, 32, Augmentation::IDENTITY)
                .unwrap()
                .image(&grey)
                .unwrap(),
            plane,
        );
        let frame3 = to_255(&plan.frame_image(&grey, 3).unwrap(), plane);
        let d: Vec<f64> = frame3
            .iter()
            .zip(&clean)
            .map(|(a, b)| f64::from(a - b))
            .collect();
        let mean = d.iter().sum::<f64>() / d.len() as f64;
        let std = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / d.len() as f64).sqrt();
        assert!(
            mean.abs() < 0.3 && (std - 6.0).abs() < 0.3,
            "mean {mean}, std {std}"
        );
        assert_eq!(
            plan.frame_image(&grey, 3).unwrap(),
            plan.frame_image(&grey, 3).unwrap()
        );
        assert_ne!(
            plan.frame_image(&grey, 3).unwrap(),
            plan.frame_image(&grey, 4).unwrap()
        );
    }

    #[test]
    fn jpeg_reencoding_changes_the_input_but_not_its_mean_colour() {
        let c = config(16, 64, 0.0);
        let image = striped();
        let jpeg = Augmentation {
            jpeg_quality: Some(30),
            ..Augmentation::IDENTITY
        };
        let plane = 16 * 64;
        let clean = to_255(
            &Plan::new(&c, 64, 16, Augmentation::IDENTITY)
                .unwrap()
                .image(&image)
                .unwrap(),
            plane,
        );
        let coded = to_255(
            &Plan::new(&c, 64, 16, jpeg).unwrap().image(&image).unwrap(),
            plane,
        );
        assert!(clean.iter().zip(&coded).any(|(a, b)| (a - b).abs() > 5.0));
        for ch in 0..3 {
            let mean =
                |v: &[f32]| v[ch * plane..(ch + 1) * plane].iter().sum::<f32>() / plane as f32;
            assert!((mean(&clean) - mean(&coded)).abs() < 3.0, "channel {ch}");
        }
    }

    #[test]
    fn cutout_paints_only_its_rectangle_and_keeps_the_targets() {
        let c = config(16, 72, 0.125);
        let image = striped();
        let mut cut = Augmentation::IDENTITY;
        cut.cutouts[0] = Some(Cutout {
            x: 0.25,
            y: 0.25,
            w: 0.25,
            h: 0.5,
            colour: [10, 200, 30],
        });
        let (plain, covered) = (
            Plan::new(&c, 64, 16, Augmentation::IDENTITY).unwrap(),
            Plan::new(&c, 64, 16, cut).unwrap(),
        );
        let objects = [ann(10.0, 30.0), ann(60.0, 8.0)];
        assert_eq!(plain.targets(&objects, &c), covered.targets(&objects, &c));
        let plane = 16 * 72;
        let before = to_255(&plain.image(&image).unwrap(), plane);
        let after = to_255(&covered.image(&image).unwrap(), plane);
        // The panorama is 64 of the 72 output columns: the rectangle is columns 16..32 and
        // rows 4..12.
        for ch in 0..3 {
            for y in 0..16 {
                for x in 0..72 {
                    let i = ch * plane + y * 72 + x;
                    if (4..12).contains(&y) && (16..32).contains(&x) {
                        let want = f32::from([10u8, 200, 30][ch]);
                        assert!((after[i] - want).abs() < 1e-3, "({x},{y}) {}", after[i]);
                    } else {
                        assert_eq!(after[i], before[i], "({x},{y}) outside the rectangle");
                    }
                }
            }
        }
    }
}
