//! Host-side access to the tensors of the CPU backends, shared by the fused CPU kernels.

use burn::tensor::ops::FloatTensor;
use burn::tensor::{Element, backend::Backend};

/// The tensor's elements in row-major order, as `F`.
pub(crate) fn read<B: Backend, F: Element>(tensor: FloatTensor<B>) -> Vec<F> {
    // Host backends complete every read synchronously, so an error here is a backend bug.
    let data = burn::tensor::read_sync(B::float_into_data(tensor))
        .expect("host tensors are always readable");
    match data.as_slice::<F>() {
        Ok(slice) => slice.to_vec(),
        Err(_) => data.iter::<F>().collect(),
    }
}
