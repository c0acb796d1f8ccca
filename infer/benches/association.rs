//! Time per frame of the TBD branch (two-stage association with the hybrid distance, duplicate
//! suppression and lifecycle: one `TrackletManager::step` in `tbd` mode) at 50, 200 and 1,000
//! objects per frame on a 3760 px panorama.
//!
//! Each frame the scripted decoder gives one FlexiTrack output per live tracklet (its anchor,
//! jittered; score 0.3–1 when the anchor still overlaps an object, else 0–0.2) and one
//! candidate per object (jittered, score 0.05–1), so the TBD branch sees about twice as many
//! outputs as objects before duplicate suppression. Output generation is not timed.
//!
//! Run: `cargo bench -p infer --bench association`.

use std::hint::black_box;
use std::time::{Duration, Instant};

use omnitrack_data::BBox;
use omnitrack_data::rng::Rng;
use omnitrack_infer::wrap_iou;
use omnitrack_infer::{Detection, FrameOutputs, ManagerConfig, Mode, TrackletManager};

const WIDTH: f64 = 3760.0;
const WARM_UP: usize = 20;

/// A moving object: box and velocity.
struct Object {
    bbox: BBox,
    vx: f64,
}

fn objects(n: usize, rng: &mut Rng) -> Vec<Object> {
    (0..n)
        .map(|_| {
            let (w, h) = (rng.uniform(20.0, 60.0), rng.uniform(60.0, 160.0));
            Object {
                bbox: BBox::new(rng.uniform(0.0, WIDTH), rng.uniform(100.0, 300.0), w, h),
                vx: rng.uniform(-8.0, 8.0),
            }
        })
        .collect()
}

fn jitter(b: &BBox, rng: &mut Rng) -> BBox {
    BBox::new(
        b.x + rng.uniform(-2.0, 2.0),
        b.y + rng.uniform(-2.0, 2.0),
        b.w,
        b.h,
    )
}

/// The scripted decoder outputs of the next frame.
fn frame(m: &TrackletManager, objects: &mut [Object], rng: &mut Rng) -> FrameOutputs {
    for o in objects.iter_mut() {
        o.bbox = o.bbox.shifted(o.vx).wrapped(WIDTH);
    }
    let tracks = m
        .live_tracklets()
        .iter()
        .map(|t| {
            let on_target = objects
                .iter()
                .any(|o| wrap_iou(&o.bbox, &t.anchor, WIDTH) >= 0.3);
            let score = if on_target {
                rng.uniform(0.3, 1.0)
            } else {
                rng.uniform(0.0, 0.2)
            };
            Detection::new(jitter(&t.anchor, rng), score, Vec::new())
        })
        .collect();
    let candidates = objects
        .iter()
        .map(|o| Detection::new(jitter(&o.bbox, rng), rng.uniform(0.05, 1.0), Vec::new()))
        .collect();
    FrameOutputs::new(tracks, candidates)
}

/// Mean and median step time per frame, and the mean number of outputs per frame.
fn measure(
    n: usize,
    frames: usize,
) -> Result<(Duration, Duration, f64), Box<dyn std::error::Error>> {
    let mut rng = Rng::new(n as u64);
    let mut objs = objects(n, &mut rng);
    let mut m = TrackletManager::new(ManagerConfig::default(), Mode::Tbd, WIDTH)?;
    let (mut times, mut outputs) = (Vec::with_capacity(frames), 0usize);
    for k in 0..WARM_UP + frames {
        let f = frame(&m, &mut objs, &mut rng);
        let count = f.track_outputs.len() + f.candidates.len();
        let start = Instant::now();
        black_box(m.step(f)?);
        if k >= WARM_UP {
            times.push(start.elapsed());
            outputs += count;
        }
    }
    let mean = times.iter().sum::<Duration>() / frames as u32;
    times.sort_unstable();
    Ok((mean, times[frames / 2], outputs as f64 / frames as f64))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!(
        "{:>8} {:>9} {:>12} {:>12}",
        "objects", "outputs", "mean ms", "median ms"
    );
    for (n, frames) in [(50, 400), (200, 200), (1000, 50)] {
        let (mean, median, outputs) = measure(n, frames)?;
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        println!(
            "{n:>8} {outputs:>9.0} {:>12.3} {:>12.3}",
            ms(mean),
            ms(median)
        );
    }
    Ok(())
}
