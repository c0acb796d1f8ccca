//! World families: what one synthetic sequence looks like, drawn at random per sequence so that
//! a network cannot learn one renderer's look instead of what a person is.
//!
//! A [`WorldStyle`] fixes, for one sequence: the surroundings ([`Scenery`]), the body models its
//! people are drawn from ([`Body`]), the lighting, the camera (height, static tilt and radial
//! profile), the sensor (noise, vignetting, blur, motion blur, JPEG quality) and the
//! population (density, size range, groups, standing people, re-entries, carried objects,
//! static occluders). Families are split in three:
//! training and test sequences use the in-style families; training sequences also use the
//! training-only `patchwork` (random surfaces, a domain randomisation), which test sequences do
//! not, so the test split is what it was before it existed; and `heldout` sequences use families
//! that no training sequence uses, so that a score on them measures tracking in surroundings and
//! bodies never seen ([`SynthSplit::Heldout`]).
//!
//! `classic` is the generator's first world (campus scenery, one body model, neutral light and
//! sensor, a fixed camera), drawn exactly as before families existed, so earlier figures can be
//! reproduced.

use std::fmt;
use std::str::FromStr;

use super::config::{SynthConfig, SynthSplit};
use crate::rng::Rng;

/// A family of surroundings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Scenery {
    /// Open grass field, low tree lines, a wide sky.
    Field,
    /// A street canyon: tall buildings close by, asphalt with lane marks.
    Street,
    /// Buildings, trees and open stretches around tiled paving (the classic world's backdrop).
    Campus,
    /// An indoor corridor: close walls with doors, a ceiling with lights, a floor.
    Corridor,
    /// A plain painted wall around a flat floor.
    Wall,
    /// Domain randomisation: a ring at any distance from 3 to 40 m of surfaces in random
    /// colours and textures (stripes, checks, mottling), sometimes under a textured canopy.
    /// Training sequences only, so that no surroundings are familiar but the people.
    Patchwork,
}

impl Scenery {
    /// Every family: in-style, held-out, then training-only.
    pub const ALL: [Self; 6] = [
        Self::Field,
        Self::Street,
        Self::Campus,
        Self::Corridor,
        Self::Wall,
        Self::Patchwork,
    ];
    /// The families of training and test sequences.
    pub const IN_STYLE: [Self; 3] = [Self::Field, Self::Street, Self::Campus];
    /// The families that only `heldout` sequences use.
    pub const HELD_OUT: [Self; 2] = [Self::Corridor, Self::Wall];
    /// The share of training sequences drawn as `patchwork`, the training-only family.
    pub const PATCHWORK_SHARE: f64 = 0.3;

    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Field => "field",
            Self::Street => "street",
            Self::Campus => "campus",
            Self::Corridor => "corridor",
            Self::Wall => "wall",
            Self::Patchwork => "patchwork",
        }
    }
}

/// A body model: proportions, silhouette and clothing layout of a person.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Body {
    /// Articulated walker: legs, torso, swinging arms, neck and head (the classic figure).
    Walker,
    /// A long coat or dress flaring from the shoulders to below the knees, legs beneath.
    Coat,
    /// Broad and short-legged, in a bulky jacket and a hat.
    Bulky,
}

impl Body {
    /// The body models of training and test sequences.
    pub const IN_STYLE: [Self; 2] = [Self::Walker, Self::Coat];
    /// The body models that only `heldout` sequences use.
    pub const HELD_OUT: [Self; 1] = [Self::Bulky];
}

/// Which world a split's sequences are drawn from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum StyleChoice {
    /// A family drawn at random per sequence from the split's families.
    #[default]
    Random,
    /// One scenery for every sequence; everything else still drawn per sequence.
    Scenery(Scenery),
    /// The generator's first world, drawn exactly as before families existed.
    Classic,
}

impl fmt::Display for StyleChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Random => f.write_str("random"),
            Self::Classic => f.write_str("classic"),
            Self::Scenery(s) => f.write_str(s.name()),
        }
    }
}

