//! Contact sheets: a few frames of a sequence stacked vertically with their ground truth drawn
//! (one colour per identity, the id written at the box), so a person can check a data set.

use std::path::Path;

use image::{Rgb, RgbImage};

use crate::dataset::Warnings;
use crate::draw::{GLYPH, draw_box, draw_text, id_colour, pixel_corners, write_png};
use crate::error::{DataError, Result};
use crate::sequence::{Annotation, Sequence};

/// Rows of background between stacked frames.
const GAP: u32 = 4;

/// Indices of `count` frames spread evenly over a sequence of `len` frames.
pub(crate) fn spread_frames(len: usize, count: usize) -> Vec<usize> {
    let count = count.min(len);
    if count <= 1 {
        return if len > 0 { vec![0] } else { Vec::new() };
    }
    (0..count).map(|k| k * (len - 1) / (count - 1)).collect()
}

/// The frames `indices` of `sequence`, stacked top to bottom, with their annotations drawn.
/// A frame that cannot be loaded ([`Sequence::load_frame`]) is an error naming it or, with
/// `skip_bad_frames`, left off the sheet and counted in the returned [`Warnings`].
pub(crate) fn contact_sheet(
    sequence: &Sequence,
    indices: &[usize],
    skip_bad_frames: bool,
) -> Result<(RgbImage, Warnings)> {
    let mut skipped = Warnings::default();
    let mut shown = Vec::with_capacity(indices.len());
    for &i in indices {
        let frame = sequence.frames.get(i).ok_or_else(|| {
            DataError::invalid(
                &sequence.name,
                format!("frame index {i} outside its {} frames", sequence.len()),
            )
        })?;
        match sequence.load_frame(frame) {
            Ok(image) => shown.push((frame, image)),
            Err(e) if skip_bad_frames => skipped.note(&e),
            Err(e) => return Err(e),
        }
    }
    let (w, h) = (sequence.width, sequence.height);
    let n = shown.len() as u32;
    if n == 0 {
        return Err(DataError::invalid(&sequence.name, "no frames to preview"));
    }
    let mut sheet = RgbImage::from_pixel(w, n * h + (n - 1) * GAP, Rgb([255, 255, 255]));
    for (k, (frame, mut image)) in shown.into_iter().enumerate() {
        for a in &frame.annotations {
            draw_annotation(&mut image, a);
        }
        let title = format!("{} #{}", sequence.name, frame.number);
        draw_text(&mut image, 2, 2, &fit(&title, w), Rgb([255, 255, 255]));
        image::imageops::replace(&mut sheet, &image, 0, i64::from(k as u32 * (h + GAP)));
    }
    Ok((sheet, skipped))
}

/// The leading characters of a title that fit, with their shadow, in a frame `width` pixels
/// wide from x = 2: the title labels the frame, so it is cut at the edge rather than wrapped
/// round the seam as the boxes are.
fn fit(title: &str, width: u32) -> String {
    let glyphs = (i64::from(width) - 3) / GLYPH;
    title.chars().take(glyphs.max(0) as usize).collect()
}

/// Writes a contact sheet of `count` evenly spread frames of `sequence` as PNG to `path`;
/// returns the frames left off it (see `contact_sheet`).
pub fn write_preview(
    sequence: &Sequence,
    count: usize,
    skip_bad_frames: bool,
    path: &Path,
) -> Result<Warnings> {
    let (sheet, skipped) = contact_sheet(
        sequence,
        &spread_frames(sequence.len(), count),
        skip_bad_frames,
    )?;
    write_png(path, &sheet)?;
    Ok(skipped)
}

