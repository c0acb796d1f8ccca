//! The static surroundings of a synthetic sequence — sky or ceiling, a ring of buildings, trees,
//! walls or doors, and a ground of tiles, grass or asphalt — drawn as a function of world
//! azimuth and elevation, so they rotate with the camera's yaw and shift with its pitch and
//! roll. Each [`Scenery`] family is a recipe for these; `campus` is the classic world's.

use std::f64::consts::{PI, TAU};

use super::noise::{fractal_noise, value_noise};
use super::style::Scenery;
use crate::rng::Rng;

/// Angular resolution of the skyline table.
const SKYLINE_BINS: usize = 4096;

#[derive(Debug, Clone, Copy, PartialEq)]
enum BlockKind {
    Building,
    Trees,
    Open,
    /// A painted wall with faint texture.
    Wall,
    /// A wall with a door up to 2.1 m (the door in `window`'s colour).
    Door,
    /// Bands of `colour` and `window` (vertical or horizontal), `period` metres apart.
    Stripes {
        vertical: bool,
    },
    /// A checkerboard of `colour` and `window` with squares of `period` metres.
    Checks,
    /// `colour` mottled into `window` by fractal noise of feature size `period` metres.
    Mottled,
}

impl BlockKind {
    /// The kinds only `patchwork` draws, textured in two random colours.
    fn is_patch(self) -> bool {
        matches!(self, Self::Stripes { .. } | Self::Checks | Self::Mottled)
    }
}

/// What the ground is made of.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Ground {
    /// Square tiles with grout lines.
    Tiles,
    /// Grass: mottled, no lines.
    Grass,
    /// Asphalt with dashed lane marks.
    Asphalt,
}

/// What is above the skyline.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Overhead {
    Sky,
    /// A ceiling this high above the ground (metres), with light panels.
    Ceiling(f64),
    /// A canopy this high above the ground (metres), `zenith` mottled by noise.
    Canopy(f64),
}

/// How one scenery family draws its ring: the share of each block kind (out of 20) with its
/// height range in degrees, block widths in radians, and the ring's distance.
struct Recipe {
    kinds: &'static [(BlockKind, usize, (f64, f64))],
    width: (f64, f64),
}

const CAMPUS: Recipe = Recipe {
    kinds: &[
        (BlockKind::Building, 10, (4.0, 20.0)),
        (BlockKind::Trees, 7, (3.0, 10.0)),
        (BlockKind::Open, 3, (0.3, 1.5)),
    ],
    width: (0.05, 0.45),
};
const FIELD: Recipe = Recipe {
    kinds: &[
        (BlockKind::Trees, 12, (1.5, 6.0)),
        (BlockKind::Open, 8, (0.2, 0.8)),
    ],
    width: (0.1, 0.6),
};
const STREET: Recipe = Recipe {
    kinds: &[
        (BlockKind::Building, 18, (25.0, 55.0)),
        (BlockKind::Trees, 2, (8.0, 14.0)),
    ],
    width: (0.05, 0.3),
};
/// Random textured surfaces, 3–60° high (trees to 40°), with some buildings and trees.
const PATCHWORK: Recipe = Recipe {
    kinds: &[
        (BlockKind::Stripes { vertical: true }, 4, (3.0, 60.0)),
        (BlockKind::Stripes { vertical: false }, 3, (3.0, 60.0)),
        (BlockKind::Checks, 4, (3.0, 60.0)),
        (BlockKind::Mottled, 5, (3.0, 60.0)),
        (BlockKind::Building, 2, (3.0, 60.0)),
        (BlockKind::Trees, 2, (3.0, 40.0)),
    ],
    width: (0.03, 0.6),
};

/// One stretch of the skyline.
#[derive(Debug, Clone, Copy)]
struct Block {
    kind: BlockKind,
    colour: [f64; 3],
    window: [f64; 3],
    /// Texture period of the patchwork kinds (metres).
    period: f64,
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
    ground_kind: Ground,
    overhead: Overhead,
    /// Distance of the ring from the camera (metres); the ground ends there.
    distance: f64,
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
    /// Draws surroundings of `scenery` from `rng` (`campus` exactly as the classic world did).
    pub(super) fn sample(rng: &mut Rng, scenery: Scenery) -> Self {
        let (recipe, distance, ground_kind) = match scenery {
            Scenery::Field => (&FIELD, rng.uniform(30.0, 45.0), Ground::Grass),
            Scenery::Street => (&STREET, rng.uniform(9.0, 15.0), Ground::Asphalt),
            Scenery::Corridor | Scenery::Wall => return Self::indoor(rng, scenery),
            Scenery::Patchwork => return Self::patchwork(rng),
            Scenery::Campus => (&CAMPUS, 25.0, Ground::Tiles),
        };
        let (blocks, block_of, skyline) = sample_skyline(rng, recipe);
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
        let ground = match ground_kind {
            Ground::Grass => [rng.uniform(50.0, 90.0), rng.uniform(95.0, 140.0), 45.0],
            Ground::Asphalt => [rng.uniform(55.0, 85.0); 3],
            Ground::Tiles => grounds[rng.below(grounds.len())],
        };
        Self {
            skyline,
            block_of,
            blocks,
            ground,
            ground_kind,
            overhead: Overhead::Sky,
            distance,
            tile: rng.uniform(0.4, 1.6),
            grout: rng.uniform(0.5, 0.85),
            zenith,
            horizon,
            sun_azimuth: rng.uniform(0.0, TAU),
            tint,
            seed: rng.next_u64(),
        }
    }

