//! Background decoding: worker threads build clips ahead of the trainer through a bounded
//! queue, and the loader hands them out in stream order, so the clips (and hence training) do
//! not depend on the number of threads or their timing.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;

use super::{Clip, ClipConfig, ClipSampler, build_clip};
use crate::dataset::Warnings;
use crate::error::{DataError, Result};
use crate::sequence::Sequence;

/// What the loader has done so far.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LoaderStats {
    /// Clips handed out.
    pub delivered: u64,
    /// Clips left out because a frame could not be loaded (with `skip_bad_frames`).
    pub skipped: Warnings,
}

/// How far ahead of the consumer the workers may run.
struct Window {
    /// The next clip the consumer will take.
    consumed: Mutex<u64>,
    advanced: Condvar,
    ahead: u64,
}

impl Window {
    /// Blocks until clip `k` is within the window or `stop` is set; `false` when stopping.
    fn wait_for(&self, k: u64, stop: &AtomicBool) -> bool {
        let Ok(mut consumed) = self.consumed.lock() else {
            return false;
        };
        while k >= *consumed + self.ahead {
            if stop.load(Ordering::Relaxed) {
                return false;
            }
            consumed = match self.advanced.wait(consumed) {
                Ok(guard) => guard,
                Err(_) => return false,
            };
        }
        !stop.load(Ordering::Relaxed)
    }

    fn advance_to(&self, next: u64) {
        if let Ok(mut consumed) = self.consumed.lock() {
            *consumed = next;
        }
        self.advanced.notify_all();
    }
}

/// Clips in a row that [`ClipLoader::next_clip`] leaves out before it gives up with the last
/// error: a data set whose images are all unreadable then ends instead of looping for ever.
pub(super) const MAX_SKIPPED_IN_A_ROW: usize = 1000;

/// An endless, seeded stream of training clips decoded in background threads.
pub struct ClipLoader {
    receiver: Option<Receiver<(u64, Result<Clip>)>>,
    workers: Vec<JoinHandle<()>>,
    stop: Arc<AtomicBool>,
    window: Arc<Window>,
    pending: BTreeMap<u64, Result<Clip>>,
    next: u64,
    skip_bad: bool,
    stats: LoaderStats,
}

impl ClipLoader {
    /// Starts `config.workers` threads producing clips `start, start + 1, …` of `sequences`.
    /// `start` is 0 for a new run, or [`ClipLoader::position`] saved by an earlier one.
    pub fn new(sequences: Arc<Vec<Sequence>>, config: &ClipConfig, start: u64) -> Result<Self> {
        config
            .validate()
            .map_err(|m| DataError::invalid("clip pipeline settings", m))?;
        let lengths: Vec<usize> = sequences.iter().map(Sequence::len).collect();
        let sampler = Arc::new(ClipSampler::new(config, &lengths)?);
        let (sender, receiver) = sync_channel(config.queue);
        let stop = Arc::new(AtomicBool::new(false));
        let counter = Arc::new(AtomicU64::new(start));
        let ahead = (config.queue + config.workers) as u64;
        let window = Arc::new(Window {
            consumed: Mutex::new(start),
            advanced: Condvar::new(),
            ahead,
        });
        let workers = (0..config.workers)
            .map(|_| {
                let job = Job {
                    sequences: sequences.clone(),
                    sampler: sampler.clone(),
                    config: config.clone(),
                    counter: counter.clone(),
                    window: window.clone(),
                    stop: stop.clone(),
                    sender: sender.clone(),
                };
                std::thread::spawn(move || job.run())
            })
            .collect();
        Ok(Self {
            receiver: Some(receiver),
            workers,
            stop,
            window,
            pending: BTreeMap::new(),
            next: start,
            skip_bad: config.skip_bad_frames,
            stats: LoaderStats::default(),
        })
    }