impl serde::Serialize for StyleChoice {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for StyleChoice {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

impl FromStr for StyleChoice {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "random" => Ok(Self::Random),
            "classic" => Ok(Self::Classic),
            _ => Scenery::ALL
                .into_iter()
                .find(|f| f.name() == s)
                .map(Self::Scenery)
                .ok_or_else(|| {
                    let names: Vec<&str> = Scenery::ALL.iter().map(|f| f.name()).collect();
                    format!(
                        "unknown style '{s}': expected random, classic or one of {}",
                        names.join(", ")
                    )
                }),
        }
    }
}

/// How the camera maps elevation to image rows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Projection {
    /// Rows linear in elevation (equirectangular).
    Equirectangular,
    /// A panoramic annular lens's radial profile: rows follow `2·tan(elevation / 2)`, so the
    /// image stretches away from the horizon (stereographic).
    Annular,
}

/// Light of one sequence, applied to every pixel after drawing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Lighting {
    /// Per-channel gain: exposure times white balance (1 = unchanged).
    pub gain: [f64; 3],
    /// Darkness of the shadow under each person, 0 (none) to 1 (black).
    pub shadow: f64,
}

/// Sensor effects of one sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Sensor {
    /// Amplitude of the per-pixel noise (0–255 scale; the classic world's is 3.5, uniform).
    pub noise: f64,
    /// Gaussian read noise added on top, standard deviation on the 0–255 scale.
    pub read_noise: f64,
    /// Darkening towards the top and bottom rows, 0 (none) to 1.
    pub vignetting: f64,
    /// JPEG quality the frame is compressed at in the camera (100: not compressed).
    pub jpeg_quality: u8,
    /// Defocus: Gaussian blur's standard deviation in pixels (0: sharp).
    pub blur: f32,
    /// Motion blur: length of the horizontal smear in pixels (at most 1: none).
    pub motion_blur: f32,
}

/// The camera of one sequence.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CameraStyle {
    /// Height above the ground (metres).
    pub height: f64,
    /// Static forward pitch and sideways roll of the mount (radians).
    pub pitch: f64,
    /// See `pitch`.
    pub roll: f64,
    /// Elevation-to-row profile.
    pub projection: Projection,
}

/// Who is in one sequence and how they move.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Population {
    /// Body models people are drawn from.
    pub bodies: Vec<Body>,
    /// Mean number of people present at once.
    pub crowd: f64,
    /// Closest approach and ring radius (metres).
    pub min_distance: f64,
    /// See `min_distance`.
    pub max_distance: f64,
    /// Probability that a person walks with a companion.
    pub group: f64,
    /// Probability that a person stands still for the whole sequence.
    pub standing: f64,
    /// Probability that a person leaves and comes back later under the same identity.
    pub reentry: f64,
    /// Probability that a person carries a bag or a box.
    pub carry: f64,
    /// Static occluders (pillars, bins, bushes) standing between the camera and the people.
    pub occluders: usize,
}

/// Everything that fixes the look of one sequence.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct WorldStyle {
    /// The surroundings.
    pub scenery: Scenery,
    /// The light.
    pub light: Lighting,
    /// The sensor.
    pub sensor: Sensor,
    /// The camera.
    pub camera: CameraStyle,
    /// The people.
    pub people: Population,
    /// `true` for the classic world, which draws its people and backdrop as it always did.
    pub classic: bool,
}

impl WorldStyle {
    /// The classic world under `config`'s knobs.
    pub(crate) fn classic(config: &SynthConfig) -> Self {
        Self {
            scenery: Scenery::Campus,
            light: Lighting {
                gain: [1.0; 3],
                shadow: 0.0,
            },
            sensor: Sensor {
                noise: 3.5,
                read_noise: 0.0,
                vignetting: 0.0,
                jpeg_quality: 100,
                blur: 0.0,
                motion_blur: 0.0,
            },
            camera: CameraStyle {
                height: config.camera_height,
                pitch: 0.0,
                roll: 0.0,
                projection: Projection::Equirectangular,
            },
            people: Population {
                bodies: vec![Body::Walker],
                crowd: config.crowd,
                min_distance: config.min_distance,
                max_distance: config.max_distance,
                group: 0.0,
                standing: 0.0,
                reentry: 0.0,
                carry: 0.0,
                occluders: 0,
            },
            classic: true,
        }
    }

