//! ResNet-18/34/50 (He et al., "Deep Residual Learning for Image Recognition", CVPR 2016) in the
//! torchvision layout (v1.5: the stride of a bottleneck sits on its 3×3 convolution), returning the
//! feature maps S3, S4, S5 of strides 8, 16 and 32. The residual blocks are in
//! [`super::block`], the BatchNorm modes in [`super::norm`].
//!
//! Field names follow torchvision (`conv1`, `bn1`, `layer1.0.conv1`, …) so that ImageNet weights map
//! onto the module with few renames (see [`crate::backbone::torchvision`]).

use burn::nn::conv::Conv2d;
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::activation::relu;

use super::block::{BlockKind, ResidualBlock, conv};
use super::norm::{BatchNormMode, conv_norm, fold};
use crate::ops::conv2d::Conv2dBackend;

/// Errors building a ResNet from its configuration.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ResNetError {
    /// The base width must be at least one channel.
    #[error("ResNet base width must be at least 1, got {0}")]
    ZeroWidth(usize),
}

/// Which ResNet: the depth fixes the block type and the number of blocks per stage.
#[derive(Config, Debug, Copy, PartialEq, Eq)]
pub enum ResNetDepth {
    /// ResNet-18: basic blocks, stages of 2-2-2-2.
    R18,
    /// ResNet-34: basic blocks, stages of 3-4-6-3.
    R34,
    /// ResNet-50: bottleneck blocks (expansion 4), stages of 3-4-6-3.
    R50,
}

impl ResNetDepth {
    /// Blocks in each of the four stages (`layer1` … `layer4`).
    pub fn blocks(self) -> [usize; 4] {
        match self {
            Self::R18 => [2, 2, 2, 2],
            Self::R34 | Self::R50 => [3, 4, 6, 3],
        }
    }

    /// The residual block of every stage.
    pub fn block(self) -> BlockKind {
        match self {
            Self::R18 | Self::R34 => BlockKind::Basic,
            Self::R50 => BlockKind::Bottleneck,
        }
    }

    /// Output channels of a block relative to its inner width (1 for basic, 4 for bottleneck).
    pub(crate) fn expansion(self) -> usize {
        self.block().expansion()
    }
}

/// Configuration of a [`ResNet`].
#[derive(Config, Debug)]
pub struct ResNetConfig {
    /// Depth: 18, 34 or 50.
    pub depth: ResNetDepth,
    /// Channels of the stem and of the first stage's inner width; stage `i` uses `base_width · 2^i`.
    /// The standard (ImageNet) network uses 64.
    #[config(default = 64)]
    pub base_width: usize,
    /// BatchNorm behaviour.
    #[config(default = "BatchNormMode::Batch")]
    pub norm_mode: BatchNormMode,
}

impl ResNetConfig {
    /// Channels of S3, S4 and S5.
    pub fn out_channels(&self) -> [usize; 3] {
        let e = self.depth.expansion();
        [2, 4, 8].map(|m| m * self.base_width * e)
    }

    /// Builds the network with torchvision's initialisation (Kaiming-normal, fan-out, for the
    /// convolutions; γ = 1, β = 0 for the norms).
    pub fn init<B: Backend>(&self, device: &B::Device) -> Result<ResNet<B>, ResNetError> {
        if self.base_width == 0 {
            return Err(ResNetError::ZeroWidth(self.base_width));
        }
        let w = self.base_width;
        let blocks = self.depth.blocks();
        let mut in_c = w;
        let mut stage = |i: usize| {
            let planes = w << i;
            let stride = if i == 0 { 1 } else { 2 };
            let layer: Vec<ResidualBlock<B>> = (0..blocks[i])
                .map(|b| {
                    let block = ResidualBlock::new(
                        self.depth.block(),
                        in_c,
                        planes,
                        if b == 0 { stride } else { 1 },
                        device,
                    );
                    in_c = planes * self.depth.expansion();
                    block
                })
                .collect();
            layer
        };
        let (layer1, layer2, layer3, layer4) = (stage(0), stage(1), stage(2), stage(3));
        Ok(ResNet {
            conv1: conv(3, w, 7, 2, device),
            bn1: BatchNormConfig::new(w).init(device),
            maxpool: MaxPool2dConfig::new([3, 3])
                .with_strides([2, 2])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .init(),
            layer1,
            layer2,
            layer3,
            layer4,
            norm_mode: self.norm_mode,
        })
    }
}