    /// The next clip of the stream. A frame that cannot be loaded is an error naming it, or,
    /// with `skip_bad_frames`, its clip is left out and counted, up to
    /// 1000 clips in a row (`MAX_SKIPPED_IN_A_ROW`).
    pub fn next_clip(&mut self) -> Result<Clip> {
        let mut skipped = 0;
        loop {
            let result = self.take(self.next)?;
            self.next += 1;
            self.window.advance_to(self.next);
            match result {
                Ok(clip) => {
                    self.stats.delivered += 1;
                    return Ok(clip);
                }
                Err(e) if self.skip_bad && skipped + 1 < MAX_SKIPPED_IN_A_ROW => {
                    skipped += 1;
                    self.stats.skipped.note(&e);
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// Waits for clip `k` from the workers.
    fn take(&mut self, k: u64) -> Result<Result<Clip>> {
        loop {
            if let Some(result) = self.pending.remove(&k) {
                return Ok(result);
            }
            let received = self.receiver.as_ref().and_then(|r| r.recv().ok());
            let Some((index, result)) = received else {
                return Err(DataError::invalid(
                    "clip pipeline",
                    "the decoding threads stopped",
                ));
            };
            self.pending.insert(index, result);
        }
    }

    /// Index of the next clip to be handed out: pass it as `start` to resume the stream.
    pub fn position(&self) -> u64 {
        self.next
    }

    /// Counts of delivered and left-out clips.
    pub fn stats(&self) -> &LoaderStats {
        &self.stats
    }
}

impl Iterator for ClipLoader {
    type Item = Result<Clip>;

    fn next(&mut self) -> Option<Self::Item> {
        Some(self.next_clip())
    }
}

impl Drop for ClipLoader {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.window.advanced.notify_all();
        // Dropping the receiver releases workers blocked on a full queue.
        self.receiver = None;
        for worker in self.workers.drain(..) {
            let _ = worker.join();
        }
    }
}

/// What one worker thread needs.
struct Job {
    sequences: Arc<Vec<Sequence>>,
    sampler: Arc<ClipSampler>,
    config: ClipConfig,
    counter: Arc<AtomicU64>,
    window: Arc<Window>,
    stop: Arc<AtomicBool>,
    sender: SyncSender<(u64, Result<Clip>)>,
}

impl Job {
    fn run(self) {
        loop {
            let k = self.counter.fetch_add(1, Ordering::Relaxed);
            if !self.window.wait_for(k, &self.stop) {
                return;
            }
            let spec = self.sampler.clip(k, &self.config.augment);
            let result = build_clip(&self.sequences, &spec, &self.config);
            if self.sender.send((k, result)).is_err() {
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{SynthConfig, SynthSequence};

    fn sequences() -> Arc<Vec<Sequence>> {
        let c = SynthConfig {
            width: 128,
            height: 32,
            frames: 12,
            ..SynthConfig::default()
        };
        Arc::new(
            (0..2)
                .map(|i| {
                    SynthSequence::new(&c, i, format!("s{i}"))
                        .unwrap()
                        .into_sequence()
                        .unwrap()
                })
                .collect(),
        )
    }

    fn config(workers: usize) -> ClipConfig {
        ClipConfig {
            input_height: 32,
            input_width: 144,
            clip_len: 3,
            workers,
            queue: 2,
            ..ClipConfig::small()
        }
    }

    #[test]
    fn stream_is_the_same_for_any_worker_count_and_resumes() {
        let seqs = sequences();
        let one: Vec<Clip> = ClipLoader::new(seqs.clone(), &config(1), 0)
            .unwrap()
            .take(6)
            .map(|c| c.unwrap())
            .collect();
        let mut three = ClipLoader::new(seqs.clone(), &config(3), 0).unwrap();
        let many: Vec<Clip> = (0..6).map(|_| three.next_clip().unwrap()).collect();
        assert_eq!(one, many);
        assert_eq!(three.position(), 6);
        assert_eq!(three.stats().delivered, 6);
        let resumed = ClipLoader::new(seqs, &config(2), 4)
            .unwrap()
            .next_clip()
            .unwrap();
        assert_eq!(resumed, one[4]);
        assert_eq!(
            one.iter().map(|c| c.index).collect::<Vec<_>>(),
            (0..6).collect::<Vec<_>>()
        );
    }

    /// The test sequences with the frames `broken` picks (by index) read from a
    /// file in `dir` that is no image.
    fn with_broken_frames(
        dir: &std::path::Path,
        broken: impl Fn(usize) -> bool,
    ) -> Arc<Vec<Sequence>> {
        let bad = dir.join("broken.jpg");
        std::fs::write(&bad, b"garbage").unwrap();
        let mut seqs = (*sequences()).clone();
        for s in &mut seqs {
            for (i, f) in s.frames.iter_mut().enumerate() {
                if broken(i) {
                    f.image = crate::sequence::ImageSource::Path(bad.clone());
                }
            }
        }
        Arc::new(seqs)
    }

    fn lenient() -> ClipConfig {
        ClipConfig {
            skip_bad_frames: true,
            ..config(2)
        }
    }

    #[test]
    fn bad_images_fail_or_are_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let seqs = with_broken_frames(dir.path(), |i| i == 5);
        let strict: Vec<Result<Clip>> = ClipLoader::new(seqs.clone(), &config(2), 0)
            .unwrap()
            .take(30)
            .collect();
        let err = strict
            .iter()
            .find_map(|r| r.as_ref().err())
            .expect("some clip uses frame 5")
            .to_string();
        assert!(err.contains("broken.jpg"), "{err}");
        let mut loader = ClipLoader::new(seqs, &lenient(), 0).unwrap();
        for _ in 0..20 {
            loader.next_clip().unwrap();
        }
        assert!(loader.stats().skipped.skipped > 0);
        assert!(loader.position() > 20);
    }

    #[test]
    fn a_stream_of_only_bad_clips_ends_with_the_error() {
        let dir = tempfile::tempdir().unwrap();
        let seqs = with_broken_frames(dir.path(), |_| true);
        let mut loader = ClipLoader::new(seqs, &lenient(), 0).unwrap();
        let err = loader.next_clip().unwrap_err().to_string();
        assert!(err.contains("broken.jpg"), "{err}");
        assert_eq!(loader.stats().skipped.skipped, MAX_SKIPPED_IN_A_ROW - 1);
        assert_eq!(loader.position(), MAX_SKIPPED_IN_A_ROW as u64);
    }

    #[test]
    fn empty_input_is_an_error() {
        assert!(ClipLoader::new(Arc::new(vec![]), &config(1), 0).is_err());
    }
}
