//! BatchNorm with batch statistics (training), computed on `[batch · channels, pixels]` rows.
//!
//! The function is Burn's `BatchNorm::forward` in training mode (Ioffe & Szegedy, 2015: biased
//! batch variance, running averages with the module's momentum), on the same parameters. Only
//! the tensor layout differs. Burn's version broadcasts `[1, C, 1, 1]` statistics over
//! `[N, C, H, W]` in five element-wise ops, and on Flex these (and their gradients) take the
//! per-element strided path. Here every per-channel quantity is a `[N · C, 1]` column beside
//! contiguous `[N · C, H · W]` rows: the row-broadcast kernels run, and the normalisation is one
//! multiply and one add with a per-channel scale and shift folded on the small tensors. With
//! this the small preset's training step on Flex is 12 % faster (docs/results.md, "Training").

use burn::nn::BatchNorm;
use burn::prelude::*;

/// BatchNorm of `x` with its batch statistics; updates `bn`'s running mean and variance.
///
/// # Shapes
/// - `x`: `[batch, channels, height, width]`
/// - output: the same
pub(crate) fn batch_norm_train<B: Backend>(bn: &BatchNorm<B>, x: Tensor<B, 4>) -> Tensor<B, 4> {
    normalise_by_batch(bn, x, true)
}

/// BatchNorm of `x` with its own statistics, leaving `bn`'s running averages as they are: at
/// inference, each frame is normalised as batch-1 training normalised it.
///
/// # Shapes
/// - `x`: `[batch, channels, height, width]`
/// - output: the same
pub(crate) fn batch_norm_own<B: Backend>(bn: &BatchNorm<B>, x: Tensor<B, 4>) -> Tensor<B, 4> {
    normalise_by_batch(bn, x, false)
}

fn normalise_by_batch<B: Backend>(
    bn: &BatchNorm<B>,
    x: Tensor<B, 4>,
    update_running_averages: bool,
) -> Tensor<B, 4> {
    let [n, c, h, w] = x.dims();
    let rows = x.reshape([n * c, h * w]);
    let mean = channel_mean(rows.clone(), n, c);
    let centred = rows.clone() - per_row(mean.clone(), n);
    let var = channel_mean(centred.square(), n, c);
    if update_running_averages {
        update_running(bn, mean.clone(), var.clone());
    }

    let scale = bn.gamma.val() / (var + bn.epsilon).sqrt();
    let shift = bn.beta.val() - mean * scale.clone();
    rows_affine(rows, scale, shift).reshape([n, c, h, w])
}

/// `x · scale + shift` per channel, on the same `[batch · channels, pixels]` rows.
///
/// # Shapes
/// - `x`: `[batch, channels, height, width]`; `scale`, `shift`: `[channels]`
/// - output: the same as `x`
pub(crate) fn channel_affine<B: Backend>(
    x: Tensor<B, 4>,
    scale: Tensor<B, 1>,
    shift: Tensor<B, 1>,
) -> Tensor<B, 4> {
    let [n, c, h, w] = x.dims();
    rows_affine(x.reshape([n * c, h * w]), scale, shift).reshape([n, c, h, w])
}

/// `rows · scale + shift`, the per-channel vectors broadcast as `[batch · channels, 1]` columns.
fn rows_affine<B: Backend>(
    rows: Tensor<B, 2>,
    scale: Tensor<B, 1>,
    shift: Tensor<B, 1>,
) -> Tensor<B, 2> {
    let n = rows.dims()[0] / scale.dims()[0].max(1);
    rows * per_row(scale, n) + per_row(shift, n)
}

/// The mean over the batch and the pixels of each channel.
///
/// # Shapes
/// - `rows`: `[batch · channels, pixels]`
/// - output: `[channels]`
fn channel_mean<B: Backend>(rows: Tensor<B, 2>, n: usize, c: usize) -> Tensor<B, 1> {
    rows.mean_dim(1).reshape([n, c]).mean_dim(0).reshape([c])
}

/// A per-channel vector as the `[batch · channels, 1]` column that broadcasts over the rows.
fn per_row<B: Backend>(v: Tensor<B, 1>, n: usize) -> Tensor<B, 2> {
    let c = v.dims()[0];
    v.reshape([1, c]).repeat_dim(0, n).reshape([n * c, 1])
}