/// The three feature maps a [`ResNet`] returns.
#[derive(Debug, Clone)]
pub struct ResNetFeatures<B: Backend> {
    /// Output of `layer2`, stride 8.
    pub s3: Tensor<B, 4>,
    /// Output of `layer3`, stride 16.
    pub s4: Tensor<B, 4>,
    /// Output of `layer4`, stride 32.
    pub s5: Tensor<B, 4>,
}

/// A ResNet backbone without its classification head.
#[derive(Module, Debug)]
pub struct ResNet<B: Backend> {
    pub(crate) conv1: Conv2d<B>,
    pub(crate) bn1: BatchNorm<B>,
    maxpool: MaxPool2d,
    pub(crate) layer1: Vec<ResidualBlock<B>>,
    pub(crate) layer2: Vec<ResidualBlock<B>>,
    pub(crate) layer3: Vec<ResidualBlock<B>>,
    pub(crate) layer4: Vec<ResidualBlock<B>>,
    #[module(skip)]
    norm_mode: BatchNormMode,
}

impl<B: Backend> ResNet<B> {
    /// Channels of S3, S4 and S5.
    pub fn out_channels(&self) -> [usize; 3] {
        [&self.layer2, &self.layer3, &self.layer4]
            .map(|layer| layer.last().map_or(0, ResidualBlock::out_channels))
    }

    /// The BatchNorm behaviour in use.
    pub fn norm_mode(&self) -> BatchNormMode {
        self.norm_mode
    }

    /// Switches the BatchNorm behaviour, e.g. to [`BatchNormMode::FrozenStats`] after loading
    /// pretrained weights.
    #[cfg(test)]
    pub(crate) fn with_norm_mode(mut self, mode: BatchNormMode) -> Self {
        self.norm_mode = mode;
        self
    }

    /// Normalises every frame with its own statistics at inference
    /// ([`BatchNormMode::FrameStats`]), as batch-1 training did, instead of the running
    /// averages; the norms cannot be folded then.
    pub fn with_frame_statistics(mut self) -> Self {
        self.norm_mode = BatchNormMode::FrameStats;
        self
    }

    /// Folds every BatchNorm's running statistics, γ and β into the convolution before it, once,
    /// and skips the norms from then on ([`BatchNormMode::Folded`]): the network computes the
    /// same function as inference with running statistics, with fewer passes over the
    /// activations. The norms are reset to the identity, so a record saved from the folded
    /// network still computes that function in the other modes.
    pub fn fold_batchnorm(mut self) -> Self {
        let (conv1, bn1, blocks) = self.parts_mut();
        fold(conv1, bn1);
        blocks.for_each(ResidualBlock::fold_batchnorm);
        self.norm_mode = BatchNormMode::Folded;
        self
    }

    /// Every BatchNorm of the network, stem first.
    pub fn norms_mut(&mut self) -> impl Iterator<Item = &mut BatchNorm<B>> {
        let (_, bn1, blocks) = self.parts_mut();
        std::iter::once(bn1).chain(blocks.flat_map(ResidualBlock::norms_mut))
    }

    /// The stem's convolution and norm, and every residual block in order.
    fn parts_mut(
        &mut self,
    ) -> (
        &mut Conv2d<B>,
        &mut BatchNorm<B>,
        impl Iterator<Item = &mut ResidualBlock<B>>,
    ) {
        let layers = [
            &mut self.layer1,
            &mut self.layer2,
            &mut self.layer3,
            &mut self.layer4,
        ];
        (&mut self.conv1, &mut self.bn1, layers.into_iter().flatten())
    }
}

