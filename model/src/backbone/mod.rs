//! The image backbone: a ResNet returning the stride-8/16/32 maps S3, S4, S5, and the loader of
//! torchvision ImageNet weights.
//!
//! The paper gives the backbone no equation (Sec. 5.1, implementation details: a ResNet-50, He
//! et al. 2016). Its box:
//! - Fig. 3, "shared backbone", `{S3, S4, S5}` of frame t — [`resnet::ResNet::forward`], whose
//!   stages are [`block::ResidualBlock`]s with their BatchNorms in a [`norm::BatchNormMode`].

pub(crate) mod batch_stats;
pub(crate) mod block;
pub(crate) mod norm;
pub(crate) mod precise_stats;
pub(crate) mod resnet;
pub(crate) mod torchvision;

pub use norm::BatchNormMode;
pub use resnet::ResNet;
pub(crate) use resnet::{ResNetConfig, ResNetDepth, ResNetError};
pub use torchvision::{TorchvisionLoad, WeightsError};
