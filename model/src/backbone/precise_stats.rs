//! Precise BatchNorm statistics: the running statistics re-estimated as plain averages over many
//! frames (Wu & Johnson, "Rethinking 'Batch' in BatchNorm", 2021, Sec. 3, "PreciseBN").
//!
//! Training runs at batch 1, so each BatchNorm normalises every frame with that frame's own
//! statistics, and its running averages (momentum 0.1) weigh mostly the last ten or so training
//! frames: noisy, and computed on weights that have moved on since. Inference uses the running
//! averages (folded into the convolutions), so a checkpoint inherits that noise. Re-estimated
//! here, the statistics are the equal-weight mean over `N` frames with the weights fixed: the
//! network runs in batch-statistics mode and the `k`-th frame (from 1) updates with momentum
//! `1/k`. The variance is the mean of the per-frame variances, not the pooled variance, because
//! that is what batch-1 training divided by.

use burn::prelude::*;
use burn::tensor::backend::AutodiffBackend;

use super::norm::BatchNormMode;
use super::resnet::ResNet;
use crate::ops::conv2d::Conv2dBackend;

/// Replaces every BatchNorm's running mean and variance of `net` by their averages over
/// `frames`, and returns how many frames were used. Only a network in
/// [`BatchNormMode::Batch`] is changed: frozen statistics are what its layers were trained
/// with, and folded ones are gone. With no frames nothing changes.
///
/// # Shapes
/// - each frame: `[1, 3, H, W]` (ImageNet-normalised RGB, as the network is trained on)
pub fn recalibrate<B: AutodiffBackend + Conv2dBackend>(
    net: &mut ResNet<B>,
    frames: impl IntoIterator<Item = Tensor<B, 4>>,
) -> usize {
    if net.norm_mode() != BatchNormMode::Batch {
        return 0;
    }
    let momenta: Vec<f64> = net.norms_mut().map(|bn| bn.momentum).collect();
    let mut used = 0;
    for frame in frames {
        used += 1;
        let momentum = 1.0 / used as f64;
        net.norms_mut().for_each(|bn| bn.momentum = momentum);
        // Only the running-statistics update is wanted; the graph is dropped unused.
        drop(net.forward(frame));
    }
    net.norms_mut()
        .zip(momenta)
        .for_each(|(bn, m)| bn.momentum = m);
    used
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backbone::{ResNetConfig, ResNetDepth};
    use burn::backend::{Autodiff, NdArray};
    use burn::module::RunningState;
    use burn::tensor::{Distribution, Tolerance};

    type B = Autodiff<NdArray<f32>>;

    fn net() -> ResNet<B> {
        ResNetConfig::new(ResNetDepth::R18)
            .with_base_width(4)
            .init::<B>(&Default::default())
            .unwrap()
    }

    /// Three frames with clearly different statistics.
    fn frames() -> Vec<Tensor<B, 4>> {
        [(0.0, 1.0), (1.5, 0.5), (-1.0, 2.0)]
            .map(|(mean, std)| {
                Tensor::random(
                    [1, 3, 32, 48],
                    Distribution::Normal(mean, std),
                    &Default::default(),
                )
            })
            .to_vec()
    }

    /// Every running mean and variance, concatenated.
    fn statistics(net: &mut ResNet<B>) -> Tensor<B, 1> {
        let parts: Vec<Tensor<B, 1>> = net
            .norms_mut()
            .flat_map(|bn| [bn.running_mean.value_sync(), bn.running_var.value_sync()])
            .collect();
        Tensor::cat(parts, 0)
    }

    fn assert_close(a: Tensor<B, 1>, b: Tensor<B, 1>) {
        a.into_data()
            .assert_approx_eq::<f32>(&b.into_data(), Tolerance::absolute(1e-5));
    }

    #[test]
    fn stem_statistics_are_the_mean_of_the_frames_statistics() {
        let mut net = net();
        let frames = frames();
        assert_eq!(recalibrate(&mut net, frames.clone()), 3);
        let c = net.bn1.gamma.dims()[0];
        let device = Default::default();
        let (mut mean, mut var) = (Tensor::zeros([c], &device), Tensor::zeros([c], &device));
        for frame in &frames {
            let pixels = net.conv1.forward(frame.clone()).swap_dims(0, 1);
            let (v, m) = pixels.reshape([c as i32, -1]).var_mean_bias(1);
            mean = mean + m.reshape([c]) / 3.0;
            var = var + v.reshape([c]) / 3.0;
        }
        assert_close(net.bn1.running_mean.value_sync(), mean);
        assert_close(net.bn1.running_var.value_sync(), var);
    }

    #[test]
    fn result_depends_on_neither_frame_order_nor_earlier_statistics() {
        // The same weights in both; each clone of a freshly built module draws its own lazily
        // initialised weights, a loaded record does not.
        let mut a = net().load_record(net().into_record());
        let mut b = net().load_record(a.clone().into_record());
        for bn in b.norms_mut() {
            let c = bn.gamma.dims()[0];
            bn.running_mean = RunningState::new(Tensor::full([c], 3.0, &Default::default()));
        }
        let frames = frames();
        let mut reversed = frames.clone();
        reversed.reverse();
        recalibrate(&mut a, frames);
        recalibrate(&mut b, reversed);
        assert_close(statistics(&mut a), statistics(&mut b));
    }

    #[test]
    fn momentum_is_restored_and_other_modes_are_left_alone() {
        let mut net = net();
        recalibrate(&mut net, frames());
        assert!(net.norms_mut().all(|bn| bn.momentum == 0.1));

        let mut frozen = net.clone().with_norm_mode(BatchNormMode::FrozenStats);
        let before = statistics(&mut frozen);
        assert_eq!(recalibrate(&mut frozen, frames()), 0);
        assert_close(statistics(&mut frozen), before);
    }
}