    /// Draws the world of one sequence of `split` under `config` (its `style` decides whether
    /// and how the families are drawn).
    pub(crate) fn sample(rng: &mut Rng, config: &SynthConfig, split: SynthSplit) -> Self {
        if draws_classic(rng, config, split) {
            return Self::classic(config);
        }
        let held_out = split == SynthSplit::Heldout;
        let scenery = match config.style {
            StyleChoice::Classic => return Self::classic(config),
            StyleChoice::Scenery(s) => s,
            StyleChoice::Random if held_out => pick(rng, &Scenery::HELD_OUT),
            StyleChoice::Random if split == SynthSplit::Train => pick_training(rng),
            StyleChoice::Random => pick(rng, &Scenery::IN_STYLE),
        };
        let bodies = if held_out {
            Body::HELD_OUT.to_vec()
        } else {
            Body::IN_STYLE.to_vec()
        };
        let night = rng.chance(0.15);
        Self {
            scenery,
            light: sample_light(rng, night),
            sensor: sample_sensor(rng, night),
            camera: sample_camera(rng, config),
            people: sample_people(rng, config, bodies),
            classic: false,
        }
    }
}

fn pick<T: Copy>(rng: &mut Rng, from: &[T]) -> T {
    from[rng.below(from.len())]
}

/// Whether a training sequence under `random` is the classic world, by `classic_share`. The
/// draw is skipped at share 0 so that the other sequences stay as they were without it.
fn draws_classic(rng: &mut Rng, config: &SynthConfig, split: SynthSplit) -> bool {
    let random_training = config.style == StyleChoice::Random && split == SynthSplit::Train;
    random_training && config.classic_share > 0.0 && rng.chance(config.classic_share)
}

/// `patchwork` with its share, else an in-style family. Test sequences never come here, so
/// they stay as they were before `patchwork` existed.
fn pick_training(rng: &mut Rng) -> Scenery {
    if rng.chance(Scenery::PATCHWORK_SHARE) {
        Scenery::Patchwork
    } else {
        pick(rng, &Scenery::IN_STYLE)
    }
}

/// Exposure, white balance (warm to cool) and shadows; night is dark and bluish.
fn sample_light(rng: &mut Rng, night: bool) -> Lighting {
    let exposure = if night {
        rng.uniform(0.3, 0.55)
    } else {
        rng.uniform(0.7, 1.3)
    };
    let warmth = rng.uniform(-0.15, 0.15);
    let tint = rng.uniform(-0.05, 0.05);
    Lighting {
        gain: [
            exposure * (1.0 + warmth),
            exposure * (1.0 + tint),
            exposure * (1.0 - warmth + if night { 0.15 } else { 0.0 }),
        ],
        shadow: if night { 0.0 } else { rng.uniform(0.0, 0.5) },
    }
}

fn sample_sensor(rng: &mut Rng, night: bool) -> Sensor {
    Sensor {
        noise: rng.uniform(1.0, 6.0),
        read_noise: if night {
            rng.uniform(6.0, 14.0)
        } else {
            rng.uniform(0.0, 4.0)
        },
        vignetting: rng.uniform(0.0, 0.35),
        jpeg_quality: if rng.chance(0.5) {
            rng.uniform(35.0, 95.0) as u8
        } else {
            100
        },
        blur: if rng.chance(0.4) {
            rng.uniform(0.3, 1.2) as f32
        } else {
            0.0
        },
        motion_blur: if rng.chance(0.25) {
            rng.uniform(1.5, 5.0) as f32
        } else {
            0.0
        },
    }
}

fn sample_camera(rng: &mut Rng, config: &SynthConfig) -> CameraStyle {
    let deg = std::f64::consts::PI / 180.0;
    CameraStyle {
        height: (config.camera_height * rng.uniform(0.65, 1.7)).min(1.35),
        pitch: rng.uniform(-4.0, 4.0) * deg,
        roll: rng.uniform(-3.0, 3.0) * deg,
        projection: if rng.chance(0.3) {
            Projection::Annular
        } else {
            Projection::Equirectangular
        },
    }
}

