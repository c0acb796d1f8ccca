//! The DynamicSSM block (paper Sec. 3.2, Eqs. 5–8), in four switchable stages:
//!
//! 1. distortion field `D` and scale prior `S = σ(·)` from S4 ([`DistortionEstimator`]);
//! 2. `Z = Dconv(D ⊙ S, S4)` ([`DistortionAwareRefinement`]);
//! 3. `Z* = mean over 4 scan directions of S6(Z)` ([`DirectionalS6`]);
//! 4. `F = Fuse(C(S4) ⊕ Z*)` ([`FeatureFusion`]).
//!
//! Table 8 ablates Dconv, SSM and Fusion: with a stage off its modules are not built and its
//! output is its input (`Z = S4`, `Z* = Z`, `F = Z*`).

use burn::prelude::*;

use super::distortion::{DistortionEstimator, DistortionEstimatorConfig};
use super::fusion::{FeatureFusion, FeatureFusionConfig};
use super::refinement::{DistortionAwareRefinement, DistortionAwareRefinementConfig};
use super::s6::{DirectionalS6, DirectionalS6Config};
use crate::ops::TrackerBackend;

/// Configuration of a [`DynamicSsm`] block.
#[derive(Config, Debug)]
pub struct DynamicSsmConfig {
    /// Channels of the input feature map (and of the output).
    pub channels: usize,
    /// Stages (1)+(2): distortion estimation and the deformable refinement.
    #[config(default = true)]
    pub dconv: bool,
    /// Stage (3): the multi-directional S6 layer.
    #[config(default = true)]
    pub ssm: bool,
    /// Stage (4): fusion with the residual CNN branch.
    #[config(default = true)]
    pub fusion: bool,
    /// S6 state size N.
    #[config(default = 16)]
    pub d_state: usize,
    /// S6 inner width = expand · channels.
    #[config(default = 2)]
    pub expand: usize,
}

/// The DynamicSSM block.
#[derive(Module, Debug)]
pub struct DynamicSsm<B: Backend> {
    /// Stage (1), present with `dconv`.
    pub estimator: Option<DistortionEstimator<B>>,
    /// Stage (2), present with `dconv`.
    pub refinement: Option<DistortionAwareRefinement<B>>,
    /// Stage (3), present with `ssm`.
    pub s6: Option<DirectionalS6<B>>,
    /// Stage (4), present with `fusion`.
    pub fusion: Option<FeatureFusion<B>>,
}

impl DynamicSsmConfig {
    /// Builds the enabled stages.
    pub fn init<B: Backend>(&self, device: &B::Device) -> DynamicSsm<B> {
        let c = self.channels;
        DynamicSsm {
            estimator: self
                .dconv
                .then(|| DistortionEstimatorConfig::new(c).init(device)),
            refinement: self
                .dconv
                .then(|| DistortionAwareRefinementConfig::new(c).init(device)),
            s6: self.ssm.then(|| {
                DirectionalS6Config::new(c)
                    .with_d_state(self.d_state)
                    .with_expand(self.expand)
                    .init(device)
            }),
            fusion: self
                .fusion
                .then(|| FeatureFusionConfig::new(c).init(device)),
        }
    }
}

