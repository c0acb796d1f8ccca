//! Where DynamicSSM blocks sit on the backbone's multi-scale features (Table 7): on any subset
//! of S3, S4, S5; the paper's default is S4 only.

use burn::prelude::*;

use super::dynamic_ssm::{DynamicSsm, DynamicSsmConfig};
use crate::ops::TrackerBackend;

/// Configuration of a [`DynamicSsmPlacement`].
#[derive(Config, Debug)]
pub struct DynamicSsmPlacementConfig {
    /// Channels of S3, S4, S5.
    pub channels: [usize; 3],
    /// Which of S3, S4, S5 get a block.
    #[config(default = "[false, true, false]")]
    pub levels: [bool; 3],
    /// The block's stages and S6 sizes; its `channels` is replaced by each level's width.
    pub block: DynamicSsmConfig,
}

/// One optional DynamicSSM block per feature level.
#[derive(Module, Debug)]
pub struct DynamicSsmPlacement<B: Backend> {
    /// Blocks for S3, S4, S5 (`None`: the level passes through).
    pub blocks: Vec<Option<DynamicSsm<B>>>,
}

impl DynamicSsmPlacementConfig {
    /// Builds a block for every selected level.
    pub fn init<B: Backend>(&self, device: &B::Device) -> DynamicSsmPlacement<B> {
        let blocks = self
            .channels
            .iter()
            .zip(self.levels)
            .map(|(&channels, on)| {
                on.then(|| {
                    DynamicSsmConfig {
                        channels,
                        ..self.block.clone()
                    }
                    .init(device)
                })
            })
            .collect();
        DynamicSsmPlacement { blocks }
    }
}

impl<B: TrackerBackend> DynamicSsmPlacement<B> {
    /// # Shapes
    /// - input and output: `[S3, S4, S5]`, level `i` `[batch, channels[i], height_i, width_i]`
    pub fn forward(&self, features: [Tensor<B, 4>; 3]) -> [Tensor<B, 4>; 3] {
        let mut blocks = self.blocks.iter();
        features.map(|f| match blocks.next() {
            Some(Some(block)) => block.forward(f),
            _ => f,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dssm::dynamic_ssm::tests::{GradientAudit, wake_predictors};
    use burn::backend::{Autodiff, NdArray};
    use burn::module::Module;
    use burn::tensor::Distribution;

    type A = Autodiff<NdArray>;

    #[test]
    fn every_placement_keeps_shapes_and_trains_its_blocks() {
        let dev = Default::default();
        let channels = [4, 6, 8];
        let sizes = [(8, 12), (4, 6), (2, 3)];
        for mask in 0..8usize {
            let levels = [mask & 1 != 0, mask & 2 != 0, mask & 4 != 0];
            let block = DynamicSsmConfig::new(0).with_d_state(2);
            let mut placed = DynamicSsmPlacementConfig::new(channels, block)
                .with_levels(levels)
                .init::<A>(&dev);
            placed.blocks = placed
                .blocks
                .into_iter()
                .map(|b| b.map(wake_predictors))
                .collect();
            let features = [0, 1, 2].map(|i| {
                let (h, w) = sizes[i];
                Tensor::<A, 4>::random([1, channels[i], h, w], Distribution::Normal(0.0, 1.0), &dev)
            });
            let out = placed.forward(features.clone());
            let mut loss = Tensor::<A, 1>::zeros([1], &dev);
            for i in 0..3 {
                assert_eq!(out[i].dims(), features[i].dims());
                let same: f32 = (out[i].clone() - features[i].clone())
                    .abs()
                    .max()
                    .into_scalar();
                assert_eq!(same == 0.0, !levels[i], "level {i} of {levels:?}");
                loss = loss + out[i].clone().powf_scalar(2.0).sum().reshape([1]);
            }
            let grads = loss.backward();
            let mut audit = GradientAudit::<A>::new(&grads);
            placed.visit(&mut audit);
            assert!(audit.missing.is_empty(), "{levels:?}: {:?}", audit.missing);
            assert_eq!(audit.total > 0, mask != 0);
        }
    }
}