/// Draws a box outline in its identity's colour and its id above it (below it when the box
/// touches the top), wrapping around the 0/360° seam ([`crate::draw`]).
pub(crate) fn draw_annotation(image: &mut RgbImage, a: &Annotation) {
    let colour = id_colour(a.id);
    draw_box(image, &a.bbox, 1, colour);
    let ((x0, y0), (_, y1)) = pixel_corners(&a.bbox);
    let ty = if y0 >= 10 { y0 - 9 } else { y1 + 2 };
    draw_text(image, x0, ty, &a.id.to_string(), colour);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::BBox;
    use crate::sequence::{Frame, ImageSource};
    use std::sync::Arc;

    #[test]
    fn spread_covers_ends() {
        assert_eq!(spread_frames(10, 3), vec![0, 4, 9]);
        assert_eq!(spread_frames(2, 5), vec![0, 1]);
        assert_eq!(spread_frames(5, 1), vec![0]);
        assert!(spread_frames(0, 3).is_empty());
    }

    #[test]
    fn seam_box_is_drawn_on_both_sides() {
        let mut img = RgbImage::new(100, 40);
        let a = Annotation {
            id: 3,
            bbox: BBox::new(90.0, 10.0, 20.0, 20.0),
            visibility: 1.0,
        };
        draw_annotation(&mut img, &a);
        let c = id_colour(3);
        assert_eq!(*img.get_pixel(95, 29), c, "right piece bottom edge");
        assert_eq!(*img.get_pixel(5, 29), c, "left piece bottom edge");
        assert_eq!(*img.get_pixel(9, 20), c, "left piece right edge");
        assert_ne!(*img.get_pixel(50, 29), c);
    }

    #[test]
    fn titles_are_cut_at_the_frame_edge() {
        assert_eq!(fit("synth-test-0000 #5", 128), "synth-test-0000");
        assert_eq!(fit("s #1", 128), "s #1");
        assert_eq!(fit("s #1", 2), "");
    }

    #[test]
    fn contact_sheet_stacks_frames() {
        let img = Arc::new(RgbImage::from_pixel(64, 16, Rgb([10, 10, 10])));
        let frames = (0..3)
            .map(|i| Frame {
                number: i + 1,
                timestamp: 0.0,
                image: ImageSource::Memory(img.clone()),
                annotations: vec![],
            })
            .collect();
        let seq = Sequence {
            name: "s".into(),
            width: 64,
            height: 16,
            frame_rate: 1.0,
            frames,
        };
        let (sheet, skipped) = contact_sheet(&seq, &[0, 2], false).unwrap();
        assert_eq!(sheet.dimensions(), (64, 2 * 16 + GAP));
        assert!(skipped.is_empty());
        assert!(
            contact_sheet(&seq, &[5], true)
                .unwrap_err()
                .to_string()
                .contains("outside")
        );
        assert!(contact_sheet(&seq, &[], false).is_err());
    }

    #[test]
    fn bad_frames_are_left_off_the_sheet_when_skipping() {
        let dir = tempfile::tempdir().unwrap();
        let good = dir.path().join("1.png");
        RgbImage::from_pixel(8, 4, Rgb([1, 2, 3]))
            .save(&good)
            .unwrap();
        let wrong_size = dir.path().join("2.png");
        RgbImage::new(4, 4).save(&wrong_size).unwrap();
        let empty = dir.path().join("3.jpg");
        std::fs::write(&empty, b"").unwrap();
        let frames = [good, wrong_size, empty, dir.path().join("4.jpg")]
            .into_iter()
            .zip(1..)
            .map(|(path, number)| Frame {
                number,
                timestamp: 0.0,
                image: ImageSource::Path(path),
                annotations: vec![],
            })
            .collect();
        let seq = Sequence {
            name: "s".into(),
            width: 8,
            height: 4,
            frame_rate: 1.0,
            frames,
        };
        let err = contact_sheet(&seq, &[0, 1], false).unwrap_err().to_string();
        assert!(err.contains("2.png") && err.contains("4x4"), "{err}");
        let (sheet, skipped) = contact_sheet(&seq, &[0, 1, 2, 3], true).unwrap();
        assert_eq!((sheet.dimensions(), skipped.skipped), ((8, 4), 3));
        assert!(contact_sheet(&seq, &[1, 2], true).is_err());
    }
}
