//! In-memory vocabulary for training and inference: a [`Sequence`] of [`Frame`]s, each with its
//! image (a file, an image in memory, or one rendered on demand) and its [`Annotation`]s.
//!
//! Every reader (MOTChallenge layout, JRDB, the synthetic generator) produces this, so the clip
//! pipeline and the trainer see one shape whatever the data set.

use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use image::RgbImage;

use crate::error::{DataError, Result};
use crate::geometry::BBox;

/// One annotated object in one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Annotation {
    /// Track identity, unique within the sequence (not across sequences).
    pub id: u64,
    /// Box in pixels. Its left edge lies in `[0, W)`; it may extend past the right edge when the
    /// object crosses the 0/360° seam.
    pub bbox: BBox,
    /// Visible fraction in `[0, 1]` (1 = fully visible).
    pub visibility: f32,
}

/// Something that can produce the image of frame `index` on demand (the synthetic generator).
///
/// Rendering happens in the clip pipeline's worker threads, hence `Send + Sync`.
pub trait RenderFrame: Send + Sync + fmt::Debug {
    /// The RGB image of frame `index` (0-based).
    fn render(&self, index: usize) -> Result<RgbImage>;
}

/// Where a frame's pixels come from.
#[derive(Debug, Clone)]
pub enum ImageSource {
    /// An image file (JPEG or PNG), decoded when needed.
    Path(PathBuf),
    /// An image already in memory.
    Memory(Arc<RgbImage>),
    /// Frame `index` of a renderer.
    Rendered {
        /// The renderer.
        renderer: Arc<dyn RenderFrame>,
        /// The frame it renders (0-based).
        index: usize,
    },
}

impl ImageSource {
    /// The RGB pixels. A missing or corrupt file is an error naming it.
    pub fn load(&self) -> Result<RgbImage> {
        match self {
            Self::Path(path) => load_rgb(path),
            Self::Memory(image) => Ok(image.as_ref().clone()),
            Self::Rendered { renderer, index } => renderer.render(*index),
        }
    }

    /// The file, when the pixels come from one.
    pub fn path(&self) -> Option<&Path> {
        match self {
            Self::Path(path) => Some(path),
            _ => None,
        }
    }
}

/// Decodes an image file to 8-bit RGB; the error names the file. A JPEG file that is cut off
/// (an interrupted copy or download) is an error too: the decoder would fill its missing part
/// with grey instead of failing.
pub fn load_rgb(path: &Path) -> Result<RgbImage> {
    let bytes = std::fs::read(path).map_err(|e| DataError::io(path, e))?;
    if bytes.starts_with(&JPEG_SOI) && !jpeg_is_complete(&bytes) {
        return Err(DataError::invalid(
            path,
            "truncated JPEG: the file ends before its end-of-image marker",
        ));
    }
    let image = image::load_from_memory(&bytes)
        .map_err(|e| DataError::invalid(path, format!("cannot decode image: {e}")))?;
    Ok(image.into_rgb8())
}

/// JPEG start-of-image marker (ITU-T T.81, Table B.1).
const JPEG_SOI: [u8; 2] = [0xFF, 0xD8];

/// Whether a JPEG stream reaches its end-of-image marker (ITU-T T.81, B.1.1): the walk steps
/// over each marker segment by its length, so metadata and embedded thumbnails are not read as
/// markers, and searches the entropy-coded data after a start of scan for the next marker (an
/// `FF` there is followed by a stuffed `00` or is a restart marker). Whatever follows the end of
/// the image is not looked at.
fn jpeg_is_complete(bytes: &[u8]) -> bool {
    const EOI: u8 = 0xD9;
    let mut at = JPEG_SOI.len();
    while let Some(marker) = next_marker(bytes, at) {
        at = marker + 2;
        match bytes[marker + 1] {
            EOI => return true,
            // Markers without a segment: TEM, the restarts and a start of image.
            0x01 | 0xD0..=0xD8 => {}
            // A segment, its length first. After a start of scan's header the entropy-coded
            // data follows, in which the search goes on.
            _ => {
                let Some(length) = bytes.get(at..at + 2) else {
                    return false;
                };
                at += usize::from(u16::from_be_bytes([length[0], length[1]]));
            }
        }
    }
    false
}

