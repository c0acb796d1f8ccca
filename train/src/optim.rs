//! The optimizer step: AdamW (explicit ε and weight decay) with global-norm gradient clipping
//! and a separate learning rate for the backbone.

use burn::module::{ModuleVisitor, Param, ParamId};
use burn::optim::adaptor::OptimizerAdaptor;
use burn::optim::{AdamW, AdamWConfig, GradientsParams, Optimizer};
use burn::prelude::*;
use burn::tensor::backend::AutodiffBackend;
use omnitrack_model::OmniTrack;
use serde::{Deserialize, Serialize};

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

/// Scales every gradient of `model` by `factor`.
fn scale_grads<B: AutodiffBackend>(model: &OmniTrack<B>, grads: &mut GradientsParams, factor: f64) {
    let mut ids = Ids(Vec::new());
    Module::<B>::visit(model, &mut ids);
    for (id, dims) in ids.0 {
        match dims {
            1 => rescale::<B::InnerBackend, 1>(grads, id, factor),
            2 => rescale::<B::InnerBackend, 2>(grads, id, factor),
            3 => rescale::<B::InnerBackend, 3>(grads, id, factor),
            4 => rescale::<B::InnerBackend, 4>(grads, id, factor),
            5 => rescale::<B::InnerBackend, 5>(grads, id, factor),
            _ => {}
        }
    }
}

fn rescale<B: Backend, const D: usize>(grads: &mut GradientsParams, id: ParamId, factor: f64) {
    if let Some(g) = grads.remove::<B, D>(id) {
        grads.register::<B, D>(id, g * factor);
    }
}

/// One optimizer update from the raw gradients of a backward pass: clips the global gradient
/// norm, then steps the backbone at `backbone_lr` and everything else at `lr`. Returns the
/// model and the gradient norm before clipping.
pub fn apply<B: AutodiffBackend>(
    config: &OptimConfig,
    optim: &mut TrainOptimizer<B>,
    model: OmniTrack<B>,
    mut raw: B::Gradients,
    lr: f64,
    backbone_lr: f64,
) -> (OmniTrack<B>, f64) {
    let mut backbone = GradientsParams::from_module(&mut raw, &model.backbone);
    let mut rest = GradientsParams::from_grads(raw, &model);
    let norm = (grad_norm(&model, &backbone).powi(2) + grad_norm(&model, &rest).powi(2)).sqrt();
    if config.max_grad_norm > 0.0 && norm > config.max_grad_norm {
        let factor = config.max_grad_norm / norm;
        scale_grads(&model, &mut backbone, factor);
        scale_grads(&model, &mut rest, factor);
    }
    let model = optim.step(lr, model, rest);
    let model = optim.step(backbone_lr, model, backbone);
    (model, norm)
}
