//! The world of one synthetic sequence: walking figures on the ground plane around the camera
//! and the camera's own motion (yaw, gait pitch/roll, vertical bobbing).
//!
//! Everything is an analytic function of time, so any frame can be rendered on its own, in any
//! order, with the same result.

use std::f64::consts::{PI, TAU};

use super::SynthConfig;
use super::body::Part;
use super::style::{Body, CameraStyle, Population, WorldStyle};
use crate::rng::Rng;

/// How a figure's shirt is patterned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Pattern {
    Plain,
    Stripes,
    TwoTone,
    /// A check pattern of the two shirt colours.
    Checks,
}

/// Something a person carries, drawn beside or in front of the body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Carry {
    /// A bag hanging at the hip on one side (`side` ±1).
    Bag { side: f64, colour: [f64; 3] },
    /// A box held in front of the chest.
    Box { colour: [f64; 3] },
}

/// Colours and pattern of a figure.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Look {
    pub shirt: [f64; 3],
    pub shirt2: [f64; 3],
    pub pattern: Pattern,
    pub pants: [f64; 3],
    pub skin: [f64; 3],
    pub hair: [f64; 3],
}

/// A person walking a straight line (with lateral sway and an optional pause) through the
/// ring of visible distances.
#[derive(Debug, Clone)]
pub(crate) struct Figure {
    /// Track identity, 1-based, in order of entry.
    pub id: u64,
    pub t_enter: f64,
    pub t_exit: f64,
    /// Ground position at `t_enter` (metres, world frame).
    origin: [f64; 2],
    /// Unit walking direction.
    pub heading: [f64; 2],
    speed: f64,
    /// Pause: starts after this much walking time, lasts `pause_len` seconds.
    pause_at: f64,
    pause_len: f64,
    sway: (f64, f64, f64),
    /// Standing height (metres) and torso half-width.
    pub height: f64,
    pub shoulder: f64,
    step_freq: f64,
    step_phase: f64,
    pub look: Look,
    /// Body model and what the figure carries.
    pub body: Body,
    pub carry: Option<Carry>,
}

impl Figure {
    /// Seconds of walking done by time `t` (the pause stops the clock).
    fn walked(&self, t: f64) -> f64 {
        let since = t - self.t_enter;
        since - (since - self.pause_at).clamp(0.0, self.pause_len)
    }

    /// Ground position at time `t`, or `None` when the figure is not in the scene.
    pub(super) fn position(&self, t: f64) -> Option<[f64; 2]> {
        if t < self.t_enter || t > self.t_exit {
            return None;
        }
        let s = self.speed * self.walked(t);
        let (amp, freq, phase) = self.sway;
        let side = amp * (TAU * freq * t + phase).sin();
        let [ux, uy] = self.heading;
        Some([
            self.origin[0] + s * ux - side * uy,
            self.origin[1] + s * uy + side * ux,
        ])
    }

    /// Gait phase in radians (constant while paused, so the legs stop).
    pub(super) fn step_phase(&self, t: f64) -> f64 {
        TAU * self.step_freq * self.walked(t) + self.step_phase
    }

    /// Half the stride length in metres (0 while paused).
    pub(super) fn half_stride(&self, t: f64) -> f64 {
        let since = t - self.t_enter;
        let paused = since > self.pause_at && since < self.pause_at + self.pause_len;
        if paused {
            0.0
        } else {
            0.35 * self.speed.min(1.6)
        }
    }
}

/// Camera pose at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Pose {
    /// Heading of the image centre column in the world (radians).
    pub yaw: f64,
    /// Forward pitch and sideways roll (radians, small).
    pub pitch: f64,
    pub roll: f64,
    /// Camera height above the ground (metres).
    pub cam_height: f64,
}

/// The platform whose motion the camera rides, as in QuadTrack and BipTrack.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Platform {
    /// Periodic pitch and roll and vertical bobbing at the gait frequency (QuadTrack).
    Quadruped,
    /// Smooth rolling, slow pitch, and bursts of gait-like stepping (BipTrack).
    WheelLegged,
}

/// The camera's motion over the sequence.
#[derive(Debug, Clone)]
pub(crate) struct Ego {
    pub platform: Platform,
    yaw0: f64,
    yaw_drift: f64,
    yaw_waves: [(f64, f64, f64); 3],
    cam_height: f64,
    gait_freq: f64,
    pitch_amp: f64,
    roll_amp: f64,
    bob_amp: f64,
    /// Static tilt of the mount, added to the motion's pitch and roll.
    tilt: (f64, f64),
    slow_freq: f64,
    burst_freq: f64,
    phase: f64,
}

