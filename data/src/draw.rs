//! Drawing on equirectangular frames, for data-set previews and tracking visualisations: box
//! outlines, filled shapes and text in an 8×8 bitmap font, in a colour fixed by identity.
//!
//! One clipping rule for everything: x wraps around the 0/360° seam, so a box (or a label)
//! crossing it is drawn on both sides, and y outside the image is clipped.

use std::io::Cursor;
use std::path::Path;

use font8x8::UnicodeFonts;
use image::{ImageFormat, Rgb, RgbImage};

use crate::durable::write_atomic;
use crate::error::{DataError, Result};
use crate::geometry::BBox;
use crate::rng::mix64;

/// Glyph size of the bitmap font, in pixels at scale 1.
pub const GLYPH: i64 = 8;
/// Colour of the glyphs on a label plate, and of the shadow under plain text.
pub const INK: Rgb<u8> = Rgb([0, 0, 0]);

/// A bright colour for identity `id`, the same in every frame.
pub fn id_colour(id: u64) -> Rgb<u8> {
    let h = mix64(id);
    let c = |shift: u32| 80 + ((h >> shift) & 0xFF) as u8 % 176;
    Rgb([c(0), c(8), c(16)])
}

/// The inclusive pixel corners of `b`: the rounded top-left corner and the last pixel inside
/// the rounded bottom-right one (at least one pixel each way).
pub fn pixel_corners(b: &BBox) -> ((i64, i64), (i64, i64)) {
    let (x0, y0) = (b.x.round() as i64, b.y.round() as i64);
    let x1 = (b.right().round() as i64 - 1).max(x0);
    let y1 = (b.bottom().round() as i64 - 1).max(y0);
    ((x0, y0), (x1, y1))
}

/// The outline of `b`, `thickness` pixels wide inwards.
pub fn draw_box(image: &mut RgbImage, b: &BBox, thickness: i64, colour: Rgb<u8>) {
    let ((x0, y0), (x1, y1)) = pixel_corners(b);
    for t in 0..thickness {
        outline(image, (x0 + t, y0 + t), (x1 - t, y1 - t), colour);
    }
}

/// Rectangle outline between corners `a` and `b` (inclusive).
pub fn outline(image: &mut RgbImage, a: (i64, i64), b: (i64, i64), colour: Rgb<u8>) {
    for x in a.0..=b.0 {
        put(image, x, a.1, colour);
        put(image, x, b.1, colour);
    }
    for y in a.1..=b.1 {
        put(image, a.0, y, colour);
        put(image, b.0, y, colour);
    }
}

/// Filled rectangle between corners `a` and `b` (inclusive).
pub(crate) fn fill_rect(image: &mut RgbImage, a: (i64, i64), b: (i64, i64), colour: Rgb<u8>) {
    for y in a.1..=b.1 {
        for x in a.0..=b.0 {
            put(image, x, y, colour);
        }
    }
}

/// Filled disc of radius `r` centred at `(cx, cy)`.
pub fn fill_disc(image: &mut RgbImage, cx: i64, cy: i64, r: i64, colour: Rgb<u8>) {
    for dy in -r..=r {
        for dx in (-r..=r).filter(|dx| dx * dx + dy * dy <= r * r) {
            put(image, cx + dx, cy + dy, colour);
        }
    }
}

/// Writes `text` in `colour` with a one-pixel [`INK`] shadow, top-left at `(x, y)`, so that it
/// reads on any background.
pub(crate) fn draw_text(image: &mut RgbImage, x: i64, y: i64, text: &str, colour: Rgb<u8>) {
    for_each_glyph_pixel(text, |gx, gy| {
        put(image, x + gx + 1, y + gy + 1, INK);
        put(image, x + gx, y + gy, colour);
    });
}

/// Writes `text` in [`INK`] glyphs on a plate of `colour`, top-left at `(x, y)`, each font
/// pixel `scale × scale` image pixels, with a one-pixel margin.
pub fn draw_label(image: &mut RgbImage, x: i64, y: i64, text: &str, colour: Rgb<u8>, scale: i64) {
    let chars = text.chars().count() as i64;
    let far = (x + chars * GLYPH * scale + 1, y + GLYPH * scale + 1);
    fill_rect(image, (x, y), far, colour);
    for_each_glyph_pixel(text, |gx, gy| {
        let (px, py) = (x + 1 + gx * scale, y + 1 + gy * scale);
        fill_rect(image, (px, py), (px + scale - 1, py + scale - 1), INK);
    });
}

/// Calls `f` with the offset, in font pixels from the text's top-left corner, of every set
/// pixel of `text`'s glyphs; characters outside the font are skipped.
fn for_each_glyph_pixel(text: &str, mut f: impl FnMut(i64, i64)) {
    for (k, ch) in (0i64..).zip(text.chars()) {
        let Some(glyph) = font8x8::BASIC_FONTS.get(ch) else {
            continue;
        };
        for (row, bits) in (0i64..).zip(glyph) {
            for col in (0..GLYPH).filter(|c| bits & (1 << c) != 0) {
                f(k * GLYPH + col, row);
            }
        }
    }
}

