//! Convolution benchmark: convolutions of the `small` preset (forward + backward
//! on `Autodiff<Flex>`, batch 1) through Burn's `Conv2d::forward` and through the project's
//! op (`omnitrack_model::ops::conv2d`), interleaved in the same run.
//!
//! ```text
//! cargo bench -p model --bench conv2d
//! cargo bench -p model --bench conv2d -- --iters 21
//! ```
//!
//! The input does not require a gradient for the stem (the image) and does for the others, as
//! in training; the weights always do. Times are medians, each case's two paths alternating.

use std::time::{Duration, Instant};

use burn::backend::{Autodiff, Flex};
use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::tensor::{Distribution, Tensor};
use omnitrack_model::ops::conv2d::conv2d;

type A = Autodiff<Flex>;

/// A convolution of the small preset at its 128×512 input: the backbone's, and the
/// DynamicSSM's modulation-mask predictor on S4.
struct Case {
    name: &'static str,
    channels: [usize; 2],
    kernel: usize,
    stride: usize,
    input: [usize; 2],
}

const CASES: [Case; 6] = [
    Case {
        name: "stem 7×7/2, 3 → 16",
        channels: [3, 16],
        kernel: 7,
        stride: 2,
        input: [128, 512],
    },
    Case {
        name: "stage 1 3×3, 16 → 16",
        channels: [16, 16],
        kernel: 3,
        stride: 1,
        input: [32, 128],
    },
    Case {
        name: "stage 2 3×3/2, 16 → 32",
        channels: [16, 32],
        kernel: 3,
        stride: 2,
        input: [32, 128],
    },
    Case {
        name: "stage 2 3×3, 32 → 32",
        channels: [32, 32],
        kernel: 3,
        stride: 1,
        input: [16, 64],
    },
    Case {
        name: "stage 3 3×3, 64 → 64",
        channels: [64, 64],
        kernel: 3,
        stride: 1,
        input: [8, 32],
    },
    Case {
        name: "S4 mask 3×3, 64 → 9",
        channels: [64, 9],
        kernel: 3,
        stride: 1,
        input: [8, 32],
    },
];

fn layer(c: &Case, device: &burn::tensor::Device<A>) -> Conv2d<A> {
    let p = c.kernel / 2;
    Conv2dConfig::new(c.channels, [c.kernel, c.kernel])
        .with_stride([c.stride, c.stride])
        .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
        .with_bias(false)
        .init(device)
}

/// One forward + backward of `conv` on `x`: (forward, backward) times.
fn run(conv: &Conv2d<A>, x: &Tensor<A, 4>, ours: bool) -> (Duration, Duration) {
    let t0 = Instant::now();
    let out = if ours {
        conv2d(conv, x.clone())
    } else {
        conv.forward(x.clone())
    };
    let out = out.sum();
    let _ = out.clone().into_scalar();
    let t1 = Instant::now();
    let grads = out.backward();
    let _ = conv.weight.grad(&grads).map(|g| g.sum().into_scalar());
    (t1 - t0, t1.elapsed())
}

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let iters = args
        .iter()
        .position(|a| a == "--iters")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(11);
    let device = Default::default();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    println!(
        "small-preset backbone convolutions on Autodiff<Flex>, batch 1 ({iters} iterations, median)"
    );
    let (mut total_burn, mut total_ours) = (Duration::ZERO, Duration::ZERO);
    for (i, c) in CASES.iter().enumerate() {
        let conv = layer(c, &device);
        let shape = [1, c.channels[0], c.input[0], c.input[1]];
        let x = Tensor::<A, 4>::random(shape, Distribution::Uniform(-1.0, 1.0), &device);
        let x = if i == 0 { x } else { x.require_grad() };
        let (mut burn, mut ours) = (vec![], vec![]);
        for _ in 0..=iters {
            burn.push(run(&conv, &x, false));
            ours.push(run(&conv, &x, true));
        }
        // The first of each is a warm-up.
        let stats = |v: &[(Duration, Duration)]| {
            let f = median(v[1..].iter().map(|r| r.0).collect());
            let b = median(v[1..].iter().map(|r| r.1).collect());
            (f, b)
        };
        let ((bf, bb), (of, ob)) = (stats(&burn), stats(&ours));
        println!(
            "{:<24} Burn: forward {:>7.2} ms backward {:>7.2} ms | \
             op: forward {:>7.2} ms backward {:>7.2} ms | {:.2}x",
            c.name,
            ms(bf),
            ms(bb),
            ms(of),
            ms(ob),
            (bf + bb).as_secs_f64() / (of + ob).as_secs_f64()
        );
        total_burn += bf + bb;
        total_ours += of + ob;
    }
    println!(
        "all: Burn {:.2} ms, op {:.2} ms, {:.2}x",
        ms(total_burn),
        ms(total_ours),
        total_burn.as_secs_f64() / total_ours.as_secs_f64()
    );
}
