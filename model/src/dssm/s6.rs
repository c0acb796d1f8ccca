//! The multi-directional S6 layer of the DynamicSSM block (Eq. 7): a Mamba selective-scan layer
//! run along four scan orders of the feature map and averaged.
//!
//! Per direction `k` (row-major, column-major, and both reversed): in-projection to `x` and the
//! gate `z`, depthwise 3×3 conv + SiLU on `x`, a per-direction projection of the sequence to
//! `(Δ_low, B, C)`, `Δ = W_Δ[k] Δ_low` (bias and softplus inside the scan), the selective scan
//! with `A = −exp(A_log)` and skip `D`; then the four outputs are mapped back to the image order
//! and averaged, LayerNorm, multiplied by SiLU(z), out-projection. Shapes and initialisation as
//! the reference code's SS2D (§3.3–3.4), with the paper's mean over directions instead of a sum.

use burn::module::Param;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::activation::silu;
use burn::tensor::{Distribution, TensorPrimitive};

use crate::ops::selective_scan::{ScanInputs, SelectiveScanBackend};

/// Number of scan directions.
pub(crate) const DIRECTIONS: usize = 4;

/// Configuration of a [`DirectionalS6`] layer.
#[derive(Config, Debug)]
pub(crate) struct DirectionalS6Config {
    /// Channels of the input and output feature map.
    pub d_model: usize,
    /// State size N of each channel.
    #[config(default = 16)]
    pub d_state: usize,
    /// Inner width D = expand · d_model.
    #[config(default = 2)]
    pub expand: usize,
    /// Kernel size of the depthwise convolution (odd).
    #[config(default = 3)]
    pub d_conv: usize,
    /// Rank of the Δ projection; `None` gives ⌈d_model / 16⌉ as Mamba.
    #[config(default = "None")]
    pub dt_rank: Option<usize>,
    /// Smallest initial time step.
    #[config(default = 1e-3)]
    pub dt_min: f64,
    /// Largest initial time step.
    #[config(default = 0.1)]
    pub dt_max: f64,
    /// Lower clamp of the initial time step.
    #[config(default = 1e-4)]
    pub dt_init_floor: f64,
    /// LayerNorm epsilon.
    #[config(default = 1e-5)]
    pub norm_eps: f64,
}

/// Mamba's S6 layer over four scan directions of a 2-D map.
#[derive(Module, Debug)]
pub struct DirectionalS6<B: Backend> {
    /// d_model → 2·D (x and gate z), no bias.
    pub in_proj: Linear<B>,
    /// Depthwise conv on x.
    pub conv: Conv2d<B>,
    /// Per-direction projection to (Δ_low, B, C): `[K, R + 2N, D]`.
    pub x_proj: Param<Tensor<B, 3>>,
    /// Per-direction Δ up-projection: `[K, D, R]`.
    pub dt_proj: Param<Tensor<B, 3>>,
    /// Δ bias: `[K·D]`.
    pub dt_bias: Param<Tensor<B, 1>>,
    /// `A_log`: `[K·D, N]`.
    pub a_log: Param<Tensor<B, 2>>,
    /// Skip weight D: `[K·D]`.
    pub d_skip: Param<Tensor<B, 1>>,
    /// LayerNorm over D.
    pub out_norm: LayerNorm<B>,
    /// D → d_model, no bias.
    pub out_proj: Linear<B>,
    d_inner: usize,
    d_state: usize,
    dt_rank: usize,
}

impl DirectionalS6Config {
    /// Rank of the Δ projection.
    pub(crate) fn rank(&self) -> usize {
        self.dt_rank.unwrap_or(self.d_model.div_ceil(16)).max(1)
    }

