//! Selective-scan benchmark on `Autodiff<Flex>`: the fused op (forward + backward) against the
//! composed-tensor-op reference, with GFLOP/s and the peak heap growth of the backward pass.
//!
//! ```text
//! cargo bench -p model --bench selective_scan                 # small and paper S4
//! cargo bench -p model --bench selective_scan -- --shape 1,4,128,16,256 --iters 20
//! ```
//!
//! The composed reference runs only where it fits in memory (its autodiff graph keeps every
//! step's state); `--reference-max-len` sets the longest `L` it is run at (default 1024).

use std::time::{Duration, Instant};

use burn::backend::{Autodiff, Flex};
use burn::tensor::{Distribution, Tensor};
use omnitrack_data::counting_alloc::CountingAlloc;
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
