//! The world of one synthetic sequence: walking figures on the ground plane around the camera
//! and the camera's own motion (yaw, gait pitch/roll, vertical bobbing).
//!
//! Everything is an analytic function of time, so any frame can be rendered on its own, in any
//! order, with the same result.

use std::f64::consts::{PI, TAU};

use super::SynthConfig;
use crate::rng::Rng;

/// How a figure's shirt is patterned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Pattern {
    Plain,
    Stripes,
    TwoTone,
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
    slow_freq: f64,
    burst_freq: f64,
    phase: f64,
}

impl Ego {
    fn sample(rng: &mut Rng, config: &SynthConfig) -> Self {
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
            cam_height: config.camera_height,
            gait_freq: rng.uniform(1.6, 2.6),
            pitch_amp: pitch_amp * m,
            roll_amp: roll_amp * m,
            bob_amp: bob_amp * m,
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
            pitch,
            roll,
            cam_height: self.cam_height + bob,
        }
    }
}

/// One sequence's world: figures and camera motion.
#[derive(Debug, Clone)]
pub(crate) struct Scene {
    pub figures: Vec<Figure>,
    pub ego: Ego,
}

impl Scene {
    /// Draws a world from `rng` for a sequence of `config.frames` frames.
    pub(super) fn sample(rng: &mut Rng, config: &SynthConfig) -> Self {
        let ego = Ego::sample(&mut rng.fork(1), config);
        let duration = config.frames as f64 / config.frame_rate;
        // Mean time a figure spends in the ring, to keep about `crowd` of them present at once.
        let mean_stay = 1.6 * config.max_distance / 1.25;
        let count = (config.crowd * (duration + mean_stay) / mean_stay).round() as usize;
        let mut figure_rng = rng.fork(2);
        let mut figures: Vec<Figure> = (0..count)
            .map(|_| sample_figure(&mut figure_rng, config, duration))
            .collect();
        figures.sort_by(|a, b| a.t_enter.total_cmp(&b.t_enter));
        for (i, f) in figures.iter_mut().enumerate() {
            f.id = i as u64 + 1;
        }
        Self { figures, ego }
    }
}

/// A figure whose walk overlaps `[0, duration]`.
fn sample_figure(rng: &mut Rng, config: &SynthConfig, duration: f64) -> Figure {
    let sway_amp = rng.uniform(0.0, 0.4);
    let closest = rng.uniform(
        config.min_distance + sway_amp,
        (0.75 * config.max_distance).max(config.min_distance + sway_amp),
    );
    let half_path = (config.max_distance.powi(2) - closest.powi(2))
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

    fn config() -> SynthConfig {
        SynthConfig::default()
    }

    #[test]
    fn figures_stay_in_the_distance_ring_while_present() {
        let c = config();
        let scene = Scene::sample(&mut Rng::new(5), &c);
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
        let scene = Scene::sample(&mut Rng::new(9), &config());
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
        let scene = Scene::sample(&mut Rng::new(2), &c);
        let (a, b) = (scene.ego.pose(0.0), scene.ego.pose(3.3));
        assert_eq!(
            (a.yaw, a.pitch, a.roll, a.cam_height),
            (b.yaw, b.pitch, b.roll, b.cam_height)
        );
    }
}
