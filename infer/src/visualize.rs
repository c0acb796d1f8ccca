//! Tracking visualisation as in the paper's figures: each output track's box in a colour fixed
//! by its identity, the identity on a label plate in an 8×8 bitmap font, and the track's recent
//! trajectory as dots at the box bottom-centres (the feet) under it. Everything wraps around the
//! 0/360° seam, so a box crossing it is drawn on both sides. Frames are written as
//! `<out>/vis/<seq>/<frame:06>.png`.

use std::io::Cursor;
use std::path::{Path, PathBuf};

use font8x8::UnicodeFonts;
use image::{ImageFormat, Rgb, RgbImage};
use omnitrack_data::BBox;
use omnitrack_data::durable::write_atomic;
use omnitrack_data::preview::id_colour;

use crate::error::{InferError, Result};
use crate::pipeline::FrameEvent;
use crate::tracklet::Tracklet;
use crate::tracklet_manager::OutputTrack;

/// Glyph size of the bitmap font, in pixels at scale 1.
const GLYPH: i64 = 8;
/// Image height from which labels are drawn at twice the size.
const LARGE_HEIGHT: u32 = 360;
/// Colour of the glyphs on the label plate.
const INK: Rgb<u8> = Rgb([0, 0, 0]);

/// How tracks are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Style {
    /// Font scale (1 or 2).
    pub scale: i64,
    /// Box outline thickness in pixels.
    pub thickness: i64,
    /// Radius of a trajectory dot in pixels.
    pub dot_radius: i64,
    /// Number of recent positions shown as dots.
    pub trail_len: usize,
}

impl Style {
    /// The style for images `height` pixels high: larger labels and lines on large frames.
    pub fn for_height(height: u32) -> Self {
        let large = height >= LARGE_HEIGHT;
        Self {
            scale: if large { 2 } else { 1 },
            thickness: if large { 2 } else { 1 },
            dot_radius: if large { 2 } else { 1 },
            trail_len: 30,
        }
    }
}

/// A copy of `image` with every track drawn; trajectories come from the tracklet with the
/// track's identity.
pub fn render_frame(
    image: &RgbImage,
    tracks: &[OutputTrack],
    tracklets: &[Tracklet],
    style: &Style,
) -> RgbImage {
    let mut canvas = image.clone();
    let width = f64::from(image.width());
    for track in tracks {
        let trail: Vec<BBox> = tracklets
            .iter()
            .find(|t| t.id() == track.id)
            .map(|t| t.trajectory(width).collect())
            .unwrap_or_default();
        let recent = &trail[trail.len().saturating_sub(style.trail_len)..];
        draw_track(&mut canvas, track, recent, style);
    }
    canvas
}

/// Draws one track: trajectory dots first, then the box, then the label on top.
pub fn draw_track(image: &mut RgbImage, track: &OutputTrack, trail: &[BBox], style: &Style) {
    let colour = id_colour(track.id);
    for b in trail {
        let (cx, _) = b.center();
        fill_disc(
            image,
            cx.round() as i64,
            b.bottom().round() as i64,
            style.dot_radius,
            colour,
        );
    }
    let b = track.bbox;
    let (x0, y0) = (b.x.round() as i64, b.y.round() as i64);
    let (x1, y1) = (
        (b.right().round() as i64 - 1).max(x0),
        (b.bottom().round() as i64 - 1).max(y0),
    );
    for t in 0..style.thickness {
        outline(image, (x0 + t, y0 + t), (x1 - t, y1 - t), colour);
    }
    let plate_h = GLYPH * style.scale + 2;
    let ly = if y0 >= plate_h { y0 - plate_h } else { y0 };
    draw_label(image, x0, ly, &track.id.to_string(), colour, style.scale);
}

