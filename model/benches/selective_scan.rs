//! Selective-scan benchmark: the fused op (forward + backward) against the composed-tensor-op
//! path, on the same backend in the same run.
//!
//! ```text
//! cargo bench -p model --bench selective_scan                 # small and paper S4, on Flex
//! cargo bench -p model --bench selective_scan -- --shape 1,4,128,16,256 --iters 20
//! cargo bench -p model --features wgpu --bench selective_scan -- --backend wgpu
//! cargo bench -p model --features cuda --bench selective_scan -- --backend cuda
//! ```
//!
//! - `--backend flex` (default): `Autodiff<Flex>`, the fused CPU kernel against the composed
//!   reference under autodiff, with GFLOP/s and the peak heap growth of the backward pass.
//! - `--backend wgpu|cuda`: the CubeCL kernels (`SelectiveScanBackend` forward and backward)
//!   against the composed path the wgpu backend ran before them (`reference::forward` and
//!   `reference::backward_composed`), both on the plain GPU backend, the device synchronised
//!   before each clock read. The backward's device memory is the growth of the memory pool's
//!   reserved bytes over the backward call, from a cleaned-up pool (cubecl keeps pages once
//!   reserved, so this is the peak of the pool during the call), beside the bytes the kernel
//!   allocates by construction.
//!
//! The composed path runs only where it fits in memory (it keeps every step's state);
//! `--reference-max-len` sets the longest `L` it is run at (default 1024).

use std::time::{Duration, Instant};

use burn::backend::{Autodiff, Flex};
use burn::tensor::{Distribution, Tensor};
use omnitrack_data::CountingAlloc;
use omnitrack_model::ops::selective_scan::{
    ScanShape, SelectiveScanError, SelectiveScanInput, reference, selective_scan,
};

#[global_allocator]
static ALLOCATOR: CountingAlloc = CountingAlloc::new();

type A = Autodiff<Flex>;

struct Args {
    shapes: Vec<(String, ScanShape)>,
    iters: usize,
    reference_max_len: usize,
    backend: String,
}

fn parse_shape(s: &str) -> Option<ScanShape> {
    let v: Vec<usize> = s
        .split(',')
        .map(|x| x.trim().parse().ok())
        .collect::<Option<_>>()?;
    let [batch, directions, channels, state, length] = v[..] else {
        return None;
    };
    Some(ScanShape {
        batch,
        directions,
        channels,
        state,
        length,
    })
}

fn parse_args() -> Result<Args, String> {
    let mut args = Args {
        shapes: vec![],
        iters: 0,
        reference_max_len: 1024,
        backend: "flex".into(),
    };
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut value = |name: &str| it.next().ok_or(format!("{name} needs a value"));
        match a.as_str() {
            "--shape" => {
                let v = value("--shape")?;
                let s = parse_shape(&v).ok_or(format!("--shape {v}: expected B,K,D,N,L"))?;
                args.shapes.push((v, s));
            }
            "--iters" => {
                let v = value("--iters")?;
                args.iters = v
                    .parse()
                    .map_err(|_| format!("--iters {v}: not a number"))?;
            }
            "--reference-max-len" => {
                let v = value("--reference-max-len")?;
                args.reference_max_len = v
                    .parse()
                    .map_err(|_| format!("--reference-max-len {v}: not a number"))?;
            }
            "--backend" => args.backend = value("--backend")?,
            // Cargo passes `--bench`; other harness flags are ignored as well.
            _ => {}
        }
    }
    if args.shapes.is_empty() {
        args.shapes = vec![
            ("small S4".into(), ScanShape::SMALL_S4),
            ("paper S4".into(), ScanShape::PAPER_S4),
        ];
    }
    Ok(args)
}