impl<B: TrackerBackend> DynamicSsm<B> {
    /// # Shapes
    /// - input S: `[batch, channels, height, width]`
    /// - output F: `[batch, channels, height, width]`
    pub fn forward(&self, s: Tensor<B, 4>) -> Tensor<B, 4> {
        let z = match (&self.estimator, &self.refinement) {
            (Some(estimator), Some(refinement)) => {
                let (d, scale) = estimator.forward(s.clone());
                refinement.forward(d * scale, s.clone())
            }
            _ => s.clone(),
        };
        let z_star = match &self.s6 {
            Some(s6) => s6.forward(z),
            None => z,
        };
        match &self.fusion {
            Some(fusion) => fusion.forward(s, z_star),
            None => z_star,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use burn::backend::{Autodiff, NdArray};
    use burn::module::{ModuleVisitor, Param};
    use burn::tensor::Distribution;
    use burn::tensor::backend::AutodiffBackend;
    use burn::tensor::cast::ToElement;

    type A = Autodiff<NdArray>;

    /// Walks a module's trainable parameters and names (by module path) those whose gradient
    /// is missing or all zero. Running statistics (not trainable) are skipped.
    pub(crate) struct GradientAudit<'a, B: AutodiffBackend> {
        pub grads: &'a B::Gradients,
        pub total: usize,
        pub missing: Vec<String>,
        path: Vec<String>,
    }

    impl<'a, B: AutodiffBackend> GradientAudit<'a, B> {
        pub(crate) fn new(grads: &'a B::Gradients) -> Self {
            GradientAudit {
                grads,
                total: 0,
                missing: vec![],
                path: vec![],
            }
        }
    }

    impl<B: AutodiffBackend> ModuleVisitor<B> for GradientAudit<'_, B> {
        fn enter_module(&mut self, name: &str, _container_type: &str) {
            self.path.push(name.to_string());
        }

        fn exit_module(&mut self, _name: &str, _container_type: &str) {
            self.path.pop();
        }

        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<B, D>>) {
            if !param.val().is_require_grad() {
                return;
            }
            self.total += 1;
            let reached = param
                .val()
                .grad(self.grads)
                .is_some_and(|g| g.abs().sum().into_scalar().to_f64() > 0.0);
            if !reached {
                self.missing
                    .push(format!("{} {:?}", self.path.join("."), param.val().dims()));
            }
        }
    }

    /// Gives the zero-initialised offset and mask predictors random weights. At zero (their
    /// DCNv2 initialisation) no gradient passes back to the distortion estimator until the
    /// first update has moved them, so the audit runs on a block one step past initialisation.
    pub(crate) fn wake_predictors<B: Backend>(mut block: DynamicSsm<B>) -> DynamicSsm<B> {
        if let Some(r) = block.refinement.as_mut() {
            let dev = r.offset.weight.val().device();
            let random = |dims: [usize; 4]| {
                Param::from_tensor(Tensor::random(dims, Distribution::Normal(0.0, 0.1), &dev))
            };
            r.offset.weight = random(r.offset.weight.val().dims());
            r.mask.weight = random(r.mask.weight.val().dims());
        }
        block
    }

    fn config(dconv: bool, ssm: bool, fusion: bool) -> DynamicSsmConfig {
        DynamicSsmConfig::new(6)
            .with_dconv(dconv)
            .with_ssm(ssm)
            .with_fusion(fusion)
            .with_d_state(4)
    }

    /// Every switch combination of Table 8.
    fn combinations() -> Vec<(bool, bool, bool)> {
        (0..8)
            .map(|i| (i & 1 != 0, i & 2 != 0, i & 4 != 0))
            .collect()
    }

    #[test]
    fn every_switch_combination_keeps_the_shape_and_trains_every_parameter() {
        let dev = Default::default();
        for (dconv, ssm, fusion) in combinations() {
            let block = wake_predictors(config(dconv, ssm, fusion).init::<A>(&dev));
            assert_eq!(block.estimator.is_some(), dconv);
            assert_eq!(block.s6.is_some(), ssm);
            assert_eq!(block.fusion.is_some(), fusion);
            let x = Tensor::<A, 4>::random([2, 6, 4, 5], Distribution::Normal(0.0, 1.0), &dev)
                .require_grad();
            let y = block.forward(x.clone());
            assert_eq!(y.dims(), [2, 6, 4, 5], "{dconv} {ssm} {fusion}");
            let w = Tensor::<A, 4>::random([2, 6, 4, 5], Distribution::Normal(0.0, 1.0), &dev);
            let grads = (y * w).sum().backward();
            let mut audit = GradientAudit::<A>::new(&grads);
            block.visit(&mut audit);
            assert!(
                audit.missing.is_empty(),
                "switches {dconv} {ssm} {fusion}: no gradient for {:?}",
                audit.missing
            );
            assert!(x.grad(&grads).is_some());
            if !(dconv || ssm || fusion) {
                assert_eq!(audit.total, 0);
            }
        }
    }
}