fn sample_people(rng: &mut Rng, config: &SynthConfig, bodies: Vec<Body>) -> Population {
    // Distances scale together, so people's image sizes shift as a whole.
    let scale = rng.uniform(0.8, 1.3);
    Population {
        bodies,
        crowd: config.crowd * rng.uniform(0.4, 1.8),
        min_distance: (config.min_distance * scale).max(0.5),
        max_distance: config.max_distance * scale,
        group: rng.uniform(0.0, 0.4),
        standing: rng.uniform(0.0, 0.2),
        reentry: rng.uniform(0.0, 0.3),
        carry: rng.uniform(0.0, 0.4),
        occluders: rng.below(7),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_and_print() {
        for s in [
            "random",
            "classic",
            "field",
            "street",
            "campus",
            "corridor",
            "wall",
            "patchwork",
        ] {
            assert_eq!(s.parse::<StyleChoice>().unwrap().to_string(), s);
        }
        let json = serde_json::to_string(&StyleChoice::Scenery(Scenery::Corridor)).unwrap();
        assert_eq!(json, "\"corridor\"");
        let back: StyleChoice = serde_json::from_str(&json).unwrap();
        assert_eq!(back, StyleChoice::Scenery(Scenery::Corridor));
        assert!(serde_json::from_str::<StyleChoice>("\"jungle\"").is_err());
        let err = "jungle".parse::<StyleChoice>().unwrap_err();
        assert!(err.contains("jungle") && err.contains("corridor"), "{err}");
    }

    #[test]
    fn held_out_families_never_reach_training_sequences() {
        let config = SynthConfig::default();
        let mut patchwork = 0;
        for seed in 0..200 {
            let train = WorldStyle::sample(&mut Rng::new(seed), &config, SynthSplit::Train);
            assert!(
                Scenery::IN_STYLE.contains(&train.scenery) || train.scenery == Scenery::Patchwork
            );
            patchwork += usize::from(train.scenery == Scenery::Patchwork);
            let test = WorldStyle::sample(&mut Rng::new(seed), &config, SynthSplit::Test);
            assert!(Scenery::IN_STYLE.contains(&test.scenery));
            assert!(
                train
                    .people
                    .bodies
                    .iter()
                    .all(|b| Body::IN_STYLE.contains(b))
            );
            let held = WorldStyle::sample(&mut Rng::new(seed), &config, SynthSplit::Heldout);
            assert!(Scenery::HELD_OUT.contains(&held.scenery));
            assert!(
                held.people
                    .bodies
                    .iter()
                    .all(|b| Body::HELD_OUT.contains(b))
            );
        }
        // About 30 % of 200 (binomial standard deviation 6.5).
        assert!(
            (40..=80).contains(&patchwork),
            "{patchwork} patchwork sequences"
        );
    }

    #[test]
    fn a_classic_share_draws_classic_training_sequences_only() {
        let shared = SynthConfig {
            classic_share: 0.25,
            ..SynthConfig::default()
        };
        let none = SynthConfig::default();
        let mut classic = 0;
        for seed in 0..200 {
            let train = WorldStyle::sample(&mut Rng::new(seed), &shared, SynthSplit::Train);
            classic += usize::from(train.classic);
            for split in [SynthSplit::Test, SynthSplit::Heldout] {
                let a = WorldStyle::sample(&mut Rng::new(seed), &shared, split);
                assert_eq!(a, WorldStyle::sample(&mut Rng::new(seed), &none, split));
            }
        }
        // About 25 % of 200 (binomial standard deviation 6.1).
        assert!((30..=70).contains(&classic), "{classic} classic sequences");
        let bad = SynthConfig {
            classic_share: 1.5,
            ..SynthConfig::default()
        };
        assert!(bad.validate().unwrap_err().contains("classic share"));
        let fixed = SynthConfig {
            style: StyleChoice::Scenery(Scenery::Wall),
            ..shared
        };
        assert!(fixed.validate().unwrap_err().contains("style random"));
    }

    #[test]
    fn a_named_style_fixes_the_scenery_and_classic_is_fixed() {
        let config = SynthConfig {
            style: StyleChoice::Scenery(Scenery::Wall),
            ..SynthConfig::default()
        };
        let s = WorldStyle::sample(&mut Rng::new(3), &config, SynthSplit::Train);
        assert_eq!(s.scenery, Scenery::Wall);
        let classic = SynthConfig {
            style: StyleChoice::Classic,
            ..SynthConfig::default()
        };
        let a = WorldStyle::sample(&mut Rng::new(3), &classic, SynthSplit::Test);
        assert_eq!(a, WorldStyle::classic(&classic));
        assert!(a.classic);
    }
}
