//! Full-pipeline frames/s: JPEG decoding, the 360° extension and resizing, the network forward
//! (backbone, DynamicSSM, encoder, ExpertTrack Memory, decoder) and one Tracklet Management
//! step per frame, on the binaries' backend (Flex; wgpu with `--features wgpu`).
//!
//! The frames are a synthetic test sequence written to a temporary folder as JPEG, so the
//! timing includes reading them from disk. The network is a trained checkpoint (`--checkpoint`,
//! default the shipped `checkpoints/small-synth`, built in) or, with `--preset`, a freshly initialised
//! preset: the cost per frame is the same, except that an untrained network keeps fewer
//! tracklets alive, so fewer FlexiTrack instances.
//!
//! ```text
//! cargo bench -p infer --bench pipeline                                   # small, 60 frames
//! cargo bench -p infer --bench pipeline -- --checkpoint runs/X/checkpoint --frames 150 --mode auto
//! cargo bench -p infer --bench pipeline -- --preset tiny
//! cargo bench -p infer --bench pipeline -- --norm running   # BatchNorms folded (default: frame)
//! ```

use std::path::PathBuf;
use std::time::Instant;

use clap::ValueEnum;
use omnitrack_data::clip::JRDB_EXTEND_FRACTION;
use omnitrack_data::dataset::ReadOptions;
use omnitrack_data::dataset::mot::read_mot_sequence;
use omnitrack_data::synth::{DEFAULT_SEED, SynthConfig, SynthSequence, SynthSplit};
use omnitrack_infer::network::{InferBackend, NetworkTracker, NormStatistics, load};
use omnitrack_infer::run_dir::given_checkpoint;
use omnitrack_infer::{FrameModel, Mode, ResolvedCheckpoint, TrackOptions, track_sequence};
use omnitrack_model::Preset;

struct Options {
    checkpoint: Option<ResolvedCheckpoint>,
    preset: Preset,
    frames: usize,
    mode: Mode,
    norm: NormStatistics,
}

fn parse() -> Result<Options, String> {
    let mut o = Options {
        checkpoint: Some(ResolvedCheckpoint::Shipped),
        preset: Preset::Small,
        frames: 60,
        mode: Mode::Auto,
        norm: NormStatistics::default(),
    };
    // `cargo bench` passes `--bench` to every bench binary.
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| a != "--bench")
        .collect();
    for pair in args.chunks(2) {
        let value = pair.get(1).ok_or(format!("{} needs a value", pair[0]))?;
        match pair[0].as_str() {
            "--checkpoint" => {
                let dir = given_checkpoint(&PathBuf::from(value)).map_err(|e| e.to_string())?;
                o.checkpoint = Some(ResolvedCheckpoint::Given(dir));
            }
            "--preset" => {
                o.preset = value.parse().map_err(|e| format!("--preset: {e}"))?;
                o.checkpoint = None;
            }
            "--frames" => o.frames = value.parse().map_err(|e| format!("--frames: {e}"))?,
            "--mode" => o.mode = value.parse().map_err(|e| format!("--mode: {e}"))?,
            "--norm" => {
                o.norm =
                    NormStatistics::from_str(value, false).map_err(|e| format!("--norm: {e}"))?
            }
            other => return Err(format!("unknown option {other}")),
        }
    }
    Ok(o)
}

fn model(o: &Options) -> Result<(Box<dyn FrameModel>, String), String> {
    match &o.checkpoint {
        Some(checkpoint) => Ok((
            load(checkpoint, o.norm).map_err(|e| e.to_string())?,
            checkpoint.to_string(),
        )),
        None => {
            let device = Default::default();
            let network = o
                .preset
                .config()
                .init::<InferBackend>(&device)
                .map_err(|e| e.to_string())?;
            let tracker = NetworkTracker::new(network, JRDB_EXTEND_FRACTION, o.norm, device);
            Ok((Box::new(tracker), format!("untrained {}", o.preset.name())))
        }
    }
}

fn run() -> Result<(), String> {
    let o = parse()?;
    let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
    let config = SynthConfig {
        frames: o.frames,
        ..SynthConfig::default()
    };
    let seq = SynthSequence::for_split(&config, DEFAULT_SEED, SynthSplit::Test, 0)
        .map_err(|e| e.to_string())?;
    let seq_dir = dir.path().join(seq.name());
    seq.write_mot(&seq_dir, &|_| {})
        .map_err(|e| e.to_string())?;
    let sequence = read_mot_sequence(&seq_dir, &ReadOptions::default())
        .map_err(|e| e.to_string())?
        .sequence;
    let (mut model, name) = model(&o)?;
    let options = TrackOptions::new(o.mode);
    // One untimed pass warms up allocations and caches.
    track_sequence(model.as_mut(), &sequence, &options, &mut |_| Ok(()))
        .map_err(|e| e.to_string())?;
    let start = Instant::now();
    let tracks = track_sequence(model.as_mut(), &sequence, &options, &mut |_| Ok(()))
        .map_err(|e| e.to_string())?;
    let seconds = start.elapsed().as_secs_f64();
    println!(
        "{name}, mode {:?}, norm {:?}, {}x{} frames: {:.1} ms per frame, {:.2} frames/s ({} result rows)",
        o.mode,
        o.norm,
        sequence.width,
        sequence.height,
        1e3 * seconds / o.frames as f64,
        o.frames as f64 / seconds,
        tracks.rows.len()
    );
    Ok(())
}

fn main() {
    if let Err(e) = run() {
        eprintln!("pipeline bench: {e}");
        std::process::exit(2);
    }
}