fn random_input(s: ScanShape) -> SelectiveScanInput<A> {
    let dev = Default::default();
    let kd = s.total_channels();
    let u = |lo, hi| Distribution::Uniform(lo, hi);
    let a_log: Vec<f32> = (0..kd)
        .flat_map(|_| (1..=s.state).map(|n| (n as f32).ln()))
        .collect();
    SelectiveScanInput {
        u: Tensor::random([s.batch, kd, s.length], u(-1.0, 1.0), &dev).require_grad(),
        delta: Tensor::random([s.batch, kd, s.length], u(-4.0, 1.0), &dev).require_grad(),
        a_log: Tensor::<A, 1>::from_floats(a_log.as_slice(), &dev)
            .reshape([kd, s.state])
            .require_grad(),
        b: Tensor::random(
            [s.batch, s.directions, s.state, s.length],
            u(-1.0, 1.0),
            &dev,
        )
        .require_grad(),
        c: Tensor::random(
            [s.batch, s.directions, s.state, s.length],
            u(-1.0, 1.0),
            &dev,
        )
        .require_grad(),
        d: Tensor::ones([kd], &dev).require_grad(),
        delta_bias: Tensor::random([kd], u(-4.0, -2.0), &dev).require_grad(),
    }
}

/// One forward + backward; returns (forward time, backward time, backward peak heap growth).
fn step(
    input: &SelectiveScanInput<A>,
    fused: bool,
) -> Result<(Duration, Duration, usize), SelectiveScanError> {
    let t0 = Instant::now();
    let y = if fused {
        selective_scan(input.clone())?.y
    } else {
        reference::forward(input.clone()).y
    };
    let loss = y.sum();
    // Reading a value forces the lazy parts of the forward to finish.
    let _ = loss.clone().into_scalar();
    let fwd = t0.elapsed();
    let base = ALLOCATOR.reset_peak();
    let t1 = Instant::now();
    let grads = loss.backward();
    let _ = input.u.grad(&grads).map(|g| g.sum().into_scalar());
    let bwd = t1.elapsed();
    let peak = ALLOCATOR.peak().saturating_sub(base);
    Ok((fwd, bwd, peak))
}

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

struct Figures {
    fwd: Duration,
    bwd: Duration,
    peak: usize,
}

fn measure(
    input: &SelectiveScanInput<A>,
    fused: bool,
    iters: usize,
) -> Result<Figures, SelectiveScanError> {
    step(input, fused)?; // warm-up
    let runs = (0..iters)
        .map(|_| step(input, fused))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Figures {
        fwd: median(runs.iter().map(|r| r.0).collect()),
        bwd: median(runs.iter().map(|r| r.1).collect()),
        peak: runs.iter().map(|r| r.2).max().unwrap_or(0),
    })
}

fn report(name: &str, s: ScanShape, f: &Figures) {
    let total = f.fwd + f.bwd;
    // Model FLOPs: the backward counted as twice the forward, the usual convention.
    let gflops = 3.0 * s.forward_flops() / total.as_secs_f64() / 1e9;
    println!(
        "  {name:<10} forward {:>10.3} ms  backward {:>10.3} ms  total {:>10.3} ms  {:>7.2} GFLOP/s  backward peak heap {:>9.1} MiB",
        f.fwd.as_secs_f64() * 1e3,
        f.bwd.as_secs_f64() * 1e3,
        total.as_secs_f64() * 1e3,
        gflops,
        f.peak as f64 / (1 << 20) as f64,
    );
}

fn main() {
    if let Err(e) = run() {
        eprintln!("selective_scan bench: {e}");
        std::process::exit(1);
    }
}

fn run() -> Result<(), String> {
    let args = parse_args()?;
    match args.backend.as_str() {
        "flex" => {}
        #[cfg(feature = "wgpu")]
        "wgpu" => return gpu::run::<burn::backend::wgpu::WgpuRuntime, u32>("wgpu", &args),
        #[cfg(feature = "cuda")]
        "cuda" => return gpu::run::<cubecl::cuda::CudaRuntime, u8>("cuda", &args),
        other => {
            return Err(format!(
                "--backend {other}: not built in (flex, or wgpu/cuda with that cargo feature)"
            ));
        }
    }
    println!(
        "selective scan on Autodiff<Flex>, {} rayon threads",
        rayon::current_num_threads()
    );
    for (label, s) in &args.shapes {
        let iters = if args.iters > 0 {
            args.iters
        } else if s.length > 2048 {
            3
        } else {
            20
        };
        println!(
            "{label}: B={} K={} D={} N={} L={} ({iters} iterations, median)",
            s.batch, s.directions, s.channels, s.state, s.length
        );
        let input = random_input(*s);
        let fused = measure(&input, true, iters).map_err(|e| e.to_string())?;
        report("fused", *s, &fused);
        if s.length <= args.reference_max_len {
            let refd = measure(&input, false, iters.min(5)).map_err(|e| e.to_string())?;
            report("reference", *s, &refd);
            let total = |f: &Figures| (f.fwd + f.bwd).as_secs_f64();
            println!(
                "  fused speed-up over the composed reference: {:.1}x",
                total(&refd) / total(&fused)
            );
        } else {
            println!(
                "  reference skipped (L > {}; its graph keeps every step)",
                args.reference_max_len
            );
        }
    }
    Ok(())
}

