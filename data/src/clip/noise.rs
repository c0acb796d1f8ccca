//! Additive Gaussian sensor noise, different in every frame of a clip but the same each time
//! a frame is built: frame `f`'s noise comes from the clip's noise seed and `f` alone.

use super::Augmentation;
use crate::rng::Rng;

/// The noise of one frame.
pub(super) struct Noise {
    rng: Rng,
    sigma: f64,
}

impl Noise {
    /// The noise of frame `frame` under `augmentation`; `None` when it adds none.
    pub(super) fn of_frame(augmentation: &Augmentation, frame: u64) -> Option<Self> {
        (augmentation.noise_sigma > 0.0).then(|| Self {
            rng: Rng::new(augmentation.noise_seed).fork(frame),
            sigma: f64::from(augmentation.noise_sigma),
        })
    }

    /// `rgb` (0–255) plus independent noise on each channel, kept in the sensor's range.
    pub(super) fn add(&mut self, rgb: [f32; 3]) -> [f32; 3] {
        rgb.map(|v| (v + self.rng.normal(0.0, self.sigma) as f32).clamp(0.0, 255.0))
    }
}
