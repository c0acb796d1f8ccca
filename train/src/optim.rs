//! The optimizer step: AdamW (explicit ε and weight decay) with global-norm gradient clipping
//! and a separate learning rate for the backbone.

use burn::module::{ModuleVisitor, Param, ParamId};
use burn::optim::adaptor::OptimizerAdaptor;
use burn::optim::{AdamW, AdamWConfig, GradientsParams, Optimizer};
use burn::prelude::*;
use burn::tensor::backend::AutodiffBackend;
use omnitrack_model::OmniTrack;
use serde::{Deserialize, Serialize};

/// Runs `$body` with the const `$d` set to `dims` (the ranks the network's parameters have).
macro_rules! for_rank {
    ($dims:expr, |$d:ident| $body:block) => {
        match $dims {
            1 => {
                const $d: usize = 1;
                $body
            }
            2 => {
                const $d: usize = 2;
                $body
            }
            3 => {
                const $d: usize = 3;
                $body
            }
            4 => {
                const $d: usize = 4;
                $body
            }
            5 => {
                const $d: usize = 5;
                $body
            }
            _ => {}
        }
    };
}
pub(crate) use for_rank;

/// Optimizer settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OptimConfig {
    /// AdamW weight decay (decoupled).
    pub weight_decay: f64,
    /// AdamW ε.
    pub epsilon: f64,
    /// Global gradient-norm bound; `0` disables clipping.
    pub max_grad_norm: f64,
}

impl Default for OptimConfig {
    fn default() -> Self {
        Self {
            weight_decay: 1e-4,
            epsilon: 1e-8,
            max_grad_norm: 0.1,
        }
    }
}

/// The optimizer type of the training loop.
pub type TrainOptimizer<B> = OptimizerAdaptor<AdamW, OmniTrack<B>, B>;

impl OptimConfig {
    /// Builds AdamW (β = 0.9, 0.999).
    pub fn init<B: AutodiffBackend>(&self) -> TrainOptimizer<B> {
        AdamWConfig::new()
            .with_weight_decay(self.weight_decay as f32)
            .with_epsilon(self.epsilon as f32)
            .init()
    }
}

/// Sums the squares of the gradients of a module's parameters.
struct SquaredNorm<'a, B: AutodiffBackend> {
    grads: &'a GradientsParams,
    sum: f64,
    _backend: std::marker::PhantomData<B>,
}

impl<B: AutodiffBackend> ModuleVisitor<B> for SquaredNorm<'_, B> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<B, D>>) {
        if let Some(g) = self.grads.get::<B::InnerBackend, D>(param.id) {
            self.sum += g.powf_scalar(2.0).sum().into_scalar().elem::<f64>();
        }
    }
}

/// Collects the parameter ids of a module.
struct Ids(Vec<(ParamId, usize)>);

impl<B: Backend> ModuleVisitor<B> for Ids {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<B, D>>) {
        self.0.push((param.id, D));
    }
}

/// Global L2 norm of all gradients of `model`.
pub(crate) fn grad_norm<B: AutodiffBackend>(model: &OmniTrack<B>, grads: &GradientsParams) -> f64 {
    let mut visitor = SquaredNorm::<B> {
        grads,
        sum: 0.0,
        _backend: std::marker::PhantomData,
    };
    model.visit(&mut visitor);
    visitor.sum.sqrt()
}

/// The gradients of a backward pass, by parameter of `model`.
pub fn gradients<B: AutodiffBackend>(model: &OmniTrack<B>, raw: B::Gradients) -> GradientsParams {
    GradientsParams::from_grads(raw, model)
}

/// The ids and ranks of a module's parameters.
fn param_ids<B: Backend, M: Module<B>>(module: &M) -> Vec<(ParamId, usize)> {
    let mut ids = Ids(Vec::new());
    module.visit(&mut ids);
    ids.0
}

/// Scales every gradient of `model` by `factor`.
pub fn scale_grads<B: AutodiffBackend>(
    model: &OmniTrack<B>,
    grads: &mut GradientsParams,
    factor: f64,
) {
    for (id, dims) in param_ids::<B, _>(model) {
        for_rank!(dims, |D| {
            if let Some(g) = grads.remove::<B::InnerBackend, D>(id) {
                grads.register::<B::InnerBackend, D>(id, g * factor);
            }
        });
    }
}

/// Moves the gradients of `module`'s parameters out of `grads`.
fn split_off<B: AutodiffBackend, M: Module<B>>(
    module: &M,
    grads: &mut GradientsParams,
) -> GradientsParams {
    let mut part = GradientsParams::new();
    for (id, dims) in param_ids::<B, _>(module) {
        for_rank!(dims, |D| {
            if let Some(g) = grads.remove::<B::InnerBackend, D>(id) {
                part.register::<B::InnerBackend, D>(id, g);
            }
        });
    }
    part
}

/// One optimizer update from the gradients of a step (one clip's, or the mean of several):
/// clips the global gradient norm, then steps the backbone at `backbone_lr` and everything
/// else at `lr`. Returns the model and the gradient norm before clipping.
pub fn apply<B: AutodiffBackend>(
    config: &OptimConfig,
    optim: &mut TrainOptimizer<B>,
    model: OmniTrack<B>,
    mut grads: GradientsParams,
    lr: f64,
    backbone_lr: f64,
) -> (OmniTrack<B>, f64) {
    let norm = grad_norm(&model, &grads);
    if config.max_grad_norm > 0.0 && norm > config.max_grad_norm {
        scale_grads(&model, &mut grads, config.max_grad_norm / norm);
    }
    let backbone = split_off(&model.backbone, &mut grads);
    let model = optim.step(lr, model, grads);
    let model = optim.step(backbone_lr, model, backbone);
    (model, norm)
}
