//! The static surroundings of a synthetic sequence — sky, a skyline of buildings and trees, and
//! a tiled ground plane — drawn as a function of world azimuth and elevation, so they rotate
//! with the camera's yaw and shift with its pitch and roll.

use std::f64::consts::{PI, TAU};

use super::noise::{fractal_noise, value_noise};
use crate::rng::Rng;

/// Angular resolution of the skyline table.
const SKYLINE_BINS: usize = 4096;
/// Distance of the skyline from the camera (metres); the ground ends there.
pub(crate) const SKYLINE_DISTANCE: f64 = 25.0;

#[derive(Debug, Clone, Copy, PartialEq)]
enum BlockKind {
    Building,
    Trees,
    Open,
}

/// One stretch of the skyline.
#[derive(Debug, Clone, Copy)]
struct Block {
    kind: BlockKind,
    colour: [f64; 3],
    window: [f64; 3],
}

/// Sky, skyline and ground of one sequence, plus its lighting.
#[derive(Debug, Clone)]
pub(crate) struct Backdrop {
    /// Skyline elevation (radians) per azimuth bin.
    skyline: Vec<f32>,
    /// Index into `blocks` per azimuth bin.
    block_of: Vec<u16>,
    blocks: Vec<Block>,
    ground: [f64; 3],
    tile: f64,
    grout: f64,
    zenith: [f64; 3],
    /// Sky colour at the horizon; also the haze that far things fade into.
    pub horizon: [f64; 3],
    sun_azimuth: f64,
    /// Overall brightness and colour of the light (time of day).
    tint: [f64; 3],
    seed: u64,
}

impl Backdrop {
    /// Draws surroundings from `rng`.
    pub(super) fn sample(rng: &mut Rng) -> Self {
        let (blocks, block_of, skyline) = sample_skyline(rng);
        let grounds = [
            [95.0, 95.0, 100.0],
            [150.0, 140.0, 125.0],
            [70.0, 110.0, 50.0],
            [125.0, 105.0, 80.0],
        ];
        let (zenith, horizon, tint) = match rng.below(3) {
            0 => ([70.0, 120.0, 200.0], [185.0, 205.0, 225.0], [1.0, 1.0, 1.0]),
            1 => (
                [60.0, 70.0, 130.0],
                [230.0, 170.0, 120.0],
                [0.85, 0.72, 0.6],
            ),
            _ => (
                [150.0, 155.0, 165.0],
                [200.0, 200.0, 205.0],
                [0.9, 0.9, 0.92],
            ),
        };
        Self {
            skyline,
            block_of,
            blocks,
            ground: grounds[rng.below(grounds.len())],
            tile: rng.uniform(0.4, 1.6),
            grout: rng.uniform(0.5, 0.85),
            zenith,
            horizon,
            sun_azimuth: rng.uniform(0.0, TAU),
            tint,
            seed: rng.next_u64(),
        }
    }

    /// Light falling on things facing world azimuth `azimuth`: brighter towards the sun.
    pub(super) fn light(&self, azimuth: f64) -> [f64; 3] {
        let k = 0.85 + 0.2 * (azimuth - self.sun_azimuth).cos();
        self.tint.map(|c| c * k)
    }

    /// Colour seen at world azimuth `azimuth` (with its cosine and sine) and elevation `elev`
    /// from a camera `cam_height` metres above the ground, before lighting.
    pub(super) fn colour(
        &self,
        azimuth: f64,
        cos_sin: (f64, f64),
        elev: f64,
        cam_height: f64,
    ) -> [f64; 3] {
        let base_elev = -(cam_height / SKYLINE_DISTANCE).atan();
        if elev < base_elev {
            return self.ground_colour(cos_sin, cam_height / (-elev).tan());
        }
        let bin = ((azimuth.rem_euclid(TAU) / TAU) * SKYLINE_BINS as f64) as usize % SKYLINE_BINS;
        if elev < f64::from(self.skyline[bin]) {
            let block = self.blocks[usize::from(self.block_of[bin])];
            return self.block_colour(&block, azimuth, elev, cam_height);
        }
        self.sky_colour(azimuth, elev)
    }

    fn ground_colour(&self, (c, s): (f64, f64), dist: f64) -> [f64; 3] {
        let (wx, wy) = (dist * c, dist * s);
        let (fx, fy) = (
            (wx / self.tile).rem_euclid(1.0),
            (wy / self.tile).rem_euclid(1.0),
        );
        let edge = fx.min(1.0 - fx).min(fy).min(1.0 - fy);
        // Grout lines fade with distance, where they would only alias.
        let contrast = 1.0 / (1.0 + dist / 5.0);
        let line = if edge < 0.06 {
            1.0 - (1.0 - self.grout) * contrast
        } else {
            1.0
        };
        let grain = fractal_noise(wx * 2.0, wy * 2.0, self.seed);
        let patch = value_noise(wx / 5.0, wy / 5.0, self.seed ^ 1);
        let k = line * (0.8 + 0.25 * grain * contrast.sqrt() + 0.2 * patch);
        let haze = (dist / SKYLINE_DISTANCE).min(1.0).powi(2) * 0.5;
        mix(self.ground.map(|v| v * k), self.horizon, haze)
    }

