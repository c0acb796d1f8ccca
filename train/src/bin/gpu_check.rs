//! `gpu-check`: the GPU figures (the scan and the sampling at the paper shapes, forward frames/s, training-step time, peak device memory) as one JSON object on stdout.
//!
//! ```text
//! gpu-check --backend cuda            # paper sizes (minutes on a GPU)
//! gpu-check --backend wgpu --size small   # small sizes (software Vulkan)
//! ```
//!
//! Figures (each a median or mean of a few runs after a warm-up; the device synchronised before
//! every clock read):
//! - `scan`: the selective scan's CubeCL forward and backward at the paper's S4 shape
//!   (B 1, K 4, D 2048, N 16, L 7800; `--size small`: the small preset's S4, L 256);
//! - `sampling`: the bilinear sampling's forward and backward at the paper's encoder
//!   deformable-attention and DynamicSSM deformable-convolution shapes (`small`: sides / 8);
//! - `forward`: the `paper` preset's frames/s at 4160×480 (`small`: the `small` preset);
//! - `train`: `small` and `paper` training-step seconds per frame (`small`: `tiny`, `small`);
//! - `*_reserved_mib`: the device memory pool's reserved bytes after each part, the pool cleaned
//!   up before it (cubecl keeps reserved pages, so this is the part's peak pool size).
//!
//! It needs the backend's driver: libcuda and libnvrtc for `cuda`, a Vulkan driver for `wgpu`.

use std::sync::Arc;
use std::time::Instant;

use burn::tensor::backend::{AutodiffBackend, Backend};
use burn::tensor::{Distribution, Tensor};
use omnitrack_data::clip::ClipLoader;
use omnitrack_data::synth::{DEFAULT_SEED, SynthConfig, SynthSequence, SynthSplit};
use omnitrack_model::FrameInput;
use omnitrack_model::Preset;
use omnitrack_model::device::{DeviceMemory, probe};
use omnitrack_model::ops::TrackerBackend;
use omnitrack_model::ops::bilinear_sampling::BilinearSamplingBackend;
use omnitrack_model::ops::selective_scan::{ScanShape, SelectiveScanBackend, SelectiveScanInput};
use omnitrack_train::config::TrainConfig;
use omnitrack_train::optim;
use omnitrack_train::step::clip_loss;
use serde_json::{Value, json};

fn fail(message: &str) -> ! {
    eprintln!("error: {message}");
    std::process::exit(1);
}

fn sync<B: Backend>(dev: &B::Device) {
    if let Err(e) = B::sync(dev) {
        fail(&format!("device sync: {e:?}"));
    }
}