/// Writes `text` in dark glyphs on a plate of `colour`, top-left at `(x, y)`, each font pixel
/// `scale × scale` image pixels.
pub fn draw_label(image: &mut RgbImage, x: i64, y: i64, text: &str, colour: Rgb<u8>, scale: i64) {
    let chars = text.chars().count() as i64;
    fill_rect(
        image,
        (x, y),
        (x + chars * GLYPH * scale + 1, y + GLYPH * scale + 1),
        colour,
    );
    for (k, ch) in text.chars().enumerate() {
        let Some(glyph) = font8x8::BASIC_FONTS.get(ch) else {
            continue;
        };
        let gx = x + 1 + k as i64 * GLYPH * scale;
        for (row, bits) in (0i64..).zip(glyph) {
            for col in (0..GLYPH).filter(|c| bits & (1 << c) != 0) {
                let (px, py) = (gx + col * scale, y + 1 + row * scale);
                fill_rect(image, (px, py), (px + scale - 1, py + scale - 1), INK);
            }
        }
    }
}

/// The folder under `out_dir` that receives the drawn frames, one sub-folder per sequence.
pub fn vis_dir(out_dir: &Path) -> PathBuf {
    out_dir.join("vis")
}

/// Where frame `number` of sequence `sequence` is written under `out_dir`.
pub fn frame_path(out_dir: &Path, sequence: &str, number: u32) -> PathBuf {
    vis_dir(out_dir)
        .join(sequence)
        .join(format!("{number:06}.png"))
}

/// Encodes `image` as PNG and writes it atomically to `path`.
pub fn write_png(path: &Path, image: &RgbImage) -> Result<()> {
    let mut bytes = Cursor::new(Vec::new());
    image
        .write_to(&mut bytes, ImageFormat::Png)
        .map_err(|e| InferError::Io {
            path: path.to_path_buf(),
            message: format!("cannot encode PNG: {e}"),
        })?;
    Ok(write_atomic(path, bytes.get_ref())?)
}

/// Draws the tracks of one pipeline frame and writes it under `out_dir`; returns the path, or
/// `None` for a frame whose image could not be read (there is nothing to draw on).
pub fn write_event(out_dir: &Path, event: &FrameEvent<'_>) -> Result<Option<PathBuf>> {
    let Ok(image) = event.image else {
        return Ok(None);
    };
    let style = Style::for_height(image.height());
    let canvas = render_frame(image, &event.result.tracks, event.tracklets, &style);
    let path = frame_path(out_dir, &event.sequence.name, event.frame.number);
    write_png(&path, &canvas)?;
    Ok(Some(path))
}

