//! Throughput of the clip pipeline — JPEG decode (or, for the in-memory synthetic data,
//! rendering), 360° extension, resize and ImageNet normalisation — at the `small` preset's
//! input (128×512) and the `paper` preset's (480×4160, from JRDB-sized 3760×480 panoramas), per
//! stage on one thread and end to end through the background loader with 1 and 2 workers; and
//! the cost of the full augmentation against the light default: the transform with every one
//! of its effects on, and the loader with `AugmentConfig::full()` (each effect in some clips).
//!
//! Run: `cargo bench -p data --bench clip_pipeline`.

use std::sync::Arc;
use std::time::Instant;

use omnitrack_data::clip::{AugmentConfig, Augmentation, ClipConfig, ClipLoader, Cutout, Plan};
use omnitrack_data::dataset::ReadOptions;
use omnitrack_data::dataset::mot::read_mot_sequence;
use omnitrack_data::sequence::Sequence;
use omnitrack_data::synth::{SynthConfig, SynthSequence};

/// Frames written per benchmark sequence.
const FRAMES: usize = 24;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = tempfile::tempdir()?;
    // (name, source width, height, from disk (JPEG) or rendered in memory, preset, frames timed)
    let cases = [
        (
            "small (512x128 JPEG -> 128x512)",
            512,
            128,
            true,
            ClipConfig::small(),
            120,
        ),
        (
            "small (512x128 rendered -> 128x512)",
            512,
            128,
            false,
            ClipConfig::small(),
            120,
        ),
        (
            "small (3760x480 JPEG -> 128x512)",
            3760,
            480,
            true,
            ClipConfig::small(),
            40,
        ),
        (
            "paper (3760x480 JPEG -> 480x4160)",
            3760,
            480,
            true,
            ClipConfig::paper(),
            30,
        ),
    ];
    println!(
        "clip pipeline throughput, {} CPU threads available",
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    println!(
        "per frame on one thread (CPU time): decode (or render), then extend+resize+normalise;"
    );
    println!("then wall-clock");
    println!("frames/s through the background loader (clips of the preset's length, augmented);");
    println!("full: the transform with every effect of the full augmentation on, and the loader");
    println!("with AugmentConfig::full()");
    println!(
        "{:<38} {:>10} {:>10} {:>12} {:>14} {:>14} {:>10} {:>14}",
        "case",
        "decode ms",
        "transf ms",
        "1 thread f/s",
        "loader 1 w f/s",
        "loader 2 w f/s",
        "full ms",
        "full 2 w f/s"
    );
    for (i, (name, width, height, from_disk, config, frames)) in cases.into_iter().enumerate() {
        let synth = SynthConfig {
            width,
            height,
            frames: FRAMES,
            ..SynthConfig::default()
        };
        let generator = SynthSequence::new(&synth, 7, format!("bench{i}"))?;
        let sequence = if from_disk {
            let seq_dir = dir.path().join(format!("seq{i}"));
            generator.write_mot(&seq_dir, &|_| {})?;
            read_mot_sequence(&seq_dir, &ReadOptions::default())?.sequence
        } else {
            generator.into_sequence()?
        };
        let (decode, transform) = stage_times(&sequence, &config, LIGHT, frames)?;
        let (_, full_transform) = stage_times(&sequence, &config, full(), frames)?;
        let loader: Vec<f64> = [1, 2]
            .iter()
            .map(|&w| loader_rate(&sequence, &config, w, frames))
            .collect::<Result<_, _>>()?;
        let full_config = ClipConfig {
            augment: AugmentConfig::full(),
            ..config.clone()
        };
        let full_loader = loader_rate(&sequence, &full_config, 2, frames)?;
        println!(
            "{name:<38} {:>10.2} {:>10.2} {:>12.1} {:>14.1} {:>14.1} {:>10.2} {:>14.1}",
            decode * 1e3,
            transform * 1e3,
            1.0 / (decode + transform),
            loader[0],
            loader[1],
            full_transform * 1e3,
            full_loader
        );
    }
    Ok(())
}

/// A light augmentation: roll, mirror and colour jitter.
const LIGHT: Augmentation = Augmentation {
    roll: 0.3,
    flip: true,
    brightness: 1.1,
    contrast: 0.9,
    saturation: 1.1,
    ..Augmentation::IDENTITY
};

/// The light augmentation with every effect of the full one on, at mid strength.
fn full() -> Augmentation {
    let cut = |x: f32, colour: [u8; 3]| {
        Some(Cutout {
            x,
            y: 0.3,
            w: 0.07,
            h: 0.07,
            colour,
        })
    };
    let mut cutouts = [None; omnitrack_data::clip::MAX_CUTOUTS];
    cutouts[..2].copy_from_slice(&[cut(0.2, [128; 3]), cut(0.7, [30, 200, 90])]);
    Augmentation {
        zoom: 1.15,
        zoom_offset: 0.5,
        blur_sigma: 0.75,
        motion_blur: 4.0,
        noise_sigma: 4.0,
        noise_seed: 1,
        jpeg_quality: Some(60),
        cutouts,
        ..LIGHT
    }
}

/// Mean seconds per frame of decoding and of the transform under `aug` on this thread: CPU
/// time where Linux reports it (so other load on the machine does not inflate it), wall time
/// otherwise.
fn stage_times(
    sequence: &Sequence,
    config: &ClipConfig,
    aug: Augmentation,
    frames: usize,
) -> Result<(f64, f64), Box<dyn std::error::Error>> {
    let plan = Plan::new(config, sequence.width, sequence.height, aug)?;
    let (mut decode, mut transform, mut checksum) = (0.0, 0.0, 0.0f64);
    for k in 0..frames {
        let t0 = now();
        let image = sequence.frames[k % sequence.len()].image.load()?;
        let t1 = now();
        let out = plan.frame_image(&image, k as u64)?;
        let t2 = now();
        checksum += f64::from(out[out.len() / 2]);
        decode += t1 - t0;
        transform += t2 - t1;
    }
    // Keeps the work observable so it cannot be optimised away.
    assert!(checksum.is_finite());
    Ok((decode / frames as f64, transform / frames as f64))
}

/// This thread's CPU time in seconds (`/proc/thread-self/schedstat`), or wall time since the
/// first call where that file is missing.
fn now() -> f64 {
    static START: std::sync::OnceLock<Instant> = std::sync::OnceLock::new();
    let cpu = std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| {
            s.split_whitespace()
                .next()
                .and_then(|v| v.parse::<f64>().ok())
        })
        .filter(|&ns| ns > 0.0);
    cpu.map_or_else(
        || START.get_or_init(Instant::now).elapsed().as_secs_f64(),
        |ns| ns * 1e-9,
    )
}

/// Frames per second delivered by the background loader with `workers` threads.
fn loader_rate(
    sequence: &Sequence,
    config: &ClipConfig,
    workers: usize,
    frames: usize,
) -> Result<f64, Box<dyn std::error::Error>> {
    let config = ClipConfig {
        workers,
        queue: 4,
        ..config.clone()
    };
    let mut loader = ClipLoader::new(Arc::new(vec![sequence.clone()]), &config, 0)?;
    loader.next_clip()?; // start-up
    let t0 = Instant::now();
    let mut delivered = 0;
    while delivered < frames {
        delivered += loader.next_clip()?.frames.len();
    }
    Ok(delivered as f64 / t0.elapsed().as_secs_f64())
}