impl Ego {
    fn sample(rng: &mut Rng, config: &SynthConfig, camera: &CameraStyle) -> Self {
        let deg = PI / 180.0;
        let m = config.motion_scale;
        let platform = if rng.chance(0.5) {
            Platform::Quadruped
        } else {
            Platform::WheelLegged
        };
        let wave = |r: &mut Rng| {
            (
                r.uniform(0.0, 0.6) * m,
                r.uniform(0.02, 0.12),
                r.uniform(0.0, TAU),
            )
        };
        let yaw_waves = [wave(rng), wave(rng), wave(rng)];
        let (pitch_amp, roll_amp, bob_amp) = match platform {
            Platform::Quadruped => (
                rng.uniform(1.0, 2.5) * deg,
                rng.uniform(0.5, 1.5) * deg,
                rng.uniform(0.01, 0.03),
            ),
            Platform::WheelLegged => (
                rng.uniform(1.5, 3.0) * deg,
                rng.uniform(0.5, 1.5) * deg,
                rng.uniform(0.005, 0.02),
            ),
        };
        Self {
            platform,
            yaw0: rng.uniform(0.0, TAU),
            yaw_drift: rng.uniform(-0.25, 0.25) * m,
            yaw_waves,
            cam_height: camera.height,
            gait_freq: rng.uniform(1.6, 2.6),
            pitch_amp: pitch_amp * m,
            roll_amp: roll_amp * m,
            bob_amp: bob_amp * m,
            tilt: (camera.pitch, camera.roll),
            slow_freq: rng.uniform(0.1, 0.4),
            burst_freq: rng.uniform(0.05, 0.15),
            phase: rng.uniform(0.0, TAU),
        }
    }

    /// The camera pose at time `t` (seconds).
    pub(super) fn pose(&self, t: f64) -> Pose {
        let waves: f64 = self
            .yaw_waves
            .iter()
            .map(|&(a, f, p)| a * (TAU * f * t + p).sin())
            .sum();
        let yaw = self.yaw0 + self.yaw_drift * t + waves;
        let g = TAU * self.gait_freq * t + self.phase;
        let (pitch, roll, bob) = match self.platform {
            Platform::Quadruped => (
                self.pitch_amp * g.sin(),
                self.roll_amp * (0.5 * g).sin(),
                self.bob_amp * (g + 0.7).sin(),
            ),
            Platform::WheelLegged => {
                // Stepping happens in bursts: a sharp envelope of a slow sine gates the gait.
                let burst = (TAU * self.burst_freq * t + self.phase)
                    .sin()
                    .max(0.0)
                    .powi(4);
                let slow = TAU * self.slow_freq * t + self.phase;
                let pitch = 0.6 * self.pitch_amp * slow.sin() + self.pitch_amp * burst * g.sin();
                (
                    pitch,
                    self.roll_amp * (0.7 * slow).cos(),
                    self.bob_amp * burst * g.sin(),
                )
            }
        };
        Pose {
            yaw,
            pitch: pitch + self.tilt.0,
            roll: roll + self.tilt.1,
            cam_height: self.cam_height + bob,
        }
    }
}

/// A static object on the ground that hides what stands behind it: a pillar, a bin or a bush.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Occluder {
    /// Ground position (metres, world frame).
    pub position: [f64; 2],
    pub half_width: f64,
    pub height: f64,
    pub colour: [f64; 3],
    /// A bush is round; pillars and bins are straight.
    pub round: bool,
}

impl Occluder {
    /// The run it covers at height `z` metres.
    pub(super) fn run(&self, z: f64) -> Option<Part> {
        let half_width = if self.round {
            let u = 2.0 * z / self.height - 1.0;
            self.half_width * (1.0 - u * u).max(0.0).sqrt().max(0.2)
        } else {
            self.half_width
        };
        Some(Part {
            offset: 0.0,
            half_width,
            colour: self.colour,
            checks: None,
        })
    }

