//! Frames of one sequence in order, prepared (extension, resize, normalisation; no
//! augmentation) by a background thread a few frames ahead — for validation and inference.

use std::sync::Arc;
use std::sync::mpsc::{Receiver, sync_channel};
use std::thread::JoinHandle;

use super::Augmentation;
use super::transform::{ClipFrame, Plan};
use super::{ClipConfig, prepare};
use crate::error::Result;
use crate::sequence::Sequence;

/// An iterator over the prepared frames of one sequence, decoded ahead in a background thread
/// through a queue of `config.queue` frames.
pub struct FrameStream {
    receiver: Option<Receiver<Result<ClipFrame>>>,
    worker: Option<JoinHandle<()>>,
}

impl FrameStream {
    /// Starts preparing the frames of `sequence` with `config`'s input size and extension. The
    /// targets carry the ground truth (empty for unlabelled data).
    pub fn new(sequence: Arc<Sequence>, config: &ClipConfig) -> Result<Self> {
        let plan = Plan::new(
            config,
            sequence.width,
            sequence.height,
            Augmentation::IDENTITY,
        )?;
        let (sender, receiver) = sync_channel(config.queue.max(1));
        let config = config.clone();
        let worker = std::thread::spawn(move || {
            for frame in &sequence.frames {
                if sender
                    .send(prepare(&plan, &sequence, frame, &config))
                    .is_err()
                {
                    return;
                }
            }
        });
        Ok(Self {
            receiver: Some(receiver),
            worker: Some(worker),
        })
    }
}

impl Iterator for FrameStream {
    type Item = Result<ClipFrame>;

    /// The next frame; `None` after the last. A frame that cannot be loaded comes as an error
    /// naming its file, and the stream goes on with the next frame.
    fn next(&mut self) -> Option<Self::Item> {
        self.receiver.as_ref()?.recv().ok()
    }
}

impl Drop for FrameStream {
    fn drop(&mut self) {
        // Dropping the receiver stops a worker blocked on a full queue.
        self.receiver = None;
        if let Some(worker) = self.worker.take() {
            let _ = worker.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clip::prepare_frame;
    use crate::sequence::ImageSource;
    use crate::synth::{SynthConfig, SynthSequence};

    fn sequence() -> Sequence {
        let c = SynthConfig {
            width: 128,
            height: 32,
            frames: 7,
            ..SynthConfig::default()
        };
        SynthSequence::new(&c, 3, "s")
            .unwrap()
            .into_sequence()
            .unwrap()
    }

    fn config() -> ClipConfig {
        ClipConfig {
            input_height: 32,
            input_width: 144,
            queue: 2,
            ..ClipConfig::small()
        }
    }

    #[test]
    fn streams_every_frame_in_order_like_prepare_frame() {
        let seq = sequence();
        let frames: Vec<ClipFrame> = FrameStream::new(Arc::new(seq.clone()), &config())
            .unwrap()
            .map(|f| f.unwrap())
            .collect();
        assert_eq!(
            frames.iter().map(|f| f.number).collect::<Vec<_>>(),
            (1..=7).collect::<Vec<_>>()
        );
        let f = &seq.frames[4];
        let direct = prepare_frame(&f.image.load().unwrap(), &f.annotations, &config()).unwrap();
        assert_eq!(
            (&frames[4].image, &frames[4].targets),
            (&direct.image, &direct.targets)
        );
    }

    #[test]
    fn a_bad_frame_is_an_error_and_the_stream_goes_on() {
        let mut seq = sequence();
        seq.frames[2].image = ImageSource::Path("/nonexistent/000003.jpg".into());
        let results: Vec<Result<ClipFrame>> = FrameStream::new(Arc::new(seq), &config())
            .unwrap()
            .collect();
        assert_eq!(results.len(), 7);
        assert!(
            results[2]
                .as_ref()
                .unwrap_err()
                .to_string()
                .contains("000003.jpg")
        );
        assert!(results[3].is_ok());
    }

    #[test]
    fn dropping_early_stops_the_worker() {
        let mut stream = FrameStream::new(Arc::new(sequence()), &config()).unwrap();
        assert!(stream.next().is_some());
        drop(stream);
    }
}
