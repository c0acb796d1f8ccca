//! FlexiTrack instances (paper Sec. 3.3, Eqs. 9–10): one decoder query per live tracklet, its
//! content X from the ExpertTrack Memory and its anchor Y from the tracklet's last box, both
//! perturbed in training (`X' = X + N_X`, `Y' = Y + N_Y`) so the decoder does not over-rely on
//! the history.

use burn::prelude::*;
use omnitrack_data::rng::Rng;

use super::noise::host_noise;
use crate::boxes::{cxcywh_to_xyxy, xyxy_to_cxcywh};

/// Configuration of [`FlexiTrackInstances`]: the training noise magnitudes.
#[derive(Config, Debug)]
pub struct FlexiTrackInstancesConfig {
    /// Standard deviation of the Gaussian content noise N_X.
    #[config(default = 0.1)]
    pub content_noise: f64,
    /// Anchor noise N_Y: each box corner moves uniformly by up to this fraction of (w/2, h/2).
    #[config(default = 0.3)]
    pub anchor_noise: f64,
}

impl FlexiTrackInstancesConfig {
    /// Builds the instance builder.
    pub fn init(&self) -> FlexiTrackInstances {
        FlexiTrackInstances {
            content_noise: self.content_noise,
            anchor_noise: self.anchor_noise,
        }
    }
}

/// Turns tracklet states into decoder queries.
#[derive(Debug, Clone, Copy)]
pub struct FlexiTrackInstances {
    content_noise: f64,
    anchor_noise: f64,
}

/// The FlexiTrack part of the decoder's queries.
#[derive(Debug, Clone)]
pub struct TrackQueries<B: Backend> {
    /// Content vectors X', `[1, N, d]`.
    pub content: Tensor<B, 3>,
    /// Anchors Y', normalised cxcywh, `[1, N, 4]`.
    pub anchors: Tensor<B, 3>,
}

impl FlexiTrackInstances {
    /// Builds the queries of N tracklets. In training (`noise` the seed of this frame's noise)
    /// the noise is added, drawn on the host from the seed (`noise.rs` says why); `None` at
    /// inference.
    ///
    /// # Shapes
    /// - `content`: `[N, d]`, `anchors`: `[N, 4]` normalised cxcywh
    pub fn forward<B: Backend>(
        &self,
        content: Tensor<B, 2>,
        anchors: Tensor<B, 2>,
        noise: Option<u64>,
    ) -> TrackQueries<B> {
        let (content, anchors) = match noise {
            Some(seed) => {
                let mut rng = Rng::new(seed);
                let content = self.noisy_content(content, &mut rng);
                (content, self.noisy_anchors(anchors, &mut rng))
            }
            None => (content, anchors),
        };
        TrackQueries {
            content: content.unsqueeze(),
            anchors: anchors.unsqueeze(),
        }
    }

    fn noisy_content<B: Backend>(&self, content: Tensor<B, 2>, rng: &mut Rng) -> Tensor<B, 2> {
        if self.content_noise <= 0.0 {
            return content;
        }
        let noise = host_noise::<B, 2>(content.dims(), &content.device(), || {
            rng.normal(0.0, self.content_noise)
        });
        content + noise
    }

    fn noisy_anchors<B: Backend>(&self, anchors: Tensor<B, 2>, rng: &mut Rng) -> Tensor<B, 2> {
        if self.anchor_noise <= 0.0 {
            return anchors;
        }
        let half_wh = anchors.clone().narrow(1, 2, 2).repeat_dim(1, 2) * 0.5;
        let unit = host_noise::<B, 2>(anchors.dims(), &anchors.device(), || rng.uniform(-1.0, 1.0));
        let xyxy = (cxcywh_to_xyxy(anchors) + unit * half_wh * self.anchor_noise).clamp(0.0, 1.0);
        let cxcywh = xyxy_to_cxcywh(xyxy);
        let centre = cxcywh.clone().narrow(1, 0, 2);
        Tensor::cat(vec![centre, cxcywh.narrow(1, 2, 2).clamp_min(1e-3)], 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;

    fn inputs() -> (Tensor<NdArray, 2>, Tensor<NdArray, 2>) {
        let device = Default::default();
        (
            Tensor::ones([3, 4], &device),
            Tensor::from_floats(
                [
                    [0.5, 0.5, 0.1, 0.2],
                    [0.2, 0.4, 0.05, 0.3],
                    [0.9, 0.5, 0.04, 0.1],
                ],
                &device,
            ),
        )
    }

    #[test]
    fn inference_passes_states_through() {
        let (content, anchors) = inputs();
        let q =
            FlexiTrackInstancesConfig::new()
                .init()
                .forward(content.clone(), anchors.clone(), None);
        assert_eq!(q.content.dims(), [1, 3, 4]);
        q.content
            .squeeze::<2>()
            .into_data()
            .assert_eq(&content.into_data(), true);
        q.anchors
            .squeeze::<2>()
            .into_data()
            .assert_eq(&anchors.into_data(), true);
    }

    #[test]
    fn training_noise_is_bounded_by_the_config() {
        let (content, anchors) = inputs();
        let q = FlexiTrackInstancesConfig::new()
            .with_anchor_noise(0.5)
            .init()
            .forward(content.clone(), anchors.clone(), Some(3));
        let moved = (q.content.squeeze::<2>() - content)
            .abs()
            .max()
            .into_scalar();
        assert!(moved > 0.0, "content noise added");
        let corners = cxcywh_to_xyxy(q.anchors.squeeze::<2>());
        let truth = cxcywh_to_xyxy(anchors.clone());
        let half_wh = anchors.narrow(1, 2, 2).repeat_dim(1, 2) * 0.5;
        let rel = ((corners - truth).abs() / half_wh).max().into_scalar();
        assert!(
            rel > 0.0 && rel <= 0.5 + 1e-5,
            "corner shift {rel} of half-size"
        );
    }
}
