//! Bilinear-sampling benchmark: the fused op (forward + backward) against the composed path, on
//! the same backend in the same run.
//!
//! ```text
//! cargo bench -p model --bench bilinear_sampling                       # Flex, paper shapes
//! cargo bench -p model --features wgpu --bench bilinear_sampling -- --backend wgpu --size small
//! cargo bench -p model --features cuda --bench bilinear_sampling -- --backend cuda
//! ```
//!
//! - `flex` (default): the fused CPU kernel against the composed gathers (`reference::forward`)
//!   with the composed backward (`reference::backward`, autodiff of the gathers).
//! - `wgpu` / `cuda`: the CubeCL kernels against what the wgpu backend ran before them: the
//!   composed gathers forward and the CPU kernel's backward on host copies
//!   (`cpu::backward`, the host round trip).
//!
//! Shapes (`--size paper`, default): the `paper` preset at 480×4160, S3/S4/S5 levels 60×520,
//! 30×260, 15×130, 8 heads of 32 channels, 4 points: the encoder's self-attention (every token a
//! query) and the DynamicSSM's deformable 3×3 convolution on S4 (1024 channels). `--size small`
//! divides the map sides by 8 and the channels by 4 (for software Vulkan).

use std::time::{Duration, Instant};

use burn::tensor::backend::Backend;
use burn::tensor::{Distribution, Tensor};
use omnitrack_model::ops::bilinear_sampling::{BilinearSamplingBackend, cpu, reference};

struct Case {
    name: &'static str,
    maps: usize,
    samples: usize,
    channels: usize,
    levels: Vec<(usize, usize)>,
}

fn cases(small: bool) -> Vec<Case> {
    let div = if small { 8 } else { 1 };
    let levels: Vec<(usize, usize)> = [(60, 520), (30, 260), (15, 130)]
        .iter()
        .map(|&(h, w)| ((h / div).max(1), (w / div).max(1)))
        .collect();
    let tokens: usize = levels.iter().map(|(h, w)| h * w).sum();
    let s4 = levels[1];
    let cdiv = if small { 4 } else { 1 };
    vec![
        Case {
            name: "encoder deformable attention",
            maps: 8,
            samples: tokens * 4,
            channels: 32 / cdiv,
            levels,
        },
        Case {
            name: "DynamicSSM deformable conv",
            maps: 1,
            samples: s4.0 * s4.1 * 9,
            channels: 1024 / cdiv,
            levels: vec![s4],
        },
    ]
}

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

fn sync<B: Backend>(dev: &B::Device) {
    B::sync(dev).expect("the device runs the benchmark");
}

/// Median (forward, backward) times of `iters` runs after one warm-up.
fn measure<B: BilinearSamplingBackend>(
    c: &Case,
    fused: bool,
    gpu: bool,
    iters: usize,
    dev: &B::Device,
) -> (Duration, Duration) {
    let tokens: usize = c.levels.iter().map(|(h, w)| h * w).sum();
    let l = c.levels.len();
    let u = |lo, hi| Distribution::Uniform(lo, hi);
    let value = Tensor::<B, 3>::random([c.maps, tokens, c.channels], u(-1.0, 1.0), dev);
    let loc = Tensor::<B, 4>::random([c.maps, c.samples, l, 2], u(-0.1, 1.1), dev);
    let go = Tensor::<B, 4>::random([c.maps, c.samples, l, c.channels], u(-1.0, 1.0), dev);
    let run = || {
        sync::<B>(dev);
        let t0 = Instant::now();
        let out = if fused {
            B::bilinear_sample(
                value.clone().into_primitive().tensor(),
                loc.clone().into_primitive().tensor(),
                &c.levels,
            )
        } else {
            reference::forward(value.clone(), loc.clone(), &c.levels)
                .into_primitive()
                .tensor()
        };
        drop(out);
        sync::<B>(dev);
        let fwd = t0.elapsed();
        let t1 = Instant::now();
        if fused {
            drop(B::bilinear_sample_backward(
                value.clone().into_primitive().tensor(),
                loc.clone().into_primitive().tensor(),
                &c.levels,
                go.clone().into_primitive().tensor(),
            ));
        } else if gpu {
            drop(cpu::backward::<B>(
                value.clone().into_primitive().tensor(),
                loc.clone().into_primitive().tensor(),
                &c.levels,
                go.clone().into_primitive().tensor(),
            ));
        } else {
            drop(reference::backward(
                value.clone(),
                loc.clone(),
                &c.levels,
                go.clone(),
            ));
        }
        sync::<B>(dev);
        (fwd, t1.elapsed())
    };
    run();
    let runs: Vec<_> = (0..iters).map(|_| run()).collect();
    (
        median(runs.iter().map(|r| r.0).collect()),
        median(runs.iter().map(|r| r.1).collect()),
    )
}

fn bench<B: BilinearSamplingBackend>(label: &str, gpu: bool, small: bool, iters: usize) {
    let dev = B::Device::default();
    println!("bilinear sampling on {label}");
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    for c in cases(small) {
        println!(
            "{}: N={} M={} L={} C={} levels {:?} ({iters} iterations, median)",
            c.name,
            c.maps,
            c.samples,
            c.levels.len(),
            c.channels,
            c.levels
        );
        let mut totals = vec![];
        for (name, fused) in [("fused", true), ("composed", false)] {
            let (f, b) = measure::<B>(&c, fused, gpu, iters, &dev);
            println!(
                "  {name:<9} forward {:>10.3} ms  backward {:>10.3} ms  total {:>10.3} ms",
                ms(f),
                ms(b),
                ms(f + b)
            );
            totals.push((f + b).as_secs_f64());
        }
        println!("  fused speed-up: {:.1}x", totals[1] / totals[0]);
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let value = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1).cloned())
    };
    let backend = value("--backend").unwrap_or_else(|| "flex".into());
    let small = value("--size").as_deref() == Some("small");
    let iters = value("--iters").and_then(|v| v.parse().ok()).unwrap_or(3);
    match backend.as_str() {
        "flex" => bench::<burn::backend::Flex>("Flex", false, small, iters),
        #[cfg(feature = "wgpu")]
        "wgpu" => {
            if let Err(e) =
                omnitrack_model::device::probe::<burn::backend::Wgpu>("wgpu", &Default::default())
            {
                eprintln!("bilinear_sampling bench: {e}");
                std::process::exit(1);
            }
            bench::<burn::backend::Wgpu>("wgpu", true, small, iters)
        }
        #[cfg(feature = "cuda")]
        "cuda" => {
            if let Err(e) =
                omnitrack_model::device::probe::<burn::backend::Cuda>("cuda", &Default::default())
            {
                eprintln!("bilinear_sampling bench: {e}");
                std::process::exit(1);
            }
            bench::<burn::backend::Cuda>("cuda", true, small, iters)
        }
        other => {
            eprintln!(
                "bilinear_sampling bench: --backend {other}: not built in (flex, or wgpu/cuda with that cargo feature)"
            );
            std::process::exit(1);
        }
    }
}