/// The GPU comparison: CubeCL kernels against the composed path, on one `CubeBackend`.
#[cfg(feature = "cube")]
mod gpu {
    use super::{Args, ScanShape, median};
    use burn::tensor::backend::Backend;
    use burn::tensor::{Distribution, Tensor};
    use burn_cubecl::{BoolElement, CubeBackend, CubeRuntime};
    use omnitrack_model::ops::selective_scan::{
        ScanInputs, SelectiveScanBackend, SelectiveScanInput, reference,
    };
    use std::time::{Duration, Instant};

    fn input<B: Backend>(s: ScanShape, dev: &B::Device) -> SelectiveScanInput<B> {
        let kd = s.total_channels();
        let u = |lo, hi| Distribution::Uniform(lo, hi);
        let mat = [s.batch, s.directions, s.state, s.length];
        let a_log: Vec<f32> = (0..kd)
            .flat_map(|_| (1..=s.state).map(|n| (n as f32).ln()))
            .collect();
        SelectiveScanInput {
            u: Tensor::random([s.batch, kd, s.length], u(-1.0, 1.0), dev),
            delta: Tensor::random([s.batch, kd, s.length], u(-4.0, 1.0), dev),
            a_log: Tensor::<B, 1>::from_floats(a_log.as_slice(), dev).reshape([kd, s.state]),
            b: Tensor::random(mat, u(-1.0, 1.0), dev),
            c: Tensor::random(mat, u(-1.0, 1.0), dev),
            d: Tensor::ones([kd], dev),
            delta_bias: Tensor::random([kd], u(-4.0, -2.0), dev),
        }
    }

    fn sync<B: Backend>(dev: &B::Device) {
        B::sync(dev).expect("the device runs the benchmark");
    }

    /// One forward + backward: (forward, backward) wall times, the device synchronised.
    fn step<B: SelectiveScanBackend>(
        i: &SelectiveScanInput<B>,
        gy: &Tensor<B, 3>,
        kernel: bool,
        dev: &B::Device,
    ) -> (Duration, Duration) {
        sync::<B>(dev);
        let t0 = Instant::now();
        let y = if kernel {
            B::selective_scan(i.clone().into_primitives()).y
        } else {
            reference::forward(i.clone()).y.into_primitive().tensor()
        };
        drop(y);
        sync::<B>(dev);
        let fwd = t0.elapsed();
        let t1 = Instant::now();
        let g: ScanInputs<_> = if kernel {
            B::selective_scan_backward(
                i.clone().into_primitives(),
                gy.clone().into_primitive().tensor(),
            )
        } else {
            reference::backward_composed::<B>(
                i.clone().into_primitives(),
                gy.clone().into_primitive().tensor(),
            )
        };
        drop(g);
        sync::<B>(dev);
        (fwd, t1.elapsed())
    }

    fn measure<B: SelectiveScanBackend>(
        i: &SelectiveScanInput<B>,
        gy: &Tensor<B, 3>,
        kernel: bool,
        iters: usize,
        dev: &B::Device,
    ) -> (Duration, Duration) {
        step(i, gy, kernel, dev); // warm-up (compiles the kernels)
        let runs: Vec<_> = (0..iters).map(|_| step(i, gy, kernel, dev)).collect();
        (
            median(runs.iter().map(|r| r.0).collect()),
            median(runs.iter().map(|r| r.1).collect()),
        )
    }