    /// Initialises the layer as Mamba: `A_log = ln(1..N)`, `D = 1`, Δ bias = softplus⁻¹ of a
    /// log-uniform time step in `[dt_min, dt_max]`, projections uniform with Linear's bound.
    pub(crate) fn init<B: Backend>(&self, device: &B::Device) -> DirectionalS6<B> {
        let (d_inner, n, r) = (self.expand * self.d_model, self.d_state, self.rank());
        let kd = DIRECTIONS * d_inner;
        let uniform = |dims: [usize; 3], bound: f64| {
            Param::from_tensor(Tensor::random(
                dims,
                Distribution::Uniform(-bound, bound),
                device,
            ))
        };
        let pad = self.d_conv / 2;
        let a_log: Vec<f32> = (0..kd)
            .flat_map(|_| (1..=n).map(|i| (i as f32).ln()))
            .collect();
        DirectionalS6 {
            in_proj: LinearConfig::new(self.d_model, 2 * d_inner)
                .with_bias(false)
                .init(device),
            conv: Conv2dConfig::new([d_inner, d_inner], [self.d_conv, self.d_conv])
                .with_groups(d_inner)
                .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
                .init(device),
            x_proj: uniform(
                [DIRECTIONS, r + 2 * n, d_inner],
                (d_inner as f64).powf(-0.5),
            ),
            dt_proj: uniform([DIRECTIONS, d_inner, r], (r as f64).powf(-0.5)),
            dt_bias: Param::from_tensor(self.dt_bias_init(kd, device)),
            a_log: Param::from_tensor(Tensor::from_data(TensorData::new(a_log, [kd, n]), device)),
            d_skip: Param::from_tensor(Tensor::ones([kd], device)),
            out_norm: LayerNormConfig::new(d_inner)
                .with_epsilon(self.norm_eps)
                .init(device),
            out_proj: LinearConfig::new(d_inner, self.d_model)
                .with_bias(false)
                .init(device),
            d_inner,
            d_state: n,
            dt_rank: r,
        }
    }

    /// softplus⁻¹(dt) = dt + ln(1 − e^{−dt}) for dt = exp(U(ln dt_min, ln dt_max)) ≥ floor,
    /// evaluated in f64 (the log term loses digits in f32 for dt near 1e-4).
    fn dt_bias_init<B: Backend>(&self, count: usize, device: &B::Device) -> Tensor<B, 1> {
        let (lo, hi) = (self.dt_min.ln(), self.dt_max.ln());
        let draw = Tensor::<B, 1>::random([count], Distribution::Uniform(lo, hi), device);
        let bias: Vec<f64> = draw
            .into_data()
            .iter::<f64>()
            .map(|x| {
                let dt = x.exp().max(self.dt_init_floor);
                dt + (-(-dt).exp_m1()).ln()
            })
            .collect();
        Tensor::from_data(TensorData::new(bias, [count]), device)
    }
}

impl<B: SelectiveScanBackend> DirectionalS6<B> {
    /// # Shapes
    /// - input: `[batch, d_model, height, width]`
    /// - output: `[batch, d_model, height, width]`
    pub fn forward(&self, input: Tensor<B, 4>) -> Tensor<B, 4> {
        let [batch, _, height, width] = input.dims();
        let (di, len) = (self.d_inner, height * width);
        let xz = self.in_proj.forward(input.permute([0, 2, 3, 1]));
        let x = xz.clone().narrow(3, 0, di).permute([0, 3, 1, 2]);
        let z = xz.narrow(3, di, di);
        let x = silu(self.conv.forward(x));
        let y = self.scan(to_sequences(x));
        let mean = from_sequences(y.reshape([batch, DIRECTIONS, di, len]), height, width);
        let y = mean.swap_dims(1, 2).reshape([batch, height, width, di]);
        let y = self.out_norm.forward(y) * silu(z);
        self.out_proj.forward(y).permute([0, 3, 1, 2])
    }

    /// Projects the four sequences `[B, K, D, L]` to Δ, B, C and runs the fused scan.
    fn scan(&self, xs: Tensor<B, 4>) -> Tensor<B, 3> {
        let [batch, k, di, len] = xs.dims();
        let (n, r) = (self.d_state, self.dt_rank);
        let per_batch = |w: Tensor<B, 3>| {
            let [k, a, b] = w.dims();
            w.unsqueeze_dim::<4>(0).expand([batch, k, a, b])
        };
        let x_dbl = per_batch(self.x_proj.val()).matmul(xs.clone());
        let dt_low = x_dbl.clone().narrow(2, 0, r);
        let b = x_dbl.clone().narrow(2, r, n);
        let c = x_dbl.narrow(2, r + n, n);
        let delta = per_batch(self.dt_proj.val()).matmul(dt_low);
        let prim = |t: Tensor<B, 3>| t.into_primitive().tensor();
        let inputs = ScanInputs {
            u: prim(xs.reshape([batch, k * di, len])),
            delta: prim(delta.reshape([batch, k * di, len])),
            a_log: self.a_log.val().into_primitive().tensor(),
            b: b.into_primitive().tensor(),
            c: c.into_primitive().tensor(),
            d: self.d_skip.val().into_primitive().tensor(),
            delta_bias: self.dt_bias.val().into_primitive().tensor(),
        };
        // Shapes are consistent by construction, so the unchecked backend call is safe.
        Tensor::from_primitive(TensorPrimitive::Float(B::selective_scan(inputs).y))
    }
}

