//! Contact sheets: a few frames of a sequence stacked vertically with their ground truth drawn
//! (one colour per identity, the id written at the box), so a person can check a data set.

use std::path::Path;

use font8x8::UnicodeFonts;
use image::{Rgb, RgbImage};

use crate::dataset::Warnings;
use crate::error::{DataError, Result};
use crate::rng::mix64;
use crate::sequence::{Annotation, Sequence};

/// Rows of background between stacked frames.
const GAP: u32 = 4;

/// Indices of `count` frames spread evenly over a sequence of `len` frames.
pub fn spread_frames(len: usize, count: usize) -> Vec<usize> {
    let count = count.min(len);
    if count <= 1 {
        return if len > 0 { vec![0] } else { Vec::new() };
    }
    (0..count).map(|k| k * (len - 1) / (count - 1)).collect()
}

/// The frames `indices` of `sequence`, stacked top to bottom, with their annotations drawn.
/// A frame that cannot be loaded ([`Sequence::load_frame`]) is an error naming it or, with
/// `skip_bad_frames`, left off the sheet and counted in the returned [`Warnings`].
pub fn contact_sheet(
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
        draw_text(
            &mut image,
            2,
            2,
            &format!("{} #{}", sequence.name, frame.number),
            Rgb([255, 255, 255]),
        );
        image::imageops::replace(&mut sheet, &image, 0, i64::from(k as u32 * (h + GAP)));
    }
    Ok((sheet, skipped))
}

/// Writes a contact sheet of `count` evenly spread frames of `sequence` as PNG to `path`;
/// returns the frames left off it (see [`contact_sheet`]).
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
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    }
    sheet
        .save(path)
        .map_err(|e| DataError::invalid(path, format!("cannot write PNG: {e}")))?;
    Ok(skipped)
}

/// A bright colour for identity `id`, the same in every frame.
pub fn id_colour(id: u64) -> Rgb<u8> {
    let h = mix64(id);
    let c = |shift: u32| 80 + ((h >> shift) & 0xFF) as u8 % 176;
    Rgb([c(0), c(8), c(16)])
}

/// Draws a box outline and its id. A box running past the right edge is drawn as two pieces,
/// the second continuing from the left edge.
pub fn draw_annotation(image: &mut RgbImage, a: &Annotation) {
    let colour = id_colour(a.id);
    let w = i64::from(image.width());
    let b = a.bbox;
    let (x0, y0) = (b.x.round() as i64, b.y.round() as i64);
    let (x1, y1) = (
        (b.right().round() as i64 - 1).max(x0),
        (b.bottom().round() as i64 - 1).max(y0),
    );
    for shift in [0, -w] {
        if x1 + shift >= 0 && x0 + shift < w {
            draw_rect(image, x0 + shift, y0, x1 + shift, y1, colour);
        }
    }
    let ty = if y0 >= 10 { y0 - 9 } else { y1 + 2 };
    draw_text(image, x0.clamp(0, w - 1), ty, &a.id.to_string(), colour);
}

/// Rectangle outline, clipped to the image (x may run off either side).
fn draw_rect(image: &mut RgbImage, x0: i64, y0: i64, x1: i64, y1: i64, colour: Rgb<u8>) {
    for x in x0..=x1 {
        put(image, x, y0, colour);
        put(image, x, y1, colour);
    }
    for y in y0..=y1 {
        put(image, x0, y, colour);
        put(image, x1, y, colour);
    }
}

fn put(image: &mut RgbImage, x: i64, y: i64, colour: Rgb<u8>) {
    if x >= 0 && y >= 0 && x < i64::from(image.width()) && y < i64::from(image.height()) {
        image.put_pixel(x as u32, y as u32, colour);
    }
}

/// Writes `text` with the 8×8 bitmap font, top-left at `(x, y)`, with a dark shadow so it reads
/// on any background.
pub fn draw_text(image: &mut RgbImage, x: i64, y: i64, text: &str, colour: Rgb<u8>) {
    for (k, ch) in text.chars().enumerate() {
        let Some(glyph) = font8x8::BASIC_FONTS.get(ch) else {
            continue;
        };
        let gx = x + 8 * k as i64;
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                if bits & (1 << col) != 0 {
                    put(image, gx + col + 1, y + row as i64 + 1, Rgb([0, 0, 0]));
                    put(image, gx + col, y + row as i64, colour);
                }
            }
        }
    }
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