/// Encodes a drawing as PNG and writes it atomically to `path`, creating the parent folders.
pub fn write_png(path: &Path, image: &RgbImage) -> Result<()> {
    let mut bytes = Cursor::new(Vec::new());
    image
        .write_to(&mut bytes, ImageFormat::Png)
        .map_err(|e| DataError::invalid(path, format!("cannot encode PNG: {e}")))?;
    write_atomic(path, bytes.get_ref())
}

/// Sets one pixel: x wraps around the panorama, y outside the image is clipped.
pub(crate) fn put(image: &mut RgbImage, x: i64, y: i64, colour: Rgb<u8>) {
    let (w, h) = (i64::from(image.width()), i64::from(image.height()));
    if w > 0 && (0..h).contains(&y) {
        image.put_pixel(x.rem_euclid(w) as u32, y as u32, colour);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BLACK: Rgb<u8> = Rgb([0, 0, 0]);

    #[test]
    fn boxes_crossing_either_side_of_the_seam_are_drawn_on_both_sides() {
        let red = Rgb([255, 0, 0]);
        // Past the right edge, and the same box given with a negative x.
        for x in [90.0, -10.0] {
            let mut img = RgbImage::new(100, 40);
            draw_box(&mut img, &BBox::new(x, 10.0, 20.0, 20.0), 1, red);
            assert_eq!(
                *img.get_pixel(95, 29),
                red,
                "x {x}: right piece, bottom edge"
            );
            assert_eq!(*img.get_pixel(5, 29), red, "x {x}: left piece, bottom edge");
            assert_eq!(*img.get_pixel(9, 20), red, "x {x}: left piece, right edge");
            assert_eq!(*img.get_pixel(90, 20), red, "x {x}: right piece, left edge");
            assert_eq!(*img.get_pixel(50, 29), BLACK, "x {x}");
        }
    }

    #[test]
    fn rows_outside_the_image_are_clipped() {
        let red = Rgb([255, 0, 0]);
        let mut img = RgbImage::new(20, 10);
        draw_box(&mut img, &BBox::new(2.0, -5.0, 6.0, 30.0), 1, red);
        // Only the two side edges are inside; the top and bottom edges are cut off, not wrapped.
        let lit: Vec<(u32, u32)> = img
            .enumerate_pixels()
            .filter(|(_, _, p)| **p == red)
            .map(|(x, y, _)| (x, y))
            .collect();
        assert_eq!(lit.len(), 2 * 10);
        assert!(lit.iter().all(|&(x, _)| x == 2 || x == 7), "{lit:?}");
        fill_disc(&mut img, 0, 0, 1, red);
        assert_eq!(*img.get_pixel(19, 0), red, "the disc wraps in x");
    }

    #[test]
    fn thick_outlines_grow_inwards() {
        let red = Rgb([255, 0, 0]);
        let mut img = RgbImage::new(40, 40);
        draw_box(&mut img, &BBox::new(10.0, 10.0, 10.0, 10.0), 2, red);
        for (x, y) in [(10, 10), (11, 11), (19, 19), (18, 15)] {
            assert_eq!(*img.get_pixel(x, y), red, "({x}, {y})");
        }
        assert_eq!(*img.get_pixel(12, 12), BLACK);
        assert_eq!(*img.get_pixel(9, 10), BLACK);
    }

    #[test]
    fn text_has_a_shadow_and_labels_a_plate() {
        let white = Rgb([255, 255, 255]);
        let grey = Rgb([128, 128, 128]);
        let mut img = RgbImage::from_pixel(40, 20, grey);
        draw_text(&mut img, 0, 0, "1", white);
        let bits: usize = font8x8::BASIC_FONTS
            .get('1')
            .unwrap()
            .iter()
            .map(|b| b.count_ones() as usize)
            .sum();
        let count = |img: &RgbImage, c: Rgb<u8>| img.pixels().filter(|p| **p == c).count();
        assert_eq!(count(&img, white), bits);
        assert!(count(&img, INK) > 0);
        let mut plate = RgbImage::from_pixel(40, 20, grey);
        draw_label(&mut plate, 0, 0, "1", white, 1);
        assert_eq!(count(&plate, INK), bits);
        assert_eq!(count(&plate, INK) + count(&plate, white), 10 * 10);
    }

    #[test]
    fn scale_two_doubles_the_glyphs() {
        let grey = Rgb([128, 128, 128]);
        let mut one = RgbImage::from_pixel(100, 40, grey);
        let mut two = one.clone();
        let red = Rgb([255, 0, 0]);
        draw_label(&mut one, 0, 0, "42", red, 1);
        draw_label(&mut two, 0, 0, "42", red, 2);
        let ink = |img: &RgbImage| img.pixels().filter(|p| **p == INK).count();
        assert!(ink(&one) > 0);
        assert_eq!(ink(&two), 4 * ink(&one));
        // The plate grows with the glyphs: 2 glyphs plus a 1-pixel margin on each side.
        let covered = |img: &RgbImage| img.pixels().filter(|p| **p != grey).count();
        assert_eq!(covered(&one), 18 * 10);
        assert_eq!(covered(&two), 34 * 18);
    }

    #[test]
    fn identity_colours_are_bright_and_stable() {
        assert_eq!(id_colour(3), id_colour(3));
        assert_ne!(id_colour(3), id_colour(4));
        assert!(id_colour(3).0.iter().all(|&c| c >= 80));
    }
}
