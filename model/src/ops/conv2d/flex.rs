//! Flex's convolution, kept off its direct small-channel path.
//!
//! Flex takes that path for a kernel larger than 1×1 with one group, at most 4 input and at
//! most 16 output channels (`burn-flex` 0.21, `ops/conv.rs`). Zero output channels up to 17
//! send such a convolution to im2col + gemm instead: on the small preset's shapes about 2×
//! faster for the stem's forward pass and 3× for a 16-channel layer's backward pass (`cargo
//! bench -p model --bench conv2d`; docs/results.md, "The first convolutions on Flex"). The
//! added channels cost 1/16 more arithmetic and are dropped from the result.

use burn::backend::Flex;
use burn::tensor::ops::FloatTensorOps;
use burn::tensor::ops::ModuleOps;
use burn::tensor::ops::{ConvOptions, FloatTensor};
use burn::tensor::{Slice, TensorMetadata};

use super::Conv2dBackend;

/// Most input channels of Flex's direct path.
const DIRECT_MAX_IN: usize = 4;
/// Most output channels of Flex's direct path.
const DIRECT_MAX_OUT: usize = 16;

impl Conv2dBackend for Flex {
    fn conv2d_forward(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: Option<FloatTensor<Self>>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        let w = weight.shape().to_vec();
        if !takes_direct_path(x.shape()[1], w[0], [w[2], w[3]], options.groups) {
            return Flex::conv2d(x, weight, bias, options);
        }
        let out = Flex::conv2d(x, widen(weight, 0), bias.map(|b| widen(b, 0)), options);
        narrow(out, 1, w[0])
    }

    fn conv2d_weight_grad(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        output_grad: FloatTensor<Self>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        // Burn convolves `x` with its batch as channels and `output_grad` as the kernel, whose
        // output channels are the weight's (module docs); the kernel is the output map.
        let (w, g) = (weight.shape().to_vec(), output_grad.shape().to_vec());
        if !takes_direct_path(x.shape()[0], w[0], [g[2], g[3]], options.groups) {
            return Flex::conv2d_weight_backward(x, weight, output_grad, options);
        }
        let grad =
            Flex::conv2d_weight_backward(x, widen(weight, 0), widen(output_grad, 1), options);
        narrow(grad, 0, w[0])
    }
}

/// Whether Flex runs a convolution of these sizes on its direct path.
fn takes_direct_path(c_in: usize, c_out: usize, kernel: [usize; 2], groups: usize) -> bool {
    groups == 1 && kernel != [1, 1] && c_in <= DIRECT_MAX_IN && c_out <= DIRECT_MAX_OUT
}

/// `t` with zeros appended along `dim` up to `DIRECT_MAX_OUT + 1` entries.
fn widen(t: FloatTensor<Flex>, dim: usize) -> FloatTensor<Flex> {
    let mut shape = t.shape();
    shape[dim] = DIRECT_MAX_OUT + 1 - shape[dim];
    let zeros = Flex::float_zeros(shape, &Flex::float_device(&t), t.dtype().into());
    Flex::float_cat(vec![t, zeros], dim)
}

/// The first `len` entries of `t` along `dim`.
fn narrow(t: FloatTensor<Flex>, dim: usize, len: usize) -> FloatTensor<Flex> {
    let slices: Vec<Slice> = (0..t.shape().num_dims())
        .map(|d| Slice::from(0..if d == dim { len } else { t.shape()[d] }))
        .collect();
    Flex::float_slice(t, &slices)
}