/// Rectangle outline between corners `a` and `b` (inclusive).
fn outline(image: &mut RgbImage, a: (i64, i64), b: (i64, i64), colour: Rgb<u8>) {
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
fn fill_rect(image: &mut RgbImage, a: (i64, i64), b: (i64, i64), colour: Rgb<u8>) {
    for y in a.1..=b.1 {
        for x in a.0..=b.0 {
            put(image, x, y, colour);
        }
    }
}

/// Filled disc of radius `r` centred at `(cx, cy)`.
fn fill_disc(image: &mut RgbImage, cx: i64, cy: i64, r: i64, colour: Rgb<u8>) {
    for dy in -r..=r {
        for dx in (-r..=r).filter(|dx| dx * dx + dy * dy <= r * r) {
            put(image, cx + dx, cy + dy, colour);
        }
    }
}

/// Sets one pixel: x wraps around the panorama (so shapes crossing the seam appear on both
/// sides), y outside the image is clipped.
fn put(image: &mut RgbImage, x: i64, y: i64, colour: Rgb<u8>) {
    let (w, h) = (i64::from(image.width()), i64::from(image.height()));
    if w > 0 && (0..h).contains(&y) {
        image.put_pixel(x.rem_euclid(w) as u32, y as u32, colour);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(id: u64, bbox: BBox) -> OutputTrack {
        OutputTrack {
            id,
            bbox,
            score: 0.9,
        }
    }

    fn style() -> Style {
        Style::for_height(100)
    }

    #[test]
    fn box_edges_take_the_identity_colour() {
        let mut img = RgbImage::new(200, 100);
        draw_track(
            &mut img,
            &track(5, BBox::new(50.0, 40.0, 20.0, 30.0)),
            &[],
            &style(),
        );
        let c = id_colour(5);
        for (x, y) in [(50, 40), (69, 40), (50, 69), (69, 69), (60, 69), (50, 55)] {
            assert_eq!(*img.get_pixel(x, y), c, "({x}, {y})");
        }
        // The inside stays untouched.
        assert_eq!(*img.get_pixel(60, 55), Rgb([0, 0, 0]));
    }

    #[test]
    fn label_shows_glyph_pixels_on_a_plate() {
        let mut img = RgbImage::new(200, 100);
        draw_track(
            &mut img,
            &track(7, BBox::new(50.0, 40.0, 20.0, 30.0)),
            &[],
            &style(),
        );
        // The plate sits above the box: rows 30..=39, one glyph wide.
        let c = id_colour(7);
        let plate: Vec<Rgb<u8>> = (30..40)
            .flat_map(|y| (50..60).map(move |x| (x, y)))
            .map(|(x, y)| *img.get_pixel(x, y))
            .collect();
        let ink = plate.iter().filter(|p| **p == INK).count();
        let fill = plate.iter().filter(|p| **p == c).count();
        let glyph_bits: u32 = font8x8::BASIC_FONTS
            .get('7')
            .unwrap()
            .iter()
            .map(|b| b.count_ones())
            .sum();
        assert_eq!(ink as u32, glyph_bits);
        assert_eq!(ink + fill, plate.len());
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
    fn trajectory_dots_lie_under_the_box() {
        let mut img = RgbImage::new(200, 100);
        let trail = [
            BBox::new(20.0, 40.0, 20.0, 30.0),
            BBox::new(35.0, 40.0, 20.0, 30.0),
        ];
        draw_track(
            &mut img,
            &track(9, BBox::new(50.0, 40.0, 20.0, 30.0)),
            &trail,
            &style(),
        );
        let c = id_colour(9);
        // Bottom-centres at (30, 70) and (45, 70), below the current box's bottom edge (69).
        for (x, y) in [(30, 70), (45, 70), (30, 71), (29, 70)] {
            assert_eq!(*img.get_pixel(x, y), c, "({x}, {y})");
        }
        assert_eq!(*img.get_pixel(38, 70), Rgb([0, 0, 0]));
    }

    #[test]
    fn seam_box_is_drawn_on_both_sides() {
        let mut img = RgbImage::new(100, 60);
        draw_track(
            &mut img,
            &track(3, BBox::new(90.0, 20.0, 20.0, 30.0)),
            &[],
            &style(),
        );
        let c = id_colour(3);
        assert_eq!(*img.get_pixel(90, 35), c); // left edge, right side of the image
        assert_eq!(*img.get_pixel(9, 35), c); // right edge, wrapped to the left side
        assert_eq!(*img.get_pixel(5, 20), c); // top edge continues past the seam
        assert_eq!(*img.get_pixel(50, 20), Rgb([0, 0, 0]));
    }

    #[test]
    fn render_uses_the_tracklet_history_and_writes_png() {
        let img = RgbImage::new(64, 32);
        let out = render_frame(
            &img,
            &[track(1, BBox::new(5.0, 5.0, 10.0, 10.0))],
            &[],
            &style(),
        );
        assert_eq!(*out.get_pixel(5, 5), id_colour(1));
        let dir = tempfile::tempdir().unwrap();
        let path = frame_path(dir.path(), "seq", 12);
        assert!(path.ends_with("vis/seq/000012.png"));
        write_png(&path, &out).unwrap();
        let back = image::open(&path).unwrap().into_rgb8();
        assert_eq!(back, out);
    }
}