    /// A corridor (walls with doors, close, under a ceiling) or a plain wall round a hall.
    fn indoor(rng: &mut Rng, scenery: Scenery) -> Self {
        let corridor = scenery == Scenery::Corridor;
        let distance = if corridor {
            rng.uniform(2.5, 5.0)
        } else {
            rng.uniform(4.0, 9.0)
        };
        let ceiling = rng.uniform(2.6, 4.5);
        // The wall reaches the ceiling: its top seen from a typical camera height.
        let top = ((ceiling - 0.7) / distance).atan().to_degrees();
        let kinds: &'static [(BlockKind, usize, (f64, f64))] = if corridor {
            &[
                (BlockKind::Wall, 12, (0.0, 0.0)),
                (BlockKind::Door, 8, (0.0, 0.0)),
            ]
        } else {
            &[(BlockKind::Wall, 20, (0.0, 0.0))]
        };
        let recipe = Recipe {
            kinds,
            width: if corridor { (0.08, 0.5) } else { (1.0, 3.0) },
        };
        let (blocks, block_of, mut skyline) = sample_skyline(rng, &recipe);
        skyline.fill((top.to_radians()) as f32);
        let lamp = rng.uniform(200.0, 250.0);
        let open_roof = !corridor && rng.chance(0.4);
        Self {
            skyline,
            block_of,
            blocks,
            ground: [
                rng.uniform(90.0, 190.0),
                rng.uniform(85.0, 180.0),
                rng.uniform(80.0, 170.0),
            ],
            ground_kind: Ground::Tiles,
            overhead: if open_roof {
                Overhead::Sky
            } else {
                Overhead::Ceiling(ceiling)
            },
            distance,
            tile: rng.uniform(0.5, 1.2),
            grout: rng.uniform(0.75, 0.95),
            zenith: [lamp; 3],
            horizon: [rng.uniform(150.0, 210.0); 3],
            sun_azimuth: rng.uniform(0.0, TAU),
            tint: [1.0, rng.uniform(0.92, 1.0), rng.uniform(0.8, 1.0)],
            seed: rng.next_u64(),
        }
    }

    /// Random surfaces at a random distance, under sky or a canopy, on a random ground.
    fn patchwork(rng: &mut Rng) -> Self {
        // Log-uniform, so near rings are as common as far ones.
        let distance = (rng.uniform(3f64.ln(), 40f64.ln())).exp();
        let (blocks, block_of, skyline) = sample_skyline(rng, &PATCHWORK);
        let ground_kind = pick_ground(rng);
        let canopy = rng.chance(0.35);
        let grey = rng.uniform(60.0, 230.0);
        Self {
            skyline,
            block_of,
            blocks,
            ground: random_colour(rng),
            ground_kind,
            overhead: if canopy {
                Overhead::Canopy(rng.uniform(2.5, 8.0))
            } else {
                Overhead::Sky
            },
            distance,
            tile: rng.uniform(0.3, 2.0),
            grout: rng.uniform(0.4, 0.95),
            zenith: if canopy {
                random_colour(rng)
            } else {
                [grey * 0.6, grey * 0.8, grey]
            },
            horizon: [grey; 3],
            sun_azimuth: rng.uniform(0.0, TAU),
            tint: [1.0, rng.uniform(0.85, 1.0), rng.uniform(0.75, 1.0)],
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
        let base_elev = -(cam_height / self.distance).atan();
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
        let haze = (dist / self.distance).min(1.0).powi(2) * 0.5;
        let k = match self.ground_kind {
            Ground::Tiles => self.tiles(wx, wy, dist),
            Ground::Grass => {
                let grain = fractal_noise(wx * 3.0, wy * 3.0, self.seed);
                let patch = value_noise(wx / 3.0, wy / 3.0, self.seed ^ 1);
                0.7 + 0.35 * grain + 0.3 * patch
            }
            Ground::Asphalt => {
                let grain = fractal_noise(wx * 4.0, wy * 4.0, self.seed);
                // Dashed lane marks every 3.5 m across the world's y axis.
                let lane = (wy / 3.5).rem_euclid(1.0) < 0.03 && (wx / 3.0).rem_euclid(1.0) < 0.5;
                if lane { 2.6 } else { 0.85 + 0.3 * grain }
            }
        };
        mix(self.ground.map(|v| v * k), self.horizon, haze)
    }

    /// Brightness of tiled paving at world point `(wx, wy)`, `dist` metres away.
    fn tiles(&self, wx: f64, wy: f64, dist: f64) -> f64 {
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
        line * (0.8 + 0.25 * grain * contrast.sqrt() + 0.2 * patch)
    }

    fn block_colour(&self, block: &Block, azimuth: f64, elev: f64, cam_height: f64) -> [f64; 3] {
        match block.kind {
            BlockKind::Building => {
                let u = azimuth * self.distance / 2.6;
                let v = (cam_height + self.distance * elev.tan()) / 3.0;
                let (fu, fv) = (u.rem_euclid(1.0), v.rem_euclid(1.0));
                let window = v > 0.6 && (0.3..0.7).contains(&fu) && (0.3..0.75).contains(&fv);
                if window { block.window } else { block.colour }
            }
            BlockKind::Trees => {
                let n = fractal_noise(azimuth * 180.0, elev * 180.0, self.seed ^ 2);
                block.colour.map(|c| c * (0.6 + 0.7 * n))
            }
            BlockKind::Open => mix(block.colour, self.horizon, 0.4),
            BlockKind::Wall => {
                let n = value_noise(azimuth * 40.0, elev * 40.0, self.seed ^ 4);
                block.colour.map(|c| c * (0.93 + 0.12 * n))
            }
            BlockKind::Door => {
                let height = cam_height + self.distance * elev.tan();
                let u = (azimuth * self.distance / 1.4).rem_euclid(1.0);
                let door = height < 2.1 && (0.2..0.8).contains(&u);
                if door { block.window } else { block.colour }
            }
            BlockKind::Stripes { .. } | BlockKind::Checks | BlockKind::Mottled => {
                let u = azimuth * self.distance / block.period;
                let v = (cam_height + self.distance * elev.tan()) / block.period;
                self.patch(block, u, v)
            }
        }
    }

    /// A patchwork texture at surface coordinates `(u, v)` in periods.
    fn patch(&self, block: &Block, u: f64, v: f64) -> [f64; 3] {
        let second = match block.kind {
            BlockKind::Stripes { vertical } => (if vertical { u } else { v }).rem_euclid(1.0) < 0.5,
            BlockKind::Checks => (u.floor() + v.floor()).rem_euclid(2.0) < 1.0,
            _ => {
                return mix(
                    block.colour,
                    block.window,
                    fractal_noise(u, v, self.seed ^ 5),
                );
            }
        };
        if second { block.window } else { block.colour }
    }

    /// A ceiling `height` metres up, lit by rows of panels, seen from a camera at about 0.7 m.
    fn ceiling_colour(&self, azimuth: f64, elev: f64, height: f64) -> [f64; 3] {
        let (wx, wy) = overhead_point(azimuth, elev, height);
        let panel = (wx / 2.4).rem_euclid(1.0) < 0.3 && (wy / 1.2).rem_euclid(1.0) < 0.5;
        if panel {
            self.zenith
        } else {
            self.horizon.map(|c| c * 0.8)
        }
    }

    /// A canopy `height` metres up, seen from a camera at about 0.7 m.
    fn canopy_colour(&self, azimuth: f64, elev: f64, height: f64) -> [f64; 3] {
        let (wx, wy) = overhead_point(azimuth, elev, height);
        let n = fractal_noise(wx / 2.0, wy / 2.0, self.seed ^ 6);
        self.zenith.map(|c| c * (0.55 + 0.6 * n))
    }

    fn sky_colour(&self, azimuth: f64, elev: f64) -> [f64; 3] {
        match self.overhead {
            Overhead::Ceiling(height) => return self.ceiling_colour(azimuth, elev, height),
            Overhead::Canopy(height) => return self.canopy_colour(azimuth, elev, height),
            Overhead::Sky => {}
        }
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

/// Blocks of `recipe`'s kinds round the full circle.
fn sample_skyline(rng: &mut Rng, recipe: &Recipe) -> (Vec<Block>, Vec<u16>, Vec<f32>) {
    let deg = PI / 180.0;
    let mut blocks = Vec::new();
    let mut block_of = vec![0u16; SKYLINE_BINS];
    let mut skyline = vec![0f32; SKYLINE_BINS];
    let mut bin = 0;
    let noise_seed = rng.next_u64();
    while bin < SKYLINE_BINS && blocks.len() < usize::from(u16::MAX) {
        let (w0, w1) = recipe.width;
        let width = ((rng.uniform(w0, w1) / TAU) * SKYLINE_BINS as f64).ceil() as usize;
        let (kind, (h0, h1)) = pick_kind(recipe, rng.below(20));
        let height = rng.uniform(h0, h1) * deg;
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
            BlockKind::Wall | BlockKind::Door => [
                rng.uniform(90.0, 225.0),
                rng.uniform(90.0, 225.0),
                rng.uniform(85.0, 215.0),
            ],
            BlockKind::Stripes { .. } | BlockKind::Checks | BlockKind::Mottled => {
                random_colour(rng)
            }
        };
        let patch = kind.is_patch();
        let window = if patch {
            random_colour(rng)
        } else {
            [
                rng.uniform(30.0, 80.0),
                rng.uniform(50.0, 100.0),
                rng.uniform(80.0, 140.0),
            ]
        };
        let period = if patch { rng.uniform(0.1, 2.5) } else { 1.0 };
        let index = blocks.len() as u16;
        blocks.push(Block {
            kind,
            colour,
            window,
            period,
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

/// The kind whose share of 20 holds `draw` (the shares are cumulated in order), with its
/// height range; the last kind takes any remainder.
fn pick_kind(recipe: &Recipe, draw: usize) -> (BlockKind, (f64, f64)) {
    let mut upto = 0;
    for &(kind, share, heights) in recipe.kinds {
        upto += share;
        if draw < upto {
            return (kind, heights);
        }
    }
    let &(kind, _, heights) = recipe.kinds.last().expect("every recipe names a kind");
    (kind, heights)
}

/// The world point `(x, y)` of a plane `height` metres up seen at `azimuth` and `elev` from a
/// camera at about 0.7 m.
fn overhead_point(azimuth: f64, elev: f64, height: f64) -> (f64, f64) {
    let dist = (height - 0.7) / elev.max(1e-3).tan();
    (dist * azimuth.cos(), dist * azimuth.sin())
}

/// Any colour, each channel on its own.
fn random_colour(rng: &mut Rng) -> [f64; 3] {
    [
        rng.uniform(20.0, 235.0),
        rng.uniform(20.0, 235.0),
        rng.uniform(20.0, 235.0),
    ]
}

fn pick_ground(rng: &mut Rng) -> Ground {
    [Ground::Tiles, Ground::Grass, Ground::Asphalt][rng.below(3)]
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
        let b = Backdrop::sample(&mut Rng::new(4), Scenery::Campus);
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

    #[test]
    fn every_scenery_has_ground_below_and_a_textured_ring() {
        for scenery in Scenery::ALL {
            for seed in 0..4 {
                let b = Backdrop::sample(&mut Rng::new(seed), scenery);
                let at = |a: f64, e: f64| b.colour(a, (a.cos(), a.sin()), e, 0.7);
                let ground: Vec<[f64; 3]> = (0..64).map(|i| at(i as f64 * 0.1, -0.5)).collect();
                let ring: Vec<[f64; 3]> = (0..256).map(|i| at(i as f64 * 0.0245, 0.01)).collect();
                for c in ground.iter().chain(&ring).flatten() {
                    assert!((0.0..=260.0).contains(c), "{scenery:?}: {c}");
                }
                let varied = |v: &[[f64; 3]]| v.windows(2).filter(|w| w[0] != w[1]).count();
                assert!(varied(&ground) > 20, "{scenery:?}: flat ground");
                assert!(varied(&ring) > 20, "{scenery:?}: flat ring");
            }
        }
        // Indoors, the ring is near: ground ends at a steeper angle than outdoors.
        let corridor = Backdrop::sample(&mut Rng::new(1), Scenery::Corridor);
        let field = Backdrop::sample(&mut Rng::new(1), Scenery::Field);
        assert!(corridor.distance < 6.0 && field.distance > 25.0);
    }

    #[test]
    fn patchwork_rings_are_near_and_far_with_and_without_a_canopy() {
        let rings: Vec<Backdrop> = (0..40)
            .map(|seed| Backdrop::sample(&mut Rng::new(seed), Scenery::Patchwork))
            .collect();
        let near = rings.iter().filter(|b| b.distance < 6.0).count();
        let far = rings.iter().filter(|b| b.distance > 20.0).count();
        let canopies = rings
            .iter()
            .filter(|b| matches!(b.overhead, Overhead::Canopy(_)))
            .count();
        assert!(near >= 5 && far >= 5, "near {near}, far {far}");
        assert!((5..=25).contains(&canopies), "{canopies} canopies");
        // Its surfaces are of the patchwork kinds, in two colours each.
        let b = &rings[0];
        let patches = b
            .blocks
            .iter()
            .filter(|k| k.kind.is_patch())
            .collect::<Vec<_>>();
        assert!(patches.len() >= 5, "{} patchwork surfaces", patches.len());
        assert!(patches.iter().all(|k| k.colour != k.window));
    }
}
