//! Constant-velocity Kalman filter of a box in *unwrapped* panoramic x.
//!
//! State: centre x, centre y, width, height and their velocities (the `xywh` variant of the
//! ByteTrack filter used by BoT-SORT). `xywh` rather than ByteTrack's `xyah` because on an
//! equirectangular panorama a box's width stretches with latitude independently of its height,
//! and `xyah` gives the aspect ratio a fixed tiny noise that makes the width lag.
//!
//! Noise follows ByteTrack's scaling with the box size: position std `σ_p · s`, velocity std
//! `σ_v · s` with `s` the box width for x and w, the height for y and h (`σ_p = 1/20`,
//! `σ_v = 1/160`); at initialisation the position std is doubled and the velocity std ×10.
//!
//! Because the transition only couples each coordinate with its own velocity, the measurement
//! picks the positions and every noise matrix is diagonal, the 8-d covariance stays
//! block-diagonal: the filter is exactly four independent 2-state filters, which is how it is
//! stored.
//!
//! The centre x is never wrapped: a measurement is moved by the multiple of `W` that brings it
//! closest to the prediction, so a track crossing the 0/360° seam moves on smoothly. Boxes are
//! wrapped back into `[0, W)` only on output.

use omnitrack_data::BBox;
use serde::{Deserialize, Serialize};

use crate::error::{Result, check_positive};

/// Smallest box side the filter reports, so that a shrinking prediction stays a box.
const MIN_SIZE: f64 = 1e-3;

/// Noise scales of the filter, relative to the box size.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KalmanConfig {
    /// Position std per unit of box size (ByteTrack: 1/20).
    pub std_position: f64,
    /// Velocity std per unit of box size (ByteTrack: 1/160).
    pub std_velocity: f64,
}

impl Default for KalmanConfig {
    fn default() -> Self {
        Self {
            std_position: 1.0 / 20.0,
            std_velocity: 1.0 / 160.0,
        }
    }
}

impl KalmanConfig {
    /// Checks that both scales are positive.
    pub fn validate(&self) -> Result<()> {
        check_positive("kalman.std_position", self.std_position)?;
        check_positive("kalman.std_velocity", self.std_velocity)
    }
}

/// One coordinate and its velocity with their 2×2 covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Axis {
    pos: f64,
    vel: f64,
    p_pp: f64,
    p_pv: f64,
    p_vv: f64,
}

impl Axis {
    fn new(pos: f64, var_pos: f64, var_vel: f64) -> Self {
        Self {
            pos,
            vel: 0.0,
            p_pp: var_pos,
            p_pv: 0.0,
            p_vv: var_vel,
        }
    }

    /// x ← F x, P ← F P Fᵀ + Q with F = [[1, 1], [0, 1]], Q = diag(q_pos, q_vel).
    fn predict(&mut self, q_pos: f64, q_vel: f64) {
        self.pos += self.vel;
        self.p_pp += 2.0 * self.p_pv + self.p_vv + q_pos;
        self.p_pv += self.p_vv;
        self.p_vv += q_vel;
    }

    /// Standard update with measurement `z` of the position, noise variance `r`.
    fn update(&mut self, z: f64, r: f64) {
        let s = self.p_pp + r;
        let (k_pos, k_vel) = (self.p_pp / s, self.p_pv / s);
        let innovation = z - self.pos;
        self.pos += k_pos * innovation;
        self.vel += k_vel * innovation;
        self.p_vv -= k_vel * self.p_pv;
        self.p_pp *= 1.0 - k_pos;
        self.p_pv *= 1.0 - k_pos;
    }
}

/// The Kalman filter of one tracklet's box.
#[derive(Debug, Clone, PartialEq)]
pub struct KalmanBox {
    /// Centre x (unwrapped), centre y, width, height.
    axes: [Axis; 4],
}

impl KalmanBox {
    /// A filter initialised at `bbox` with zero velocity.
    pub fn new(bbox: &BBox, config: &KalmanConfig) -> Self {
        let (cx, cy) = bbox.center();
        let s = scales(bbox.w, bbox.h);
        let init = |i: usize, pos: f64| {
            let sp = 2.0 * config.std_position * s[i];
            let sv = 10.0 * config.std_velocity * s[i];
            Axis::new(pos, sp * sp, sv * sv)
        };
        Self {
            axes: [init(0, cx), init(1, cy), init(2, bbox.w), init(3, bbox.h)],
        }
    }

    /// Advances the state by one frame.
    pub(crate) fn predict(&mut self, config: &KalmanConfig) {
        let s = self.scales();
        for (axis, s) in self.axes.iter_mut().zip(s) {
            let (sp, sv) = (config.std_position * s, config.std_velocity * s);
            axis.predict(sp * sp, sv * sv);
        }
    }

