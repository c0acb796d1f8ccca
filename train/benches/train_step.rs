//! Training step time per frame (forward + backward + AdamW update over a clip) for a preset on
//! `Autodiff<Flex>` (the training backend) and, for comparison, `Autodiff<NdArray>`.
//!
//! ```text
//! cargo bench -p train --bench train_step                       # tiny and small, Flex and NdArray
//! cargo bench -p train --bench train_step -- --preset small --backend flex --steps 5
//! ```

use std::sync::Arc;
use std::time::Instant;

use burn::backend::{Autodiff, Flex, NdArray};
use burn::tensor::backend::AutodiffBackend;
use omnitrack_data::clip::ClipLoader;
use omnitrack_data::synth::{DEFAULT_SEED, SynthConfig, SynthSequence, SynthSplit};
use omnitrack_model::Preset;
use omnitrack_model::ops::TrackerBackend;
use omnitrack_train::config::TrainConfig;
use omnitrack_train::optim;
use omnitrack_train::step::clip_loss;

fn bench<B: AutodiffBackend + TrackerBackend>(
    preset: Preset,
    steps: usize,
    name: &str,
) -> Result<(), String> {
    let config = TrainConfig::for_preset(preset);
    let device = B::Device::default();
    let synth = SynthConfig {
        frames: 40,
        ..SynthConfig::default()
    };
    let sequence = SynthSequence::for_split(&synth, DEFAULT_SEED, SynthSplit::Train, 0)
        .and_then(|s| s.into_sequence())
        .map_err(|e| e.to_string())?;
    let mut loader = ClipLoader::new(Arc::new(vec![sequence]), &config.clip_config(), 0)
        .map_err(|e| e.to_string())?;
    let mut model = config.model.init::<B>(&device).map_err(|e| e.to_string())?;
    let mut optimizer = config.optim.init::<B>();
    let (mut seconds, mut frames) = (Vec::new(), 0usize);
    for step in 0..=steps {
        let clip = loader.next_clip().map_err(|e| e.to_string())?;
        let t0 = Instant::now();
        let (loss, _, _) = clip_loss(&model, &config.criterion, &clip, &device, step as u64, None)
            .map_err(|e| e.to_string())?;
        let grads = optim::gradients(&model, loss.backward());
        model = optim::apply(&config.optim, &mut optimizer, model, grads, 1e-4, 1e-4).0;
        // The first step (allocation, warm-up) is not counted.
        if step > 0 {
            seconds.push(t0.elapsed().as_secs_f64());
            frames += clip.frames.len();
        }
    }
    let total: f64 = seconds.iter().sum();
    println!(
        "{preset:>5} on {name:<16} {steps} steps: {:.3} s per step, {:.3} s per frame ({:.2} frames/s)",
        total / steps as f64,
        total / frames.max(1) as f64,
        frames as f64 / total
    );
    Ok(())
}

fn main() {
    let mut presets = vec![Preset::Tiny, Preset::Small];
    let mut backends = vec!["flex".to_string(), "ndarray".to_string()];
    let mut steps = 5;
    // `cargo bench` passes `--bench` to every bench binary.
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    for pair in args.chunks(2) {
        match (pair[0].as_str(), pair.get(1)) {
            ("--preset", Some(p)) => match p.parse() {
                Ok(p) => presets = vec![p],
                Err(e) => fail(&e.to_string()),
            },
            ("--backend", Some(b)) => backends = vec![b.clone()],
            ("--steps", Some(n)) => {
                steps = n.parse().unwrap_or_else(|_| fail("--steps needs a number"))
            }
            (other, _) => fail(&format!("unknown argument {other}")),
        }
    }
    for preset in presets {
        for backend in &backends {
            let result = match backend.as_str() {
                "flex" => bench::<Autodiff<Flex>>(preset, steps.max(1), "Autodiff<Flex>"),
                "ndarray" => bench::<Autodiff<NdArray>>(preset, steps.max(1), "Autodiff<NdArray>"),
                other => Err(format!("unknown backend {other} (flex or ndarray)")),
            };
            if let Err(e) = result {
                fail(&e);
            }
        }
    }
}

fn fail(message: &str) -> ! {
    eprintln!("error: {message}");
    std::process::exit(1);
}
