//! Sine position embeddings (Vaswani et al. 2017; the 2-D form of DETR, Carion et al. 2020, and
//! the box form of DAB-DETR, Liu et al. 2022): each normalised coordinate `u` becomes `f`
//! features `sin(2π·u / T^(2⌊k/2⌋/f) + (k mod 2)·π/2)`, k = 0…f−1, T = 10000 — alternating sine
//! and cosine, with frequencies shared by each sine/cosine pair.

use std::f64::consts::PI;

use burn::prelude::*;

use super::TransformerError;

/// The temperature T of the frequency ladder.
const TEMPERATURE: f64 = 10_000.0;

/// Embeds each of the K coordinates of every row into `features` channels.
///
/// # Shapes
/// - `coords`: `[B, N, K]`, normalised
/// - returns `[B, N, K·features]`, coordinate-major
fn sine_embed<B: Backend>(coords: Tensor<B, 3>, features: usize) -> Tensor<B, 3> {
    let [b, n, k] = coords.dims();
    let device = coords.device();
    let (scale, phase): (Vec<f32>, Vec<f32>) = (0..features)
        .map(|i| {
            let exponent = (2 * (i / 2)) as f64 / features as f64;
            let scale = 2.0 * PI / TEMPERATURE.powf(exponent);
            let phase = if i % 2 == 1 { PI / 2.0 } else { 0.0 };
            (scale as f32, phase as f32)
        })
        .unzip();
    let scale = Tensor::<B, 1>::from_floats(scale.as_slice(), &device).reshape([1, 1, features]);
    let phase = Tensor::<B, 1>::from_floats(phase.as_slice(), &device).reshape([1, 1, features]);
    (coords.reshape([b, n * k, 1]) * scale + phase)
        .sin()
        .reshape([b, n, k * features])
}

/// The 2-D sine position embedding of a feature map: the first d/2 channels encode the
/// normalised row centre `(y + 0.5)/H`, the last d/2 the column centre `(x + 0.5)/W`.
///
/// # Shapes
/// - `map`: `[B, d, H, W]` (only its shape and device are used), d even
/// - returns `[B, d, H, W]`
pub(crate) fn sine_position_map<B: Backend>(
    map: &Tensor<B, 4>,
) -> Result<Tensor<B, 4>, TransformerError> {
    let [b, d, h, w] = map.dims();
    if d == 0 || !d.is_multiple_of(2) {
        return Err(TransformerError::InvalidConfig(format!(
            "a 2-D sine position embedding needs an even channel count, got {d}"
        )));
    }
    let device = map.device();
    let centres = pixel_centres::<B>(h, w, &device);
    let yx = Tensor::cat(
        vec![
            centres.clone().slice(s![.., .., 1..2]),
            centres.slice(s![.., .., 0..1]),
        ],
        2,
    );
    let embedding = sine_embed(yx, d / 2)
        .reshape([1, h, w, d])
        .permute([0, 3, 1, 2]);
    Ok(embedding.expand([b, d, h, w]))
}

/// Normalised `(x, y)` centres of the pixels of an `h × w` map, h-major.
///
/// # Shapes
/// - returns `[1, h·w, 2]`
pub(crate) fn pixel_centres<B: Backend>(h: usize, w: usize, device: &B::Device) -> Tensor<B, 3> {
    let axis = |size: usize| {
        (Tensor::<B, 1, Int>::arange(0..size as i64, device).float() + 0.5) / size as f64
    };
    let x = axis(w).reshape([1, w]).expand([h, w]);
    let y = axis(h).reshape([h, 1]).expand([h, w]);
    Tensor::stack::<3>(vec![x, y], 2).reshape([1, h * w, 2])
}

