//! JPEG encoding, and the round trip through it that gives a frame a compression's artefacts:
//! the synthetic camera compresses its frames, and training augmentation re-encodes a source
//! frame at a lower quality than the data set's own.
//!
//! Augmentation runs it on the source image, before resampling: a stored frame is compressed
//! at its own resolution, so its 8×8 blocks and ringing are at source scale and go through the
//! same resampling (shrunk, rolled, mirrored, zoomed) as the data set's own artefacts do.
//! Re-encoding the network input instead would put the blocks at the network's scale, which
//! no real frame has.

use image::codecs::jpeg::JpegEncoder;
use image::{ImageFormat, RgbImage};

use crate::error::{DataError, Result};

fn fail(e: image::ImageError) -> DataError {
    DataError::invalid("JPEG encoding", e.to_string())
}

/// `image` as JPEG bytes at `quality` (1–100).
pub(crate) fn encode(image: &RgbImage, quality: u8) -> Result<Vec<u8>> {
    let mut bytes = Vec::with_capacity(image.as_raw().len() / 8);
    JpegEncoder::new_with_quality(&mut bytes, quality)
        .encode_image(image)
        .map_err(fail)?;
    Ok(bytes)
}

/// `image` encoded as a JPEG at `quality` (1–100) and decoded back.
pub(crate) fn reencode(image: &RgbImage, quality: u8) -> Result<RgbImage> {
    let bytes = encode(image, quality)?;
    let decoded = image::load_from_memory_with_format(&bytes, ImageFormat::Jpeg).map_err(fail)?;
    Ok(decoded.into_rgb8())
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;

    #[test]
    fn low_quality_changes_pixels_but_keeps_the_mean_colour() {
        // Sharp stripes and a gradient: what a coarse quantisation cannot keep exactly.
        let image = RgbImage::from_fn(64, 32, |x, y| {
            if (x / 3 + y / 5) % 2 == 0 {
                Rgb([220, 40, 30])
            } else {
                Rgb([(x * 4) as u8, 200, (y * 8) as u8])
            }
        });
        let out = reencode(&image, 30).unwrap();
        assert_eq!(out.dimensions(), image.dimensions());
        let changed = image
            .as_raw()
            .iter()
            .zip(out.as_raw())
            .filter(|(a, b)| a.abs_diff(**b) > 8)
            .count();
        assert!(
            changed > image.as_raw().len() / 20,
            "{changed} values changed"
        );
        for c in 0..3 {
            let mean = |img: &RgbImage| {
                img.pixels().map(|p| f64::from(p[c])).sum::<f64>() / f64::from(64 * 32)
            };
            let (before, after) = (mean(&image), mean(&out));
            assert!(
                (before - after).abs() < 4.0,
                "channel {c}: {before} → {after}"
            );
        }
        assert_eq!(reencode(&image, 30).unwrap(), out, "deterministic");
    }
}