impl<B: Conv2dBackend> ResNet<B> {
    /// Runs the network.
    ///
    /// # Shapes
    /// - `image`: `[batch, 3, H, W]` (ImageNet-normalised RGB)
    /// - returns `s3`: `[batch, C3, ⌈H/8⌉, ⌈W/8⌉]`, `s4`: `[batch, C4, ⌈H/16⌉, ⌈W/16⌉]`,
    ///   `s5`: `[batch, C5, ⌈H/32⌉, ⌈W/32⌉]` with `[C3, C4, C5]` = [`ResNet::out_channels`]
    ///   (`[512, 1024, 2048]` for the standard ResNet-50, `[128, 256, 512]` for ResNet-18/34).
    pub fn forward(&self, image: Tensor<B, 4>) -> ResNetFeatures<B> {
        let x = relu(conv_norm(&self.conv1, &self.bn1, image, self.norm_mode));
        let x = self.maxpool.forward(x);
        let x = self.run_stage(&self.layer1, x);
        let s3 = self.run_stage(&self.layer2, x);
        let s4 = self.run_stage(&self.layer3, s3.clone());
        let s5 = self.run_stage(&self.layer4, s4.clone());
        ResNetFeatures { s3, s4, s5 }
    }

    fn run_stage(&self, layer: &[ResidualBlock<B>], x: Tensor<B, 4>) -> Tensor<B, 4> {
        layer
            .iter()
            .fold(x, |x, block| block.forward(x, self.norm_mode))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{TestAutodiff, assert_every_param_has_grad, copy_weights};
    use burn::backend::{Flex, NdArray};
    use burn::module::{AutodiffModule, Param, RunningState};
    use burn::tensor::{Distribution, Tolerance};
    use burn_store::ModuleSnapshot;

    type Nd = NdArray<f32>;

    fn shapes(depth: ResNetDepth, width: usize) {
        let device = Default::default();
        let cfg = ResNetConfig::new(depth).with_base_width(width);
        let net = cfg.init::<Nd>(&device).unwrap();
        assert_eq!(net.out_channels(), cfg.out_channels());
        let x = Tensor::<Nd, 4>::random([2, 3, 64, 96], Distribution::Normal(0.0, 1.0), &device);
        let f = net.forward(x);
        let [c3, c4, c5] = cfg.out_channels();
        assert_eq!(f.s3.dims(), [2, c3, 8, 12]);
        assert_eq!(f.s4.dims(), [2, c4, 4, 6]);
        assert_eq!(f.s5.dims(), [2, c5, 2, 3]);
    }

    #[test]
    fn resnet18_shapes() {
        shapes(ResNetDepth::R18, 4);
    }

    #[test]
    fn resnet34_shapes() {
        shapes(ResNetDepth::R34, 4);
    }

    #[test]
    fn resnet50_shapes() {
        shapes(ResNetDepth::R50, 2);
        assert_eq!(
            ResNetConfig::new(ResNetDepth::R50).out_channels(),
            [512, 1024, 2048]
        );
    }

    #[test]
    fn odd_input_sizes_round_up() {
        let device = Default::default();
        let net = ResNetConfig::new(ResNetDepth::R18)
            .with_base_width(2)
            .init::<Nd>(&device)
            .unwrap();
        let f = net.forward(Tensor::zeros([1, 3, 33, 50], &device));
        assert_eq!(f.s3.dims()[2..], [5, 7]);
        assert_eq!(f.s4.dims()[2..], [3, 4]);
        assert_eq!(f.s5.dims()[2..], [2, 2]);
    }

    #[test]
    fn zero_width_is_an_error() {
        let err = ResNetConfig::new(ResNetDepth::R18)
            .with_base_width(0)
            .init::<Nd>(&Default::default())
            .unwrap_err();
        assert_eq!(err, ResNetError::ZeroWidth(0));
    }

    #[test]
    fn standard_resnet50_parameter_count_matches_torchvision() {
        // torchvision's resnet50 has 25,557,032 parameters, of which the fc head holds
        // 2048 · 1000 + 1000 = 2,049,000. Burn also counts the BatchNorm running mean and
        // variance, which have as many elements as γ and β: 2 · 26,560 over the 53 norms.
        let net = ResNetConfig::new(ResNetDepth::R50)
            .init::<Nd>(&Default::default())
            .unwrap();
        let norm_channels: usize = net
            .collect(None, None, false)
            .iter()
            .filter(|s| s.full_path().ends_with(".gamma"))
            .map(|s| s.shape.num_elements())
            .sum();
        assert_eq!(norm_channels, 26_560);
        assert_eq!(net.num_params(), 25_557_032 - 2_049_000 + 2 * norm_channels);
    }

    #[test]
    fn frozen_norms_pass_gradients_to_the_convolutions_only() {
        let device = Default::default();
        let net = ResNetConfig::new(ResNetDepth::R18)
            .with_base_width(4)
            .with_norm_mode(BatchNormMode::Frozen)
            .init::<TestAutodiff>(&device)
            .unwrap();
        let x = Tensor::random([1, 3, 64, 64], Distribution::Normal(0.0, 1.0), &device);
        let grads = net.forward(x).s5.powi_scalar(2).mean().backward();
        assert!(net.conv1.weight.grad(&grads).is_some());
        assert!(net.layer4[1].conv2.weight.grad(&grads).is_some());
        assert!(net.bn1.gamma.grad(&grads).is_none());
        assert!(net.layer4[1].bn2.beta.grad(&grads).is_none());
    }

    #[test]
    fn folded_inference_equals_conv_then_batchnorm() {
        // Random running statistics, γ, β and conv biases; the reference is the unfolded
        // path that autodiff takes (FrozenStats = the running statistics, as inference uses).
        let device = Default::default();
        let cfg = ResNetConfig::new(ResNetDepth::R18).with_base_width(4);
        let mut net = cfg
            .clone()
            .with_norm_mode(BatchNormMode::FrozenStats)
            .init::<TestAutodiff>(&device)
            .unwrap();
        let random = |n: usize, lo: f64, hi: f64| {
            Tensor::<TestAutodiff, 1>::random([n], Distribution::Uniform(lo, hi), &device)
        };
        let perturb = |bn: &mut BatchNorm<TestAutodiff>| {
            let c = bn.gamma.dims()[0];
            bn.running_mean = RunningState::new(random(c, -0.5, 0.5));
            bn.running_var = RunningState::new(random(c, 0.2, 2.0));
            bn.gamma = Param::from_tensor(random(c, 0.5, 1.5));
            bn.beta = Param::from_tensor(random(c, -0.2, 0.2));
        };
        perturb(&mut net.bn1);
        net.conv1.bias = Some(Param::from_tensor(random(
            net.conv1.weight.dims()[0],
            -0.1,
            0.1,
        )));
        for block in net
            .layer1
            .iter_mut()
            .chain(&mut net.layer2)
            .chain(&mut net.layer3)
        {
            perturb(&mut block.bn1);
            perturb(&mut block.bn2);
            if let Some(d) = block.downsample.as_mut() {
                perturb(&mut d.bn);
            }
        }
        let x = Tensor::<TestAutodiff, 4>::random(
            [1, 3, 64, 96],
            Distribution::Normal(0.0, 0.5),
            &device,
        );
        let reference = net.forward(x.clone());
        let inference = net.valid().with_norm_mode(BatchNormMode::Batch);
        let per_frame = inference.forward(x.clone().inner());
        let once = inference.fold_batchnorm();
        assert_eq!(once.norm_mode(), BatchNormMode::Folded);
        let folded = once.forward(x.clone().inner());
        // The identity norms left behind keep the function in the other modes.
        let unfolded = once.with_norm_mode(BatchNormMode::Batch).forward(x.inner());
        for (a, b) in [(&per_frame, &folded), (&unfolded, &folded)] {
            for (a, b) in [(&a.s3, &b.s3), (&a.s4, &b.s4), (&a.s5, &b.s5)] {
                a.clone()
                    .into_data()
                    .assert_approx_eq::<f32>(&b.clone().into_data(), Tolerance::absolute(1e-5));
            }
        }
        let peak = reference.s5.clone().abs().max().into_scalar();
        assert!(peak > 0.01, "S5 peak {peak}");
        for (a, b) in [
            (reference.s3, folded.s3),
            (reference.s4, folded.s4),
            (reference.s5, folded.s5),
        ] {
            // The folded convolution sums the same terms in another order, so its f32 error
            // scales with the level's largest activation, not with each value: a small value
            // left by cancelling terms of ~150 is off by ~1e-4 (7e-7 of the peak).
            let scale = a.clone().abs().max().into_scalar() as f64;
            a.inner()
                .into_data()
                .assert_approx_eq::<f32>(&b.into_data(), Tolerance::absolute(1e-5 * scale));
        }
    }

    /// Inference with frame statistics computes what a batch-1 training forward computes, and
    /// differs from inference with the running averages.
    #[test]
    fn frame_statistics_at_inference_equal_the_training_forward() {
        let device = Default::default();
        TestAutodiff::seed(&device, 3);
        let net = ResNetConfig::new(ResNetDepth::R18)
            .with_base_width(4)
            .init::<TestAutodiff>(&device)
            .unwrap();
        let x = Tensor::<TestAutodiff, 4>::random(
            [1, 3, 64, 96],
            Distribution::Normal(0.3, 0.8),
            &device,
        );
        let training = net.forward(x.clone());
        let inference = net.valid();
        let running = inference
            .clone()
            .fold_batchnorm()
            .forward(x.clone().inner());
        let framed = inference.with_frame_statistics();
        assert_eq!(framed.norm_mode(), BatchNormMode::FrameStats);
        let frame = framed.forward(x.inner());
        for (t, f) in [(training.s3, &frame.s3), (training.s5, &frame.s5)] {
            t.inner()
                .into_data()
                .assert_approx_eq::<f32>(&f.clone().into_data(), Tolerance::absolute(1e-5));
        }
        let gap = (frame.s5 - running.s5).abs().max().into_scalar();
        assert!(gap > 1e-2, "running averages gave the same S5 (gap {gap})");
    }

    fn grads_reach_all(mode: BatchNormMode) {
        let device = Default::default();
        TestAutodiff::seed(&device, 7);
        // Width 4: at width 2 a block of two channels can be dead (all ReLU inputs negative) under
        // frozen unit statistics, which is a property of the tiny net, not a missing gradient path.
        let net = ResNetConfig::new(ResNetDepth::R50)
            .with_base_width(4)
            .with_norm_mode(mode)
            .init::<TestAutodiff>(&device)
            .unwrap();
        let x = Tensor::random([2, 3, 64, 64], Distribution::Normal(0.0, 1.0), &device);
        let f = net.forward(x);
        let loss = f.s3.powi_scalar(2).mean() + f.s4.powi_scalar(2).mean() + f.s5.mean();
        let grads = loss.backward();
        // Stem conv + γ/β (3), 16 bottlenecks × 3 convs × 3 tensors, 4 shortcuts × 3.
        assert_eq!(
            assert_every_param_has_grad(&net, &grads),
            3 + 16 * 9 + 4 * 3
        );
    }

    #[test]
    fn gradients_reach_every_parameter_batch_stats() {
        grads_reach_all(BatchNormMode::Batch);
    }

    #[test]
    fn gradients_reach_every_parameter_frozen_stats() {
        grads_reach_all(BatchNormMode::FrozenStats);
    }

    #[test]
    fn flex_matches_ndarray() {
        let nd_dev = Default::default();
        let cfg = ResNetConfig::new(ResNetDepth::R50).with_base_width(2);
        let nd_net = cfg.init::<Nd>(&nd_dev).unwrap();
        let flex_dev = Default::default();
        let mut flex_net = cfg.init::<Flex>(&flex_dev).unwrap();
        copy_weights(&nd_net, &mut flex_net);
        // With unit running statistics an untrained net amplifies its input by a factor that
        // depends on the random weights; it is positively homogeneous (no biases, β = 0), so
        // dividing the input by its S5 peak gives features of peak 1, on which an absolute 1e-4
        // tolerance is meaningful whatever the draw.
        let x = Tensor::<Nd, 4>::random([1, 3, 64, 96], Distribution::Normal(0.0, 0.01), &nd_dev);
        let raw_peak = nd_net.forward(x.clone()).s5.abs().max().into_scalar();
        assert!(raw_peak > 0.0, "the untrained net is dead: S5 is all zero");
        let x = x / raw_peak;
        let a = nd_net.forward(x.clone());
        let b = flex_net.forward(Tensor::from_data(x.into_data(), &flex_dev));
        let peak = a.s5.clone().abs().max().into_scalar();
        assert!((peak - 1.0).abs() < 1e-3, "S5 peak {peak}");
        for (a, b) in [(a.s3, b.s3), (a.s4, b.s4), (a.s5, b.s5)] {
            a.into_data()
                .assert_approx_eq::<f32>(&b.into_data(), Tolerance::absolute(1e-4));
        }
    }
}