    /// An occluder inside the ring people walk through.
    pub(super) fn sample(rng: &mut Rng, people: &Population) -> Self {
        let (d, angle) = (
            rng.uniform(people.min_distance, 0.8 * people.max_distance),
            rng.uniform(0.0, TAU),
        );
        let grey = rng.uniform(60.0, 200.0);
        let (half_width, height, colour, round) = match rng.below(3) {
            0 => (
                rng.uniform(0.15, 0.35),
                rng.uniform(2.2, 4.0),
                [grey; 3],
                false,
            ),
            1 => (
                rng.uniform(0.2, 0.4),
                rng.uniform(0.6, 1.1),
                [grey * 0.6, grey, grey * 0.7],
                false,
            ),
            _ => (
                rng.uniform(0.4, 0.9),
                rng.uniform(0.7, 1.4),
                [grey * 0.3, grey * 0.6, grey * 0.25],
                true,
            ),
        };
        Self {
            position: [d * angle.cos(), d * angle.sin()],
            half_width,
            height,
            colour,
            round,
        }
    }
}

/// One sequence's world: figures, static occluders and camera motion.
#[derive(Debug, Clone)]
pub(crate) struct Scene {
    pub figures: Vec<Figure>,
    pub occluders: Vec<Occluder>,
    pub ego: Ego,
}

impl Scene {
    /// Draws a world of `style` from `rng` for a sequence of `config.frames` frames.
    pub(super) fn sample(rng: &mut Rng, config: &SynthConfig, style: &WorldStyle) -> Self {
        let ego = Ego::sample(&mut rng.fork(1), config, &style.camera);
        let duration = config.frames as f64 / config.frame_rate;
        let people = &style.people;
        // Mean time a figure spends in the ring, to keep about `crowd` of them present at once.
        let mean_stay = 1.6 * people.max_distance / 1.25;
        let count = (people.crowd * (duration + mean_stay) / mean_stay).round() as usize;
        let mut figure_rng = rng.fork(2);
        // The classic world draws nothing from this stream, so its figures stay as they were.
        let mut extra_rng = rng.fork(3);
        let mut figures = Vec::with_capacity(count);
        for person in 0..count {
            let mut f = sample_figure(&mut figure_rng, people, duration);
            f.id = person as u64;
            if !style.classic {
                vary_figure(&mut f, &mut extra_rng, people, duration, &mut figures);
            }
            figures.push(f);
        }
        figures.sort_by(|a, b| a.t_enter.total_cmp(&b.t_enter));
        number_in_order_of_entry(&mut figures);
        let mut occluder_rng = rng.fork(4);
        let occluders = (0..people.occluders)
            .map(|_| Occluder::sample(&mut occluder_rng, people))
            .collect();
        Self {
            figures,
            occluders,
            ego,
        }
    }
}

/// Identities 1, 2, … in order of first entry; a figure that re-enters keeps its identity.
fn number_in_order_of_entry(figures: &mut [Figure]) {
    let mut ids = std::collections::HashMap::new();
    for f in figures {
        let next = ids.len() as u64 + 1;
        f.id = *ids.entry(f.id).or_insert(next);
    }
}

/// The varied worlds' additions to a figure: its body model, a carried object, a check
/// pattern, and whether it stands still; companions and a later re-entry go to `more` (a
/// companion under a new person number, a re-entry under the figure's own).
fn vary_figure(
    f: &mut Figure,
    rng: &mut Rng,
    people: &Population,
    duration: f64,
    more: &mut Vec<Figure>,
) {
    dress(f, rng, people);
    if rng.chance(people.standing) {
        stand_still(f, rng);
        return;
    }
    if rng.chance(people.group) {
        let mut companion = companion_of(f, rng);
        dress(&mut companion, rng, people);
        // Person numbers above every drawn one; renumbered by entry afterwards.
        companion.id = u64::MAX - more.len() as u64;
        more.push(companion);
    }
    if rng.chance(people.reentry) {
        let mut back = sample_figure(rng, people, duration);
        let gap = rng.uniform(1.0, 4.0);
        let stay = back.t_exit - back.t_enter;
        back.t_enter = f.t_exit + gap;
        back.t_exit = back.t_enter + stay;
        back.id = f.id;
        back.look = f.look;
        back.body = f.body;
        back.carry = f.carry;
        back.height = f.height;
        back.shoulder = f.shoulder;
        if back.t_enter < duration {
            more.push(back);
        }
    }
}