fn mib<B: DeviceMemory>(dev: &B::Device) -> Value {
    B::reserved_bytes(dev).map_or(Value::Null, |b| json!(b as f64 / (1u64 << 20) as f64))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median seconds of `f` over `runs` runs after one warm-up.
fn time<B: Backend>(dev: &B::Device, runs: usize, mut f: impl FnMut()) -> f64 {
    f();
    sync::<B>(dev);
    median(
        (0..runs.max(1))
            .map(|_| {
                let t0 = Instant::now();
                f();
                sync::<B>(dev);
                t0.elapsed().as_secs_f64()
            })
            .collect(),
    )
}

fn scan<B: SelectiveScanBackend + DeviceMemory>(s: ScanShape, dev: &B::Device) -> Value {
    let kd = s.total_channels();
    let u = |lo, hi| Distribution::Uniform(lo, hi);
    let mat = [s.batch, s.directions, s.state, s.length];
    let input = SelectiveScanInput::<B> {
        u: Tensor::random([s.batch, kd, s.length], u(-1.0, 1.0), dev),
        delta: Tensor::random([s.batch, kd, s.length], u(-4.0, 1.0), dev),
        a_log: Tensor::random([kd, s.state], u(0.0, 2.7), dev),
        b: Tensor::random(mat, u(-1.0, 1.0), dev),
        c: Tensor::random(mat, u(-1.0, 1.0), dev),
        d: Tensor::ones([kd], dev),
        delta_bias: Tensor::random([kd], u(-4.0, -2.0), dev),
    };
    let gy = Tensor::<B, 3>::random([s.batch, kd, s.length], u(-1.0, 1.0), dev);
    B::memory_cleanup(dev);
    let fwd = time::<B>(dev, 3, || {
        drop(B::selective_scan(input.clone().into_primitives()))
    });
    let bwd = time::<B>(dev, 3, || {
        drop(B::selective_scan_backward(
            input.clone().into_primitives(),
            gy.clone().into_primitive().tensor(),
        ))
    });
    json!({
        "shape": {"B": s.batch, "K": s.directions, "D": s.channels, "N": s.state, "L": s.length},
        "forward_ms": fwd * 1e3, "backward_ms": bwd * 1e3, "total_ms": (fwd + bwd) * 1e3,
        "reserved_mib": mib::<B>(dev),
    })
}

fn sampling<B: BilinearSamplingBackend + DeviceMemory>(small: bool, dev: &B::Device) -> Value {
    let div = if small { 8 } else { 1 };
    let levels: Vec<(usize, usize)> = [(60, 520), (30, 260), (15, 130)]
        .iter()
        .map(|&(h, w)| ((h / div).max(1), (w / div).max(1)))
        .collect();
    let tokens: usize = levels.iter().map(|(h, w)| h * w).sum();
    let cdiv = if small { 4 } else { 1 };
    let cases = [
        (
            "encoder_attention",
            8,
            tokens * 4,
            32 / cdiv,
            levels.clone(),
        ),
        (
            "dssm_deform_conv",
            1,
            levels[1].0 * levels[1].1 * 9,
            1024 / cdiv,
            vec![levels[1]],
        ),
    ];
    let mut out = serde_json::Map::new();
    for (name, maps, samples, channels, lv) in cases {
        let s: usize = lv.iter().map(|(h, w)| h * w).sum();
        let u = |lo, hi| Distribution::Uniform(lo, hi);
        let value = Tensor::<B, 3>::random([maps, s, channels], u(-1.0, 1.0), dev);
        let loc = Tensor::<B, 4>::random([maps, samples, lv.len(), 2], u(-0.1, 1.1), dev);
        let go = Tensor::<B, 4>::random([maps, samples, lv.len(), channels], u(-1.0, 1.0), dev);
        B::memory_cleanup(dev);
        let fwd = time::<B>(dev, 3, || {
            drop(B::bilinear_sample(
                value.clone().into_primitive().tensor(),
                loc.clone().into_primitive().tensor(),
                &lv,
            ))
        });
        let bwd = time::<B>(dev, 3, || {
            drop(B::bilinear_sample_backward(
                value.clone().into_primitive().tensor(),
                loc.clone().into_primitive().tensor(),
                &lv,
                go.clone().into_primitive().tensor(),
            ))
        });
        out.insert(
            name.into(),
            json!({
                "N": maps, "M": samples, "C": channels, "levels": lv,
                "forward_ms": fwd * 1e3, "backward_ms": bwd * 1e3,
                "reserved_mib": mib::<B>(dev),
            }),
        );
    }
    Value::Object(out)
}

fn forward<B: TrackerBackend + DeviceMemory>(
    preset: Preset,
    frames: usize,
    dev: &B::Device,
) -> Value {
    let config = preset.config();
    let model = match config.init::<B>(dev) {
        Ok(m) => m.fold_batchnorm(),
        Err(e) => fail(&e.to_string()),
    };
    let [h, w] = config.input_size;
    B::memory_cleanup(dev);
    let run = || {
        let image = Tensor::random([1, 3, h, w], Distribution::Normal(0.0, 1.0), dev);
        let input = FrameInput {
            image,
            tracks: None,
            denoising: None,
        };
        match model.forward(input) {
            Ok(o) => drop(o.last().logits.clone().into_data()),
            Err(e) => fail(&e.to_string()),
        }
    };
    let seconds = time::<B>(dev, frames, run);
    json!({
        "preset": preset.to_string(), "input": [w, h],
        "frames_per_s": 1.0 / seconds, "seconds_per_frame": seconds,
        "reserved_mib": mib::<B>(dev),
    })
}

fn train<B: AutodiffBackend + TrackerBackend + DeviceMemory>(
    preset: Preset,
    steps: usize,
    dev: &B::Device,
) -> Value {
    let config = TrainConfig::for_preset(preset);
    let synth = SynthConfig {
        frames: 20,
        ..SynthConfig::default()
    };
    let sequence = SynthSequence::for_split(&synth, DEFAULT_SEED, SynthSplit::Train, 0)
        .and_then(|s| s.into_sequence())
        .unwrap_or_else(|e| fail(&e.to_string()));
    let mut loader = ClipLoader::new(Arc::new(vec![sequence]), &config.clip_config(), 0)
        .unwrap_or_else(|e| fail(&e.to_string()));
    let mut model = config
        .model
        .init::<B>(dev)
        .unwrap_or_else(|e| fail(&e.to_string()));
    let mut optimizer = config.optim.init::<B>();
    B::memory_cleanup(dev);
    let (mut seconds, mut frames) = (0.0, 0usize);
    for step in 0..=steps.max(1) {
        let clip = loader.next_clip().unwrap_or_else(|e| fail(&e.to_string()));
        sync::<B>(dev);
        let t0 = Instant::now();
        let (loss, _, _) = clip_loss(&model, &config.criterion, &clip, dev, step as u64, None)
            .unwrap_or_else(|e| fail(&e.to_string()));
        let grads = optim::gradients(&model, loss.backward());
        model = optim::apply(&config.optim, &mut optimizer, model, grads, 1e-4, 1e-4).0;
        sync::<B>(dev);
        // The first step (kernel compilation, allocation) is not counted.
        if step > 0 {
            seconds += t0.elapsed().as_secs_f64();
            frames += clip.frames.len();
        }
    }
    json!({
        "preset": preset.to_string(), "steps": steps.max(1),
        "seconds_per_frame": seconds / frames.max(1) as f64,
        "reserved_mib": mib::<B>(dev),
    })
}

fn check<B>(backend: &'static str, small: bool) -> Value
where
    B: AutodiffBackend + TrackerBackend + DeviceMemory,
    B::InnerBackend: TrackerBackend + DeviceMemory,
{
    let dev = B::Device::default();
    if let Err(e) = probe::<B::InnerBackend>(backend, &dev) {
        return json!({"error": e.to_string()});
    }
    let shape = if small {
        ScanShape::SMALL_S4
    } else {
        ScanShape::PAPER_S4
    };
    let (fwd_preset, train_presets, frames) = if small {
        (Preset::Small, [Preset::Tiny, Preset::Small], 3)
    } else {
        (Preset::Paper, [Preset::Small, Preset::Paper], 10)
    };
    eprintln!("{backend}: scan");
    let scan = scan::<B::InnerBackend>(shape, &dev);
    eprintln!("{backend}: sampling");
    let sampling = sampling::<B::InnerBackend>(small, &dev);
    eprintln!("{backend}: {fwd_preset} forward");
    let forward = forward::<B::InnerBackend>(fwd_preset, frames, &dev);
    let mut train_figures = serde_json::Map::new();
    for p in train_presets {
        eprintln!("{backend}: {p} training steps");
        train_figures.insert(p.to_string(), train::<B>(p, 2, &dev));
    }
    json!({
        "device": format!("{dev:?}"),
        "scan": scan, "sampling": sampling, "forward": forward, "train": train_figures,
    })
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1).cloned())
    };
    let small = match value("--size").as_deref() {
        None | Some("paper") => false,
        Some("small") => true,
        Some(other) => fail(&format!("--size {other}: paper or small")),
    };
    let wanted: Vec<String> = match value("--backend") {
        Some(b) => b.split(',').map(str::to_string).collect(),
        None => ["cuda", "wgpu"].iter().map(|s| s.to_string()).collect(),
    };
    let mut out = serde_json::Map::new();
    out.insert("size".into(), json!(if small { "small" } else { "paper" }));
    for b in wanted {
        let figures = match b.as_str() {
            #[cfg(feature = "cuda")]
            "cuda" => check::<burn::backend::Autodiff<burn::backend::Cuda>>("cuda", small),
            #[cfg(feature = "wgpu")]
            "wgpu" => check::<burn::backend::Autodiff<burn::backend::Wgpu>>("wgpu", small),
            other => {
                json!({"error": format!("backend {other} is not built in (features wgpu, cuda)")})
            }
        };
        out.insert(b, figures);
    }
    println!(
        "{}",
        serde_json::to_string_pretty(&Value::Object(out)).unwrap_or_default()
    );
}