/// Position of the next marker at or after `from`: an `FF` followed by a code that is neither a
/// stuffed `00` nor another `FF` (fill bytes).
fn next_marker(bytes: &[u8], from: usize) -> Option<usize> {
    (from..bytes.len().saturating_sub(1))
        .find(|&i| bytes[i] == 0xFF && !matches!(bytes[i + 1], 0x00 | 0xFF))
}

/// One frame of a sequence.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Frame number as the data set writes it (MOTChallenge: 1-based; JRDB: 0-based file name).
    pub number: u32,
    /// Time in seconds since the start of the sequence (frame rate derived when the data set has
    /// no clock).
    pub timestamp: f64,
    /// The pixels.
    pub image: ImageSource,
    /// Ground truth (empty for unlabelled data).
    pub annotations: Vec<Annotation>,
}

/// A sequence of frames of one panorama size, in temporal order.
#[derive(Debug, Clone)]
pub struct Sequence {
    /// Sequence name (folder name).
    pub name: String,
    /// Image width in pixels (the full 360°).
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Frames per second.
    pub frame_rate: f64,
    /// The frames, in temporal order.
    pub frames: Vec<Frame>,
}

impl Sequence {
    /// The pixels of `frame`, one of this sequence's frames. They must have the sequence's size,
    /// since its boxes are in those pixels: a missing, corrupt or wrong-size image is an error
    /// naming the file (the sequence, for an image that is not from a file).
    pub fn load_frame(&self, frame: &Frame) -> Result<RgbImage> {
        let image = frame.image.load()?;
        if image.dimensions() == (self.width, self.height) {
            return Ok(image);
        }
        let m = format!(
            "frame {} is {}x{}, the sequence is {}x{}",
            frame.number,
            image.width(),
            image.height(),
            self.width,
            self.height
        );
        Err(match frame.image.path() {
            Some(p) => DataError::invalid(p, m),
            None => DataError::invalid(&self.name, m),
        })
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// `true` when the sequence has no frames.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Checks what every consumer relies on: at least one frame, a positive size, boxes of
    /// positive finite size, and no identity twice in one frame. `origin` names the file or
    /// folder in the error.
    pub fn validate(&self, origin: &Path) -> Result<()> {
        if self.frames.is_empty() {
            return Err(DataError::invalid(
                origin,
                format!("sequence {} has no frames", self.name),
            ));
        }
        if self.width == 0 || self.height == 0 {
            return Err(DataError::invalid(
                origin,
                format!("image size {}x{} is empty", self.width, self.height),
            ));
        }
        for frame in &self.frames {
            validate_annotations(&frame.annotations)
                .map_err(|m| DataError::invalid(origin, format!("frame {}: {m}", frame.number)))?;
        }
        Ok(())
    }

    /// Total number of annotations over all frames.
    pub fn annotation_count(&self) -> usize {
        self.frames.iter().map(|f| f.annotations.len()).sum()
    }
}

/// Checks one frame's annotations: finite boxes of positive size, no duplicate identity.
fn validate_annotations(annotations: &[Annotation]) -> std::result::Result<(), String> {
    for (i, a) in annotations.iter().enumerate() {
        let b = a.bbox;
        if ![b.x, b.y, b.w, b.h].iter().all(|v| v.is_finite()) || b.w <= 0.0 || b.h <= 0.0 {
            return Err(format!(
                "box of id {} has non-positive or non-finite size: {b:?}",
                a.id
            ));
        }
        if annotations[..i].iter().any(|o| o.id == a.id) {
            return Err(format!("id {} appears twice", a.id));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 64×32 gradient as JPEG bytes.
    fn jpeg() -> Vec<u8> {
        let image = RgbImage::from_fn(64, 32, |x, y| image::Rgb([4 * x as u8, 8 * y as u8, 90]));
        let mut bytes = std::io::Cursor::new(Vec::new());
        image
            .write_to(&mut bytes, image::ImageFormat::Jpeg)
            .unwrap();
        bytes.into_inner()
    }

    #[test]
    fn a_cut_off_jpeg_is_an_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("000001.jpg");
        let full = jpeg();
        std::fs::write(&path, &full).unwrap();
        assert_eq!(load_rgb(&path).unwrap().dimensions(), (64, 32));
        // Data after the end of the image (some cameras append some) is no reason to refuse it.
        std::fs::write(&path, [full.as_slice(), &[0, 0, 0xFF, 0xDA]].concat()).unwrap();
        assert!(load_rgb(&path).is_ok());
        // Nor are marker-like bytes in a metadata segment (an APP15 after the start of image).
        let app = [0xFF, 0xEF, 0x00, 0x06, 0xFF, 0xDA, 0xFF, 0xD9];
        let with_app = [&full[..2], &app, &full[2..]].concat();
        assert!(jpeg_is_complete(&with_app));
        assert!(!jpeg_is_complete(&with_app[..with_app.len() - 100]));
        let cut = &full[..full.len() * 9 / 10];
        // The decoder alone accepts the cut-off file: the check is what refuses it.
        assert!(image::load_from_memory(cut).is_ok());
        std::fs::write(&path, cut).unwrap();
        let msg = load_rgb(&path).unwrap_err().to_string();
        assert!(
            msg.contains("000001.jpg") && msg.contains("truncated JPEG"),
            "{msg}"
        );
        std::fs::write(&path, &full[..full.len() - 2]).unwrap();
        assert!(load_rgb(&path).is_err());
    }

    proptest::proptest! {
        #[test]
        fn the_jpeg_walk_never_panics(
            tail in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..300)
        ) {
            let bytes = [JPEG_SOI.as_slice(), &tail].concat();
            // Only an end-of-image marker, `FF D9`, makes a stream complete.
            let has_eoi = tail.windows(2).any(|w| w == [0xFF, 0xD9]);
            proptest::prop_assert!(has_eoi || !jpeg_is_complete(&bytes));
        }
    }

    fn frame(annotations: Vec<Annotation>) -> Frame {
        let image = ImageSource::Memory(Arc::new(RgbImage::new(4, 2)));
        Frame {
            number: 1,
            timestamp: 0.0,
            image,
            annotations,
        }
    }

    fn ann(id: u64, w: f64) -> Annotation {
        Annotation {
            id,
            bbox: BBox::new(1.0, 0.0, w, 1.0),
            visibility: 1.0,
        }
    }

    fn seq(frames: Vec<Frame>) -> Sequence {
        Sequence {
            name: "s".into(),
            width: 4,
            height: 2,
            frame_rate: 10.0,
            frames,
        }
    }

    #[test]
    fn validate_accepts_good_and_rejects_bad() {
        let origin = Path::new("somewhere/seq");
        assert!(
            seq(vec![frame(vec![ann(1, 2.0), ann(2, 1.0)])])
                .validate(origin)
                .is_ok()
        );
        let empty = seq(vec![]).validate(origin).unwrap_err().to_string();
        assert!(
            empty.contains("somewhere/seq") && empty.contains("no frames"),
            "{empty}"
        );
        let zero = seq(vec![frame(vec![ann(1, 0.0)])])
            .validate(origin)
            .unwrap_err()
            .to_string();
        assert!(zero.contains("non-positive"), "{zero}");
        let dup = seq(vec![frame(vec![ann(3, 1.0), ann(3, 2.0)])])
            .validate(origin)
            .unwrap_err()
            .to_string();
        assert!(dup.contains("id 3 appears twice"), "{dup}");
    }

    #[test]
    fn load_names_a_missing_or_corrupt_file() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("nope.jpg");
        let err = ImageSource::Path(missing.clone())
            .load()
            .unwrap_err()
            .to_string();
        assert!(err.contains("nope.jpg"), "{err}");
        let corrupt = dir.path().join("bad.png");
        std::fs::write(&corrupt, b"not a png").unwrap();
        let err = ImageSource::Path(corrupt).load().unwrap_err().to_string();
        assert!(err.contains("bad.png") && err.contains("decode"), "{err}");
    }

    #[test]
    fn load_reads_memory_and_files() {
        let dir = tempfile::tempdir().unwrap();
        let mut img = RgbImage::new(3, 2);
        img.put_pixel(2, 1, image::Rgb([10, 20, 30]));
        let path = dir.path().join("a.png");
        img.save(&path).unwrap();
        assert_eq!(ImageSource::Path(path).load().unwrap(), img);
        assert_eq!(
            ImageSource::Memory(Arc::new(img.clone())).load().unwrap(),
            img
        );
    }
}