/// Body model, carried object and shirt pattern of the varied worlds.
fn dress(f: &mut Figure, rng: &mut Rng, people: &Population) {
    f.body = people.bodies[rng.below(people.bodies.len())];
    if rng.chance(0.25) {
        f.look.pattern = Pattern::Checks;
    }
    let colour = [
        rng.uniform(20.0, 200.0),
        rng.uniform(20.0, 200.0),
        rng.uniform(20.0, 200.0),
    ];
    f.carry = rng.chance(people.carry).then(|| {
        if rng.chance(0.6) {
            Carry::Bag {
                side: rng.sign(),
                colour,
            }
        } else {
            Carry::Box { colour }
        }
    });
}

/// Makes `f` stand at one point of its path through the whole sequence.
fn stand_still(f: &mut Figure, rng: &mut Rng) {
    let walk = f.t_exit - f.t_enter - f.pause_len;
    f.pause_at = rng.uniform(0.2, 0.8) * walk;
    f.pause_len = 1e6;
    f.t_enter = -f.pause_at - rng.uniform(0.0, 2.0);
    f.t_exit = f.t_enter + walk + f.pause_len;
    f.sway.0 *= 0.2;
}

/// A person walking beside `f`: the same path shifted sideways by half a metre or more.
fn companion_of(f: &Figure, rng: &mut Rng) -> Figure {
    let side = rng.sign() * rng.uniform(0.5, 0.9);
    let ahead = rng.uniform(-0.4, 0.4);
    let [ux, uy] = f.heading;
    let mut c = f.clone();
    c.origin = [
        f.origin[0] - side * uy + ahead * ux,
        f.origin[1] + side * ux + ahead * uy,
    ];
    c.height = rng.uniform(1.5, 1.92);
    c.shoulder = c.height * rng.uniform(0.115, 0.15);
    c.step_phase = rng.uniform(0.0, TAU);
    c.sway.2 = rng.uniform(0.0, TAU);
    c.look = sample_look(rng);
    c
}

/// A figure whose walk overlaps `[0, duration]`.
fn sample_figure(rng: &mut Rng, people: &Population, duration: f64) -> Figure {
    let sway_amp = rng.uniform(0.0, 0.4);
    let closest = rng.uniform(
        people.min_distance + sway_amp,
        (0.75 * people.max_distance).max(people.min_distance + sway_amp),
    );
    let half_path = (people.max_distance.powi(2) - closest.powi(2))
        .max(0.0)
        .sqrt();
    let normal_angle = rng.uniform(0.0, TAU);
    let normal = [normal_angle.cos(), normal_angle.sin()];
    let turn = rng.sign();
    let heading = [-turn * normal[1], turn * normal[0]];
    let speed = rng.uniform(0.7, 1.8);
    let (pause_at, pause_len) = if rng.chance(0.3) {
        (
            rng.uniform(0.0, 2.0 * half_path / speed),
            rng.uniform(1.0, 5.0),
        )
    } else {
        (f64::INFINITY, 0.0)
    };
    let stay = 2.0 * half_path / speed + pause_len;
    let t_enter = rng.uniform(-stay, duration);
    let origin = [
        closest * normal[0] - half_path * heading[0],
        closest * normal[1] - half_path * heading[1],
    ];
    let height = rng.uniform(1.5, 1.92);
    Figure {
        id: 0,
        t_enter,
        t_exit: t_enter + stay,
        origin,
        heading,
        speed,
        pause_at,
        pause_len,
        sway: (sway_amp, rng.uniform(0.03, 0.15), rng.uniform(0.0, TAU)),
        height,
        shoulder: height * rng.uniform(0.115, 0.15),
        step_freq: speed / 1.4 * rng.uniform(0.8, 1.0),
        step_phase: rng.uniform(0.0, TAU),
        look: sample_look(rng),
        body: Body::Walker,
        carry: None,
    }
}

