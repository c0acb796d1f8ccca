//! Tracking visualisation as in the paper's figures: each output track's box in a colour fixed
//! by its identity, the identity on a label plate in an 8×8 bitmap font, and the track's recent
//! trajectory as dots at the box bottom-centres (the feet) under it. Everything wraps around the
//! 0/360° seam, so a box crossing it is drawn on both sides. Frames are written as
//! `<out>/vis/<seq>/<frame:06>.png`.

use std::path::{Path, PathBuf};

use image::RgbImage;
use omnitrack_data::BBox;
use omnitrack_data::draw::{GLYPH, draw_box, draw_label, fill_disc, id_colour, pixel_corners};

use crate::error::Result;
use crate::pipeline::FrameEvent;
use crate::tracklet::Tracklet;
use crate::tracklet_manager::OutputTrack;

/// Image height from which labels are drawn at twice the size.
const LARGE_HEIGHT: u32 = 360;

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
    pub(crate) fn for_height(height: u32) -> Self {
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
pub(crate) fn render_frame(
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
pub(crate) fn draw_track(image: &mut RgbImage, track: &OutputTrack, trail: &[BBox], style: &Style) {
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
    draw_box(image, &track.bbox, style.thickness, colour);
    let ((x0, y0), _) = pixel_corners(&track.bbox);
    let plate_h = GLYPH * style.scale + 2;
    let ly = if y0 >= plate_h { y0 - plate_h } else { y0 };
    draw_label(image, x0, ly, &track.id.to_string(), colour, style.scale);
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

/// Draws the tracks of one pipeline frame and writes it under `out_dir`; returns the path, or
/// `None` for a frame whose image could not be read (there is nothing to draw on).
pub fn write_event(out_dir: &Path, event: &FrameEvent<'_>) -> Result<Option<PathBuf>> {
    let Ok(image) = event.image else {
        return Ok(None);
    };
    let style = Style::for_height(image.height());
    let canvas = render_frame(image, &event.result.tracks, event.tracklets, &style);
    let path = frame_path(out_dir, &event.sequence.name, event.frame.number);
    omnitrack_data::draw::write_png(&path, &canvas)?;
    Ok(Some(path))
}

#[cfg(test)]
mod tests {
    use super::*;
    use font8x8::UnicodeFonts;
    use image::Rgb;
    use omnitrack_data::draw::{INK, write_png};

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
