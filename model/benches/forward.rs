//! Forward time per frame of a network preset on the CPU (`Flex`), with FlexiTrack instances as
//! in tracking, and the process's peak resident memory.
//!
//! ```text
//! cargo bench -p model --bench forward                          # small, 20 frames
//! cargo bench -p model --bench forward -- --preset paper --frames 2
//! ```

use std::time::Instant;

use burn::backend::Flex;
use burn::tensor::{Distribution, Tensor};
use omnitrack_model::FrameInput;
use omnitrack_model::Preset;

struct Args {
    preset: Preset,
    frames: usize,
    tracks: usize,
}

fn args() -> Result<Args, String> {
    let mut a = Args {
        preset: Preset::Small,
        frames: 20,
        tracks: 10,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or(format!("{flag} needs a value"));
        match flag.as_str() {
            "--preset" => a.preset = value()?.parse().map_err(|e| format!("{e}"))?,
            "--frames" => a.frames = value()?.parse().map_err(|e| format!("--frames: {e}"))?,
            "--tracks" => a.tracks = value()?.parse().map_err(|e| format!("--tracks: {e}"))?,
            // `cargo bench` passes `--bench` to every bench binary.
            "--bench" => {}
            other => return Err(format!("unknown argument {other}")),
        }
    }
    Ok(a)
}

/// Peak resident set size in MiB (Linux), if known.
fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

fn main() {
    let a = match args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    };
    let device = Default::default();
    let config = a.preset.config();
    // Folded as `infer` runs it.
    let model = match config.init::<Flex>(&device) {
        Ok(m) => m.fold_batchnorm(),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    let [h, w] = config.input_size;
    let d = config.d_model;
    let frame = || {
        let content =
            Tensor::<Flex, 2>::random([a.tracks, d], Distribution::Normal(0.0, 1.0), &device);
        let anchors =
            Tensor::<Flex, 2>::random([a.tracks, 4], Distribution::Uniform(0.2, 0.4), &device);
        FrameInput {
            image: Tensor::random([1, 3, h, w], Distribution::Normal(0.0, 1.0), &device),
            tracks: (a.tracks > 0).then(|| model.track_queries(content, anchors, None)),
            denoising: None,
        }
    };
    // One warm-up frame (allocations, kernel selection).
    let run = |input| {
        model
            .forward(input)
            .map(|o| o.last().logits.clone().into_data())
    };
    if let Err(e) = run(frame()) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
    let frames = a.frames.max(1);
    let mut times = Vec::with_capacity(frames);
    for _ in 0..frames {
        let input = frame();
        let t0 = Instant::now();
        if let Err(e) = run(input) {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
        times.push(t0.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    println!(
        "preset {} ({w}x{h}, {} FlexiTrack instances) on Flex, {} frames: median {:.1} ms, mean {:.1} ms per frame → {:.2} frames/s; peak RSS {:.0} MiB",
        a.preset,
        a.tracks,
        frames,
        median * 1e3,
        mean * 1e3,
        1.0 / median,
        peak_rss_mib().unwrap_or(f64::NAN)
    );
}
