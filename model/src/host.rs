//! Moving values between host memory and the network's tensors: frames in, predictions out.

use burn::prelude::*;

use crate::error::ModelError;

/// The values of `t` as `f32` on the host, row-major; the copy leaves any autodiff graph.
///
/// # Shapes
/// - `t`: any; the result has `t.shape().num_elements()` values
pub fn values<B: Backend, const D: usize>(t: Tensor<B, D>) -> Vec<f32> {
    // After `convert::<f32>` the element type always matches, so `to_vec` cannot fail.
    t.detach()
        .into_data()
        .convert::<f32>()
        .to_vec()
        .unwrap_or_default()
}

/// The network input of one prepared frame: its CHW values as a batch of one. A buffer whose
/// length is not `3 · height · width` is an error.
///
/// # Shapes
/// - `chw`: `3 · height · width` values, channel-major
/// - returns `[1, 3, height, width]`
pub fn image_tensor<B: Backend>(
    chw: Vec<f32>,
    [height, width]: [usize; 2],
    device: &B::Device,
) -> Result<Tensor<B, 4>, ModelError> {
    if chw.len() != 3 * height * width {
        return Err(ModelError::InvalidInput(format!(
            "an image of {} values, expected 3×{height}×{width}",
            chw.len()
        )));
    }
    Ok(Tensor::from_data(
        TensorData::new(chw, [1, 3, height, width]),
        device,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;

    type B = NdArray;

    #[test]
    fn image_tensor_keeps_channel_major_order() {
        let chw: Vec<f32> = (0..12).map(|v| v as f32).collect();
        let t = image_tensor::<B>(chw.clone(), [2, 2], &Default::default()).unwrap();
        assert_eq!(t.dims(), [1, 3, 2, 2]);
        // Channel 1, row 1, column 0 is value 4 + 2.
        let v = t.clone().slice([0..1, 1..2, 1..2, 0..1]).into_scalar();
        assert_eq!(v, 6.0);
        assert_eq!(values(t), chw);
    }

    #[test]
    fn image_tensor_rejects_a_buffer_of_the_wrong_length() {
        let err = image_tensor::<B>(vec![0.0; 11], [2, 2], &Default::default()).unwrap_err();
        assert!(
            err.to_string().contains("11 values, expected 3×2×2"),
            "{err}"
        );
    }
}