/// Clothing and skin colours (linear 0–255 values).
fn sample_look(rng: &mut Rng) -> Look {
    let colour = |r: &mut Rng| {
        [
            r.uniform(20.0, 235.0),
            r.uniform(20.0, 235.0),
            r.uniform(20.0, 235.0),
        ]
    };
    let shirt = colour(rng);
    let shirt2 = colour(rng);
    let pants_palette = [
        [40.0, 45.0, 70.0],
        [30.0, 30.0, 32.0],
        [110.0, 90.0, 70.0],
        [70.0, 80.0, 110.0],
        [150.0, 150.0, 140.0],
    ];
    let pants = pants_palette[rng.below(pants_palette.len())];
    let tone = rng.uniform(0.35, 1.0);
    let skin = [235.0 * tone, 190.0 * tone, 160.0 * tone];
    let hair_palette = [
        [25.0, 20.0, 18.0],
        [80.0, 55.0, 35.0],
        [170.0, 140.0, 90.0],
        [120.0, 120.0, 120.0],
    ];
    let hair = hair_palette[rng.below(hair_palette.len())];
    let pattern = [Pattern::Plain, Pattern::Stripes, Pattern::TwoTone][rng.below(3)];
    Look {
        shirt,
        shirt2,
        pattern,
        pants,
        skin,
        hair,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::SynthSplit;
    use std::collections::{HashMap, HashSet};

    fn config() -> SynthConfig {
        SynthConfig::default()
    }

    fn classic() -> WorldStyle {
        WorldStyle::classic(&config())
    }

    #[test]
    fn figures_stay_in_the_distance_ring_while_present() {
        let c = config();
        let scene = Scene::sample(&mut Rng::new(5), &c, &classic());
        assert!(!scene.figures.is_empty());
        for f in &scene.figures {
            let mut t = f.t_enter;
            while t <= f.t_exit {
                let [x, y] = f.position(t).unwrap();
                let d = x.hypot(y);
                assert!(
                    d >= c.min_distance - 1e-9 && d <= c.max_distance + 0.5,
                    "d = {d}"
                );
                t += 0.25;
            }
            assert!(
                f.position(f.t_enter - 0.01).is_none() && f.position(f.t_exit + 0.01).is_none()
            );
        }
        let ids: Vec<u64> = scene.figures.iter().map(|f| f.id).collect();
        assert_eq!(ids, (1..=ids.len() as u64).collect::<Vec<_>>());
    }

    #[test]
    fn ego_motion_is_small_and_oscillates() {
        let scene = Scene::sample(&mut Rng::new(9), &config(), &classic());
        let poses: Vec<Pose> = (0..300).map(|i| scene.ego.pose(i as f64 / 15.0)).collect();
        let max_pitch = poses.iter().map(|p| p.pitch.abs()).fold(0.0, f64::max);
        assert!(
            max_pitch > 0.2f64.to_radians() && max_pitch < 6f64.to_radians(),
            "{max_pitch}"
        );
        assert!(poses.iter().all(|p| (p.cam_height - 0.7).abs() < 0.05));
        assert!(poses.windows(2).any(|w| w[0].yaw != w[1].yaw));
    }

    #[test]
    fn zero_motion_scale_freezes_the_camera() {
        let c = SynthConfig {
            motion_scale: 0.0,
            ..config()
        };
        let scene = Scene::sample(&mut Rng::new(2), &c, &WorldStyle::classic(&c));
        let (a, b) = (scene.ego.pose(0.0), scene.ego.pose(3.3));
        assert_eq!(
            (a.yaw, a.pitch, a.roll, a.cam_height),
            (b.yaw, b.pitch, b.roll, b.cam_height)
        );
    }

    #[test]
    fn varied_worlds_have_groups_standing_people_and_reentries() {
        let c = config();
        let (mut reentries, mut standing, mut companions, mut bodies) = (0, 0, 0, HashSet::new());
        for seed in 0..40 {
            let mut style = WorldStyle::sample(&mut Rng::new(seed), &c, SynthSplit::Train);
            style.people.group = 0.5;
            style.people.standing = 0.2;
            style.people.reentry = 0.5;
            let scene = Scene::sample(&mut Rng::new(seed), &c, &style);
            let mut spans: HashMap<u64, Vec<(f64, f64)>> = HashMap::new();
            for f in &scene.figures {
                spans.entry(f.id).or_default().push((f.t_enter, f.t_exit));
                standing += usize::from(f.pause_len > 1e5);
                bodies.insert(format!("{:?}", f.body));
            }
            for s in spans.values_mut() {
                s.sort_by(|a, b| a.0.total_cmp(&b.0));
                // One identity is never in the scene twice at once.
                assert!(s.windows(2).all(|w| w[1].0 > w[0].1), "{s:?}");
                reentries += s.len() - 1;
            }
            // Companions share a path direction and entry time with another figure.
            companions += scene
                .figures
                .windows(2)
                .filter(|w| w[0].t_enter == w[1].t_enter && w[0].heading == w[1].heading)
                .count();
            let ids: Vec<u64> = spans.keys().copied().collect();
            assert_eq!(ids.iter().max().copied(), Some(ids.len() as u64));
        }
        assert!(reentries > 5 && standing > 5 && companions > 5);
        assert_eq!(bodies.len(), 2, "{bodies:?}");
    }
}