    fn block_colour(&self, block: &Block, azimuth: f64, elev: f64, cam_height: f64) -> [f64; 3] {
        match block.kind {
            BlockKind::Building => {
                let u = azimuth * SKYLINE_DISTANCE / 2.6;
                let v = (cam_height + SKYLINE_DISTANCE * elev.tan()) / 3.0;
                let (fu, fv) = (u.rem_euclid(1.0), v.rem_euclid(1.0));
                let window = v > 0.6 && (0.3..0.7).contains(&fu) && (0.3..0.75).contains(&fv);
                if window { block.window } else { block.colour }
            }
            BlockKind::Trees => {
                let n = fractal_noise(azimuth * 180.0, elev * 180.0, self.seed ^ 2);
                block.colour.map(|c| c * (0.6 + 0.7 * n))
            }
            BlockKind::Open => mix(block.colour, self.horizon, 0.4),
        }
    }

    fn sky_colour(&self, azimuth: f64, elev: f64) -> [f64; 3] {
        let up = (elev / (0.35 * PI)).clamp(0.0, 1.0);
        let sky = mix(self.horizon, self.zenith, up.sqrt());
        let cloud = value_noise(azimuth * 6.0, elev * 14.0, self.seed ^ 3);
        mix(
            sky,
            [240.0, 240.0, 245.0],
            ((cloud - 0.55) * 2.5).clamp(0.0, 0.8),
        )
    }
}

/// Blocks of buildings, trees and open stretches round the full circle.
fn sample_skyline(rng: &mut Rng) -> (Vec<Block>, Vec<u16>, Vec<f32>) {
    let deg = PI / 180.0;
    let mut blocks = Vec::new();
    let mut block_of = vec![0u16; SKYLINE_BINS];
    let mut skyline = vec![0f32; SKYLINE_BINS];
    let mut bin = 0;
    let noise_seed = rng.next_u64();
    while bin < SKYLINE_BINS && blocks.len() < usize::from(u16::MAX) {
        let width = ((rng.uniform(0.05, 0.45) / TAU) * SKYLINE_BINS as f64).ceil() as usize;
        let (kind, height) = match rng.below(20) {
            0..=9 => (BlockKind::Building, rng.uniform(4.0, 20.0) * deg),
            10..=16 => (BlockKind::Trees, rng.uniform(3.0, 10.0) * deg),
            _ => (BlockKind::Open, rng.uniform(0.3, 1.5) * deg),
        };
        let grey = rng.uniform(70.0, 200.0);
        let colour = match kind {
            BlockKind::Building => [
                grey * rng.uniform(0.85, 1.15),
                grey,
                grey * rng.uniform(0.8, 1.1),
            ],
            BlockKind::Trees => [
                rng.uniform(30.0, 70.0),
                rng.uniform(70.0, 120.0),
                rng.uniform(25.0, 55.0),
            ],
            BlockKind::Open => [110.0, 120.0, 110.0],
        };
        let window = [
            rng.uniform(30.0, 80.0),
            rng.uniform(50.0, 100.0),
            rng.uniform(80.0, 140.0),
        ];
        let index = blocks.len() as u16;
        blocks.push(Block {
            kind,
            colour,
            window,
        });
        for b in bin..(bin + width).min(SKYLINE_BINS) {
            let bump = if kind == BlockKind::Trees {
                0.7 + 0.3 * value_noise(b as f64 / 12.0, 0.0, noise_seed)
            } else {
                1.0
            };
            skyline[b] = (height * bump) as f32;
            block_of[b] = index;
        }
        bin += width;
    }
    (blocks, block_of, skyline)
}

/// `a + (b − a) t`, per channel.
pub(crate) fn mix(a: [f64; 3], b: [f64; 3], t: f64) -> [f64; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ground_below_sky_above_and_texture_varies() {
        let b = Backdrop::sample(&mut Rng::new(4));
        let down = b.colour(1.0, (1f64.cos(), 1f64.sin()), -0.6, 0.7);
        let up = b.colour(1.0, (1f64.cos(), 1f64.sin()), 1.2, 0.7);
        assert_ne!(down, up);
        let samples: Vec<[f64; 3]> = (0..64)
            .map(|i| i as f64 * 0.1)
            .map(|a| b.colour(a, (a.cos(), a.sin()), -0.3, 0.7))
            .collect();
        let distinct = samples.windows(2).filter(|w| w[0] != w[1]).count();
        assert!(distinct > 30, "ground is flat: {distinct}");
        for c in samples.iter().flatten() {
            assert!((0.0..=260.0).contains(c), "{c}");
        }
    }
}
