//! Shared checks for the unit tests of the network modules: gradient coverage and weight copies
//! across backends.

use burn::backend::{Autodiff, NdArray};
use burn::module::{Module, ModuleVisitor, Param};
use burn::prelude::*;
use burn::tensor::backend::AutodiffBackend;
use burn_store::ModuleSnapshot;

/// The autodiff backend the gradient tests run on.
pub(crate) type TestAutodiff = Autodiff<NdArray<f32>>;

struct GradCheck<'a> {
    grads: &'a <TestAutodiff as AutodiffBackend>::Gradients,
    checked: usize,
    missing: Vec<String>,
    /// The module path of the parameter being visited, so that a failure names it.
    path: Vec<String>,
}

/// Burn's multi-head attention always has a key bias. It adds the same score to every key of a
/// query, which the softmax cancels, so its gradient is zero but for rounding: it is not checked.
const SHIFT_INVARIANT: &str = "self_attention.key.bias";

impl ModuleVisitor<TestAutodiff> for GradCheck<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<TestAutodiff, D>>) {
        let value = param.val();
        let path = self.path.join(".");
        // Running statistics are visited too but never require gradients.
        if !value.is_require_grad() || path.ends_with(SHIFT_INVARIANT) {
            return;
        }
        self.checked += 1;
        let magnitude = value.grad(self.grads).map(|g| g.abs().sum().into_scalar());
        match magnitude {
            Some(m) if m.is_finite() && m > 0.0 => {}
            other => self
                .missing
                .push(format!("{path} {:?}: {other:?}", value.dims())),
        }
    }

    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }
}

/// Asserts that every trainable parameter of `module` has a finite, non-zero gradient and returns
/// how many parameter tensors were checked (all but the attention key biases Burn adds, which
/// cannot learn).
pub(crate) fn assert_every_param_has_grad<M: Module<TestAutodiff>>(
    module: &M,
    grads: &<TestAutodiff as AutodiffBackend>::Gradients,
) -> usize {
    let mut check = GradCheck {
        grads,
        checked: 0,
        missing: Vec::new(),
        path: Vec::new(),
    };
    module.visit(&mut check);
    assert!(
        check.missing.is_empty(),
        "parameters without gradient: {:#?}",
        check.missing
    );
    check.checked
}

/// Copies every tensor of `from` into `to` (same architecture, possibly another backend).
pub(crate) fn copy_weights<B1, B2, M1, M2>(from: &M1, to: &mut M2)
where
    B1: Backend,
    B2: Backend,
    M1: ModuleSnapshot<B1>,
    M2: ModuleSnapshot<B2>,
{
    let result = to.apply(from.collect(None, None, false), None, None, false);
    assert!(
        result.errors.is_empty() && result.missing.is_empty() && result.unused.is_empty(),
        "{result}"
    );
}

/// Adds N(0, std) noise to every trainable float parameter: a network one step past its
/// initialisation, where zero-initialised heads no longer hide the layers before them from the
/// gradient.
pub(crate) fn jitter_params<B: Backend, M: Module<B>>(module: M, std: f64) -> M {
    struct Jitter(f64);
    impl<B: Backend> burn::module::ModuleMapper<B> for Jitter {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<B, D>>) -> Param<Tensor<B, D>> {
            let (id, tensor, mapper) = param.consume();
            let grad = tensor.is_require_grad();
            let noise = Tensor::random(
                tensor.dims(),
                burn::tensor::Distribution::Normal(0.0, self.0),
                &tensor.device(),
            );
            let moved = (tensor + noise).detach().set_require_grad(grad);
            Param::from_mapped_value(id, moved, mapper)
        }
    }
    module.map(&mut Jitter(std))
}