    fn report(name: &str, (f, b): (Duration, Duration)) -> f64 {
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        println!(
            "  {name:<9} forward {:>10.3} ms  backward {:>10.3} ms  total {:>10.3} ms",
            ms(f),
            ms(b),
            ms(f + b)
        );
        (f + b).as_secs_f64()
    }

    /// Reserved bytes of the device's memory pool grown by one backward call, from a
    /// cleaned-up pool.
    fn backward_memory<R: CubeRuntime, BT: BoolElement>(
        i: &SelectiveScanInput<CubeBackend<R, f32, i32, BT>>,
        gy: &Tensor<CubeBackend<R, f32, i32, BT>, 3>,
        kernel: bool,
        dev: &R::Device,
    ) -> u64 {
        type G<R, BT> = CubeBackend<R, f32, i32, BT>;
        let client = R::client(dev);
        sync::<G<R, BT>>(dev);
        G::<R, BT>::memory_cleanup(dev);
        let before = client.memory_usage().map(|m| m.bytes_reserved).unwrap_or(0);
        let (inputs, g) = (
            i.clone().into_primitives(),
            gy.clone().into_primitive().tensor(),
        );
        let grads = if kernel {
            G::<R, BT>::selective_scan_backward(inputs, g)
        } else {
            reference::backward_composed::<G<R, BT>>(inputs, g)
        };
        sync::<G<R, BT>>(dev);
        let after = client.memory_usage().map(|m| m.bytes_reserved).unwrap_or(0);
        drop(grads);
        after.saturating_sub(before)
    }

    pub fn run<R: CubeRuntime, BT: BoolElement>(name: &str, args: &Args) -> Result<(), String> {
        type G<R, BT> = CubeBackend<R, f32, i32, BT>;
        let dev = R::Device::default();
        omnitrack_model::device::probe::<G<R, BT>>(
            if name == "cuda" { "cuda" } else { "wgpu" },
            &dev,
        )
        .map_err(|e| e.to_string())?;
        println!(
            "selective scan on {name} ({:?}): CubeCL kernels against the composed path",
            dev
        );
        for (label, s) in &args.shapes {
            let iters = if args.iters > 0 {
                args.iters
            } else if s.length > 2048 {
                3
            } else {
                10
            };
            println!(
                "{label}: B={} K={} D={} N={} L={} ({iters} iterations, median)",
                s.batch, s.directions, s.channels, s.state, s.length
            );
            let i = input::<G<R, BT>>(*s, &dev);
            let gy = Tensor::<G<R, BT>, 3>::random(
                [s.batch, s.total_channels(), s.length],
                Distribution::Uniform(-1.0, 1.0),
                &dev,
            );
            let kernel = report("cubecl", measure(&i, &gy, true, iters, &dev));
            let mib = |b: u64| b as f64 / (1u64 << 20) as f64;
            let (chunk, rows) = (
                (s.length as f64).sqrt().ceil() as usize,
                s.batch * s.total_channels(),
            );
            let padded = s.batch * s.directions * s.channels.div_ceil(32) * 32;
            let scratch = 4 * s.state * padded * (chunk + s.length.div_ceil(chunk));
            let grads = 4
                * (2 * rows * s.length
                    + 2 * s.batch * s.directions * s.state * s.length
                    + rows * (s.state + 2));
            println!(
                "  cubecl backward device memory: pool growth {:.1} MiB (by construction: scratch {:.1} MiB + gradients {:.1} MiB)",
                mib(backward_memory(&i, &gy, true, &dev)),
                mib(scratch as u64),
                mib(grads as u64),
            );
            if s.length <= args.reference_max_len {
                let composed = report("composed", measure(&i, &gy, false, iters.min(3), &dev));
                println!(
                    "  composed backward device memory: pool growth {:.1} MiB",
                    mib(backward_memory(&i, &gy, false, &dev))
                );
                println!(
                    "  CubeCL speed-up over the composed path: {:.1}x",
                    composed / kernel
                );
            } else {
                println!("  composed path skipped (L > {})", args.reference_max_len);
            }
        }
        Ok(())
    }
}