/// The sine embedding of normalised `(cx, cy, w, h)` boxes: each of the four coordinates gets
/// `d/2` channels, so the result has `2d` channels (DAB-DETR's query positional input).
///
/// # Shapes
/// - `boxes`: `[B, Q, 4]`
/// - returns `[B, Q, 2·d_model]`, coordinate-major in the order cx, cy, w, h
pub(crate) fn sine_box_embedding<B: Backend>(
    boxes: Tensor<B, 3>,
    d_model: usize,
) -> Result<Tensor<B, 3>, TransformerError> {
    if d_model == 0 || !d_model.is_multiple_of(2) {
        return Err(TransformerError::InvalidConfig(format!(
            "a box sine embedding needs an even d_model, got {d_model}"
        )));
    }
    Ok(sine_embed(boxes, d_model / 2))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;

    type Nd = NdArray<f32>;

    fn values<const D: usize>(t: Tensor<Nd, D>) -> Vec<f32> {
        t.into_data().to_vec::<f32>().unwrap()
    }

    #[test]
    fn map_embedding_encodes_row_then_column_centres() {
        let device = Default::default();
        let (h, w, d) = (2, 3, 8);
        let map = Tensor::<Nd, 4>::zeros([2, d, h, w], &device);
        let pos = sine_position_map(&map).unwrap();
        assert_eq!(pos.dims(), [2, d, h, w]);
        let v = values(pos);
        let at = |b: usize, c: usize, y: usize, x: usize| v[((b * d + c) * h + y) * w + x];
        let two_pi = 2.0 * std::f32::consts::PI;
        for y in 0..h {
            for x in 0..w {
                let (cy, cx) = ((y as f32 + 0.5) / h as f32, (x as f32 + 0.5) / w as f32);
                // Channel 0: sin(2π·cy); 1: cos(2π·cy); 2: sin(2π·cy/T^(2/4)); 4: sin(2π·cx).
                assert!((at(1, 0, y, x) - (two_pi * cy).sin()).abs() < 1e-5);
                assert!((at(0, 1, y, x) - (two_pi * cy).cos()).abs() < 1e-5);
                assert!((at(0, 2, y, x) - (two_pi * cy / 100.0).sin()).abs() < 1e-5);
                assert!((at(0, 4, y, x) - (two_pi * cx).sin()).abs() < 1e-5);
                assert!((at(0, 7, y, x) - (two_pi * cx / 100.0).cos()).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn box_embedding_has_two_d_channels_per_box() {
        let device = Default::default();
        let boxes = Tensor::<Nd, 3>::from_data(
            TensorData::new(vec![0.5f32, 0.25, 0.1, 0.2, 0.9, 0.3, 0.4, 0.6], [1, 2, 4]),
            &device,
        );
        let emb = sine_box_embedding(boxes, 6).unwrap();
        assert_eq!(emb.dims(), [1, 2, 12]);
        let v = values(emb);
        // Box 1, coordinate w = 0.4: channels 6..9, the first a sine at the base frequency.
        let two_pi = 2.0 * std::f32::consts::PI;
        assert!((v[12 + 6] - (two_pi * 0.4).sin()).abs() < 1e-5);
        assert!((v[12 + 7] - (two_pi * 0.4).cos()).abs() < 1e-5);
        let t = 10_000f32.powf(2.0 / 3.0);
        assert!((v[12 + 8] - (two_pi * 0.4 / t).sin()).abs() < 1e-5);
    }

    #[test]
    fn odd_widths_are_rejected() {
        let device = Default::default();
        assert!(sine_position_map(&Tensor::<Nd, 4>::zeros([1, 5, 2, 2], &device)).is_err());
        assert!(sine_box_embedding(Tensor::<Nd, 3>::zeros([1, 2, 4], &device), 7).is_err());
    }

    #[test]
    fn centres_are_h_major() {
        let c = values(pixel_centres::<Nd>(2, 3, &Default::default()));
        assert_eq!(c.len(), 12);
        // Token 4 = row 1, column 1.
        assert!((c[8] - 0.5).abs() < 1e-6 && (c[9] - 0.75).abs() < 1e-6);
    }
}
