//! Purely learned instances (DAB-DETR style): a content vector and an anchor box per instance,
//! both parameters. The default network selects its learnable instances from the encoder
//! instead ([`super::query_selection`]); these serve the ablation without query selection.

use burn::module::{Initializer, Param};
use burn::prelude::*;
use burn::tensor::activation::sigmoid;

/// Configuration of [`LearnableInstances`].
#[derive(Config, Debug)]
pub(crate) struct LearnableInstancesConfig {
    /// Number of instances N_q.
    pub count: usize,
    /// Embedding dimension.
    pub d_model: usize,
}

impl LearnableInstancesConfig {
    /// Builds the instances: contents from N(0, 1), anchor logits uniform in [−2, 2] (centres
    /// spread over the image, sizes 12–88 % of it).
    pub(crate) fn init<B: Backend>(&self, device: &B::Device) -> LearnableInstances<B> {
        LearnableInstances {
            content: Initializer::Normal {
                mean: 0.0,
                std: 1.0,
            }
            .init([self.count, self.d_model], device),
            anchor_logits: Initializer::Uniform {
                min: -2.0,
                max: 2.0,
            }
            .init([self.count, 4], device),
        }
    }
}

/// N_q learned (content, anchor) pairs.
#[derive(Module, Debug)]
pub struct LearnableInstances<B: Backend> {
    content: Param<Tensor<B, 2>>,
    anchor_logits: Param<Tensor<B, 2>>,
}

impl<B: Backend> LearnableInstances<B> {
    /// Number of instances.
    pub fn count(&self) -> usize {
        self.content.dims()[0]
    }

    /// The instances for one frame.
    ///
    /// # Shapes
    /// - returns content `[1, N_q, d]` and anchors `[1, N_q, 4]` (normalised cxcywh)
    pub fn forward(&self) -> (Tensor<B, 3>, Tensor<B, 3>) {
        (
            self.content.val().unsqueeze(),
            sigmoid(self.anchor_logits.val()).unsqueeze(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;

    #[test]
    fn shapes_and_anchor_range() {
        let instances = LearnableInstancesConfig::new(7, 16).init::<NdArray>(&Default::default());
        let (content, anchors) = instances.forward();
        assert_eq!(instances.count(), 7);
        assert_eq!(content.dims(), [1, 7, 16]);
        assert_eq!(anchors.dims(), [1, 7, 4]);
        let (lo, hi) = (
            anchors.clone().min().into_scalar(),
            anchors.max().into_scalar(),
        );
        assert!(lo > 0.1 && hi < 0.9);
    }
}