/// The four scan orders of a map `[B, D, H, W]` as sequences `[B, 4, D, H·W]`: row-major
/// (`l = h·W + w`), column-major (`l = w·H + h`), and both reversed.
pub(crate) fn to_sequences<B: Backend>(x: Tensor<B, 4>) -> Tensor<B, 4> {
    let [batch, d, height, width] = x.dims();
    let len = height * width;
    let rows = x.clone().reshape([batch, d, len]);
    let cols = x.swap_dims(2, 3).reshape([batch, d, len]);
    Tensor::stack::<4>(
        vec![rows.clone(), cols.clone(), rows.flip([2]), cols.flip([2])],
        1,
    )
}

/// Maps the four outputs `[B, 4, D, H·W]` back to row-major order and averages them (Eq. 7):
/// `[B, D, H·W]`.
pub(crate) fn from_sequences<B: Backend>(
    y: Tensor<B, 4>,
    height: usize,
    width: usize,
) -> Tensor<B, 3> {
    let [batch, _, d, len] = y.dims();
    let part = |k: usize| y.clone().narrow(1, k, 1).reshape([batch, d, len]);
    let col_major = (part(1) + part(3).flip([2]))
        .reshape([batch, d, width, height])
        .swap_dims(2, 3)
        .reshape([batch, d, len]);
    (part(0) + part(2).flip([2]) + col_major).div_scalar(DIRECTIONS as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;

    type B = NdArray;

    #[test]
    fn keeps_the_map_shape() {
        let dev = Default::default();
        let layer = DirectionalS6Config::new(6).with_d_state(4).init::<B>(&dev);
        let x = Tensor::<B, 4>::random([2, 6, 3, 5], Distribution::Normal(0.0, 1.0), &dev);
        assert_eq!(layer.forward(x).dims(), [2, 6, 3, 5]);
    }

    #[test]
    fn initialises_as_mamba() {
        let dev = Default::default();
        let cfg = DirectionalS6Config::new(32).with_d_state(4);
        let layer = cfg.init::<B>(&dev);
        assert_eq!(cfg.rank(), 2);
        let a: Vec<f32> = layer.a_log.val().into_data().to_vec().unwrap();
        assert_eq!(a.len(), 4 * 64 * 4);
        for (i, v) in a.iter().enumerate() {
            assert!((v - ((i % 4 + 1) as f32).ln()).abs() < 1e-6);
        }
        let d: Vec<f32> = layer.d_skip.val().into_data().to_vec().unwrap();
        assert!(d.iter().all(|&x| x == 1.0));
        // softplus(bias) recovers a time step in [dt_min, dt_max].
        let bias: Vec<f32> = layer.dt_bias.val().into_data().to_vec().unwrap();
        for b in bias {
            let dt = (b as f64).exp().ln_1p();
            assert!((0.999e-3..=0.1001).contains(&dt), "dt {dt}");
        }
    }

    #[test]
    fn scan_orders_round_trip_and_follow_the_paper() {
        let dev = Default::default();
        let (h, w) = (3, 4);
        let x = Tensor::<B, 4>::random([2, 5, h, w], Distribution::Normal(0.0, 1.0), &dev);
        let seqs = to_sequences(x.clone());
        assert_eq!(seqs.dims(), [2, 4, 5, h * w]);
        let v: Vec<f32> = seqs.clone().into_data().to_vec().unwrap();
        let xv: Vec<f32> = x.clone().into_data().to_vec().unwrap();
        let (b, c, len) = (1, 2, h * w);
        let at_seq = |k: usize, l: usize| v[((b * 4 + k) * 5 + c) * len + l];
        let at_map = |i: usize, j: usize| xv[((b * 5 + c) * h + i) * w + j];
        for i in 0..h {
            for j in 0..w {
                assert_eq!(at_seq(0, i * w + j), at_map(i, j));
                assert_eq!(at_seq(1, j * h + i), at_map(i, j));
                assert_eq!(at_seq(2, len - 1 - (i * w + j)), at_map(i, j));
                assert_eq!(at_seq(3, len - 1 - (j * h + i)), at_map(i, j));
            }
        }
        let back = from_sequences(seqs, h, w);
        let flat: Vec<f32> = back.into_data().to_vec().unwrap();
        for (got, want) in flat.iter().zip(&xv) {
            assert!((got - want).abs() < 1e-6);
        }
    }
}