/// Burn's running-average update: `running ← (1 − momentum) · running + momentum · batch`.
fn update_running<B: Backend>(bn: &BatchNorm<B>, mean: Tensor<B, 1>, var: Tensor<B, 1>) {
    let device = mean.device();
    // Both detached: a running state read back from a record is a tracked tensor, and blending
    // it undetached would chain every step's update into one graph that is never freed.
    let blend = |running: Tensor<B, 1>, batch: Tensor<B, 1>| {
        running
            .detach()
            .to_device(&device)
            .mul_scalar(1.0 - bn.momentum)
            + batch.detach().mul_scalar(bn.momentum)
    };
    bn.running_mean
        .update(blend(bn.running_mean.value_sync(), mean));
    bn.running_var
        .update(blend(bn.running_var.value_sync(), var));
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::{Autodiff, NdArray};
    use burn::nn::BatchNormConfig;
    use burn::tensor::{Distribution, Tolerance};

    type B = Autodiff<NdArray<f32>>;

    /// A norm with non-trivial γ and β, and a copy of it.
    fn norms(c: usize, device: &burn::tensor::Device<B>) -> (BatchNorm<B>, BatchNorm<B>) {
        let mut bn = BatchNormConfig::new(c).init::<B>(device);
        let random = |lo, hi| Tensor::<B, 1>::random([c], Distribution::Uniform(lo, hi), device);
        bn.gamma = burn::module::Param::from_tensor(random(0.5, 1.5));
        bn.beta = burn::module::Param::from_tensor(random(-0.5, 0.5));
        let copy = bn.clone();
        (bn, copy)
    }

    fn assert_close<const D: usize>(a: Tensor<B, D>, b: Tensor<B, D>) {
        a.into_data()
            .assert_approx_eq::<f32>(&b.into_data(), Tolerance::absolute(1e-5));
    }

    fn matches_burn(n: usize) {
        let device = Default::default();
        let (ours, burns) = norms(3, &device);
        let x = Tensor::<B, 4>::random([n, 3, 5, 7], Distribution::Normal(0.4, 2.0), &device)
            .require_grad();
        // A fixed random weighting so that the input gradient is not the zero that a plain sum
        // through a normalisation gives.
        let weight = Tensor::<B, 4>::random([n, 3, 5, 7], Distribution::Default, &device);
        let a = batch_norm_train(&ours, x.clone());
        let b = burns.forward(x.clone());
        assert_close(a.clone(), b.clone());

        let ga = (a * weight.clone()).sum().backward();
        let gb = (b * weight).sum().backward();
        let grad = |t: &Tensor<B, 4>, g| t.grad(g).map(Tensor::<B, 4>::from_inner);
        assert_close(grad(&x, &ga).unwrap(), grad(&x, &gb).unwrap());
        for (p, q) in [(&ours.gamma, &burns.gamma), (&ours.beta, &burns.beta)] {
            let ga = p.val().grad(&ga).unwrap();
            let gb = q.val().grad(&gb).unwrap();
            ga.into_data()
                .assert_approx_eq::<f32>(&gb.into_data(), Tolerance::absolute(1e-4));
        }
        assert_close(ours.running_mean.value(), burns.running_mean.value());
        assert_close(ours.running_var.value(), burns.running_var.value());
    }

    #[test]
    fn matches_burns_batchnorm_at_batch_one() {
        matches_burn(1);
    }

    #[test]
    fn matches_burns_batchnorm_over_a_batch() {
        matches_burn(3);
    }

    #[test]
    fn running_statistics_read_back_from_a_record_stay_untracked() {
        use burn::module::Module;
        use burn::nn::BatchNormRecord;
        use burn::record::{BinBytesRecorder, FullPrecisionSettings, Recorder};
        let device = Default::default();
        let (bn, _) = norms(3, &device);
        let recorder = BinBytesRecorder::<FullPrecisionSettings>::default();
        let bytes = recorder.record(bn.clone().into_record(), ()).unwrap();
        let record: BatchNormRecord<B> = recorder.load(bytes, &device).unwrap();
        // Burn reads every float tensor of a record back as a leaf that requires a gradient.
        let read_back = record.running_mean.val();
        assert!(read_back.is_require_grad());
        let loaded = bn.load_record(record);
        for _ in 0..2 {
            let x = Tensor::<B, 4>::random([2, 3, 4, 4], Distribution::Default, &device);
            drop(batch_norm_train(&loaded, x));
        }
        // Tracked, the running mean would link every training step into one graph kept alive by
        // the module: the autodiff bookkeeping, and so each step, would grow without end.
        let grads = loaded.running_mean.value_sync().sum().backward();
        assert!(read_back.grad(&grads).is_none());
    }

    #[test]
    fn normalises_each_channel_to_beta_and_gamma() {
        let device = Default::default();
        let (bn, _) = norms(2, &device);
        let x = Tensor::<B, 4>::random([2, 2, 4, 6], Distribution::Normal(3.0, 5.0), &device);
        let y = batch_norm_train(&bn, x)
            .swap_dims(0, 1)
            .reshape([2, 2 * 24]);
        let (var, mean) = y.var_mean_bias(1);
        assert_close(mean.reshape([2]), bn.beta.val());
        let gamma = bn.gamma.val();
        // Var(γ · x̂) = γ² · σ² / (σ² + ε), which is γ² within 1e-5 here.
        assert_close(var.reshape([2]), gamma.clone() * gamma);
    }
}
