//! The residual blocks of a ResNet: the basic block of ResNet-18/34 and the bottleneck of
//! ResNet-50 (torchvision v1.5: the bottleneck's stride sits on its 3×3 convolution), with the
//! projection shortcut.

use burn::module::Initializer;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::activation::relu;

use super::norm::{BatchNormMode, conv_norm, fold};
use crate::ops::conv2d::Conv2dBackend;

/// Which residual block a network is built of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BlockKind {
    /// Two 3×3 convolutions, the first with the stride.
    Basic,
    /// A 1×1 reduction, a 3×3 convolution with the stride and a 1×1 expansion to four times
    /// the inner width.
    Bottleneck,
}

impl BlockKind {
    /// Output channels of a block relative to its inner width (1 for basic, 4 for bottleneck).
    pub(crate) fn expansion(self) -> usize {
        match self {
            Self::Basic => 1,
            Self::Bottleneck => 4,
        }
    }
}

/// One residual block, basic or bottleneck ([`BlockKind`]).
///
/// The bottleneck's third convolution and norm are two optional fields rather than one optional
/// stage because the record's keys are the field names, which follow torchvision
/// (`layer4.2.conv3`, `layer4.2.bn3`); one sub-module would nest them under its own name and
/// change the layout of every saved network. They are set together by `ResidualBlock::new`
/// and read together through `ResidualBlock::expand_stage`, so a block with one and not the
/// other is never built.
#[derive(Module, Debug)]
pub struct ResidualBlock<B: Backend> {
    pub(crate) conv1: Conv2d<B>,
    pub(crate) bn1: BatchNorm<B>,
    pub(crate) conv2: Conv2d<B>,
    pub(crate) bn2: BatchNorm<B>,
    conv3: Option<Conv2d<B>>,
    bn3: Option<BatchNorm<B>>,
    pub(crate) downsample: Option<Downsample<B>>,
}

impl<B: Backend> ResidualBlock<B> {
    /// A block of `kind` from `in_c` channels to `planes · kind.expansion()`, with `stride` on
    /// its 3×3 convolution and a projection shortcut where the shape changes.
    pub(super) fn new(
        kind: BlockKind,
        in_c: usize,
        planes: usize,
        stride: usize,
        device: &B::Device,
    ) -> Self {
        let out_c = planes * kind.expansion();
        let downsample = (stride != 1 || in_c != out_c).then(|| Downsample {
            conv: conv(in_c, out_c, 1, stride, device),
            bn: BatchNormConfig::new(out_c).init(device),
        });
        let bn = |c: usize| BatchNormConfig::new(c).init(device);
        match kind {
            BlockKind::Basic => Self {
                conv1: conv(in_c, planes, 3, stride, device),
                bn1: bn(planes),
                conv2: conv(planes, planes, 3, 1, device),
                bn2: bn(planes),
                conv3: None,
                bn3: None,
                downsample,
            },
            BlockKind::Bottleneck => Self {
                conv1: conv(in_c, planes, 1, 1, device),
                bn1: bn(planes),
                conv2: conv(planes, planes, 3, stride, device),
                bn2: bn(planes),
                conv3: Some(conv(planes, out_c, 1, 1, device)),
                bn3: Some(bn(out_c)),
                downsample,
            },
        }
    }

    /// The bottleneck's 1×1 expansion and its norm; `None` for a basic block.
    pub(crate) fn expand_stage(&self) -> Option<(&Conv2d<B>, &BatchNorm<B>)> {
        self.conv3.as_ref().zip(self.bn3.as_ref())
    }

    fn expand_stage_mut(&mut self) -> Option<(&mut Conv2d<B>, &mut BatchNorm<B>)> {
        self.conv3.as_mut().zip(self.bn3.as_mut())
    }

    /// Output channels.
    pub(super) fn out_channels(&self) -> usize {
        let last = self.expand_stage().map_or(&self.conv2, |(conv, _)| conv);
        last.weight.dims()[0]
    }

    /// Every BatchNorm of the block, in order, the shortcut's last.
    pub(super) fn norms_mut(&mut self) -> impl Iterator<Item = &mut BatchNorm<B>> {
        // Borrowed field by field: the norms are disjoint borrows of one block.
        let expand = self.conv3.as_ref().and(self.bn3.as_mut());
        [
            Some(&mut self.bn1),
            Some(&mut self.bn2),
            expand,
            self.downsample.as_mut().map(|d| &mut d.bn),
        ]
        .into_iter()
        .flatten()
    }

    /// Folds every norm into the convolution before it ([`BatchNormMode::Folded`]).
    pub(super) fn fold_batchnorm(&mut self) {
        fold(&mut self.conv1, &mut self.bn1);
        fold(&mut self.conv2, &mut self.bn2);
        if let Some((conv, bn)) = self.expand_stage_mut() {
            fold(conv, bn);
        }
        if let Some(d) = self.downsample.as_mut() {
            fold(&mut d.conv, &mut d.bn);
        }
    }
}

impl<B: Conv2dBackend> ResidualBlock<B> {
    /// Runs the block.
    ///
    /// # Shapes
    /// - `x`: `[batch, in_c, H, W]`
    /// - output: `[batch, planes · expansion, ⌈H/stride⌉, ⌈W/stride⌉]`
    pub(super) fn forward(&self, x: Tensor<B, 4>, mode: BatchNormMode) -> Tensor<B, 4> {
        let identity = match &self.downsample {
            Some(d) => conv_norm(&d.conv, &d.bn, x.clone(), mode),
            None => x.clone(),
        };
        let y = relu(conv_norm(&self.conv1, &self.bn1, x, mode));
        let y = conv_norm(&self.conv2, &self.bn2, y, mode);
        let y = match self.expand_stage() {
            Some((conv, bn)) => conv_norm(conv, bn, relu(y), mode),
            None => y,
        };
        relu(y + identity)
    }
}

/// The projection shortcut (1×1 convolution with the block's stride, then BatchNorm); torchvision
/// names it `downsample.0` / `downsample.1`.
#[derive(Module, Debug)]
pub struct Downsample<B: Backend> {
    pub(crate) conv: Conv2d<B>,
    pub(crate) bn: BatchNorm<B>,
}

/// A bias-free k×k convolution with "same"-style padding `k / 2`, initialised as torchvision does.
pub(super) fn conv<B: Backend>(
    in_c: usize,
    out_c: usize,
    k: usize,
    stride: usize,
    device: &B::Device,
) -> Conv2d<B> {
    let p = k / 2;
    Conv2dConfig::new([in_c, out_c], [k, k])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
        .with_bias(false)
        .with_initializer(Initializer::KaimingNormal {
            gain: 2f64.sqrt(),
            fan_out_only: true,
        })
        .init(device)
}