    /// Corrects the state with an observed box on a panorama of width `width`; the box's
    /// centre is first unwrapped to the copy nearest the current estimate.
    pub fn update(&mut self, bbox: &BBox, width: f64, config: &KalmanConfig) {
        let (cx, cy) = bbox.center();
        let z = [unwrap_near(cx, self.axes[0].pos, width), cy, bbox.w, bbox.h];
        let s = self.scales();
        for ((axis, z), s) in self.axes.iter_mut().zip(z).zip(s) {
            let sr = config.std_position * s;
            axis.update(z, sr * sr);
        }
    }

    /// The estimated box with its centre in unwrapped x.
    pub(crate) fn unwrapped_box(&self) -> BBox {
        let [cx, cy, w, h] = self.axes.map(|a| a.pos);
        let (w, h) = (w.max(MIN_SIZE), h.max(MIN_SIZE));
        BBox::centred(cx, cy, w, h)
    }

    /// The estimated box with its left edge wrapped into `[0, width)`.
    pub fn bbox(&self, width: f64) -> BBox {
        self.unwrapped_box().wrapped(width)
    }

    /// Estimated centre x, unwrapped.
    pub(crate) fn center_x(&self) -> f64 {
        self.axes[0].pos
    }

    /// Estimated velocity of the centre `(vx, vy)` in pixels per frame.
    pub fn velocity(&self) -> (f64, f64) {
        (self.axes[0].vel, self.axes[1].vel)
    }

    fn scales(&self) -> [f64; 4] {
        scales(self.axes[2].pos, self.axes[3].pos)
    }
}

fn scales(w: f64, h: f64) -> [f64; 4] {
    let (w, h) = (w.max(MIN_SIZE), h.max(MIN_SIZE));
    [w, h, w, h]
}

/// `x` moved by the multiple of `width` that brings it closest to `reference`.
pub(crate) fn unwrap_near(x: f64, reference: f64, width: f64) -> f64 {
    x + width * ((reference - x) / width).round()
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: f64 = 1000.0;

    #[test]
    fn unwrap_picks_the_nearest_copy() {
        assert!((unwrap_near(5.0, 995.0, W) - 1005.0).abs() < 1e-9);
        assert!((unwrap_near(995.0, 1003.0, W) - 995.0).abs() < 1e-9);
        assert!((unwrap_near(990.0, -8.0, W) + 10.0).abs() < 1e-9);
        assert!((unwrap_near(10.0, 2012.0, W) - 2010.0).abs() < 1e-9);
    }

    #[test]
    fn learns_a_constant_velocity() {
        let cfg = KalmanConfig::default();
        let mut kf = KalmanBox::new(&BBox::new(100.0, 50.0, 20.0, 40.0), &cfg);
        for k in 1..40 {
            kf.predict(&cfg);
            kf.update(
                &BBox::new(100.0 + 5.0 * k as f64, 50.0, 20.0, 40.0),
                W,
                &cfg,
            );
        }
        let (vx, vy) = kf.velocity();
        assert!((vx - 5.0).abs() < 0.05, "vx = {vx}");
        assert!(vy.abs() < 0.05);
        kf.predict(&cfg);
        assert!((kf.unwrapped_box().x - (100.0 + 5.0 * 40.0)).abs() < 0.5);
    }

    #[test]
    fn crosses_the_seam_without_a_jump() {
        let cfg = KalmanConfig::default();
        let mut kf = KalmanBox::new(&BBox::new(950.0, 0.0, 20.0, 40.0), &cfg);
        let mut last_cx = kf.center_x();
        for k in 1..30 {
            kf.predict(&cfg);
            let observed = BBox::new(950.0 + 8.0 * k as f64, 0.0, 20.0, 40.0).wrapped(W);
            kf.update(&observed, W, &cfg);
            let step = kf.center_x() - last_cx;
            assert!(step > 0.0 && step < 20.0, "step {step} at frame {k}");
            last_cx = kf.center_x();
            let out = kf.bbox(W);
            assert!((0.0..W).contains(&out.x));
        }
        assert!(
            kf.center_x() > W,
            "centre stays unwrapped: {}",
            kf.center_x()
        );
    }

    #[test]
    fn covariance_shrinks_with_observations() {
        let cfg = KalmanConfig::default();
        let b = BBox::new(0.0, 0.0, 20.0, 20.0);
        let mut kf = KalmanBox::new(&b, &cfg);
        let before = kf.axes[0].p_pp;
        for _ in 0..5 {
            kf.predict(&cfg);
            kf.update(&b, W, &cfg);
        }
        assert!(kf.axes[0].p_pp < before);
        assert!(kf.axes.iter().all(|a| a.p_pp > 0.0 && a.p_vv > 0.0));
    }
}
