//! Box conventions of the network: boxes are normalised `(cx, cy, w, h)` in `[0, 1]`; anchors are
//! refined in logit space.

use burn::prelude::*;

/// Clamped inverse sigmoid, `ln(x / (1 − x))` with `x` clamped to `[eps, 1 − eps]`.
pub(crate) fn inverse_sigmoid<B: Backend, const D: usize>(
    x: Tensor<B, D>,
    eps: f64,
) -> Tensor<B, D> {
    let x = x.clamp(eps, 1.0 - eps);
    (x.clone() / (x.neg() + 1.0)).log()
}

/// `(cx, cy, w, h)` → `(x1, y1, x2, y2)` on the last dimension.
///
/// # Shapes
/// - `b`: `[..., 4]` → `[..., 4]`
pub(crate) fn cxcywh_to_xyxy<B: Backend, const D: usize>(b: Tensor<B, D>) -> Tensor<B, D> {
    let [c, s] = halves(b);
    Tensor::cat(vec![c.clone() - s.clone() * 0.5, c + s * 0.5], D - 1)
}

/// `(x1, y1, x2, y2)` → `(cx, cy, w, h)` on the last dimension.
///
/// # Shapes
/// - `b`: `[..., 4]` → `[..., 4]`
pub(crate) fn xyxy_to_cxcywh<B: Backend, const D: usize>(b: Tensor<B, D>) -> Tensor<B, D> {
    let [lo, hi] = halves(b);
    Tensor::cat(vec![(lo.clone() + hi.clone()) * 0.5, hi - lo], D - 1)
}

/// Splits `[..., 4]` into its first and last two coordinates.
fn halves<B: Backend, const D: usize>(b: Tensor<B, D>) -> [Tensor<B, D>; 2] {
    [b.clone().narrow(D - 1, 0, 2), b.narrow(D - 1, 2, 2)]
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;

    #[test]
    fn conversions_round_trip_and_inverse_sigmoid_inverts() {
        let device = Default::default();
        let b = Tensor::<NdArray, 2>::from_floats(
            [[0.5, 0.4, 0.2, 0.1], [0.1, 0.9, 0.05, 0.2]],
            &device,
        );
        let xyxy = cxcywh_to_xyxy(b.clone());
        xyxy.clone()
            .slice(0..1)
            .into_data()
            .assert_approx_eq::<f32>(
                &TensorData::from([[0.4, 0.35, 0.6, 0.45]]),
                Default::default(),
            );
        xyxy_to_cxcywh(xyxy)
            .into_data()
            .assert_approx_eq::<f32>(&b.clone().into_data(), Default::default());
        let logit = inverse_sigmoid(b.clone(), 1e-5);
        burn::tensor::activation::sigmoid(logit)
            .into_data()
            .assert_approx_eq::<f32>(&b.into_data(), Default::default());
    }
}
