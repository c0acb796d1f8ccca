//! Smooth value noise on a lattice, for the procedural textures of the synthetic panoramas.

use crate::rng::mix64;

/// Hash of a lattice point to `[0, 1)`.
fn lattice(ix: i64, iy: i64, seed: u64) -> f64 {
    let h = mix64(seed ^ mix64((ix as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (iy as u64)));
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Value noise at `(x, y)`: lattice values blended with a smoothstep, continuous, in `[0, 1)`.
pub(crate) fn value_noise(x: f64, y: f64, seed: u64) -> f64 {
    let (fx, fy) = (x.floor(), y.floor());
    let (ix, iy) = (fx as i64, fy as i64);
    let (tx, ty) = (smooth(x - fx), smooth(y - fy));
    let top = lerp(lattice(ix, iy, seed), lattice(ix + 1, iy, seed), tx);
    let bottom = lerp(lattice(ix, iy + 1, seed), lattice(ix + 1, iy + 1, seed), tx);
    lerp(top, bottom, ty)
}

/// Two octaves of value noise, in `[0, 1)`.
pub(crate) fn fractal_noise(x: f64, y: f64, seed: u64) -> f64 {
    (2.0 * value_noise(x, y, seed) + value_noise(2.03 * x, 2.03 * y, seed ^ 0x5555)) / 3.0
}

fn smooth(t: f64) -> f64 {
    t * t * (3.0 - 2.0 * t)
}

fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_bounded_continuous_and_seeded() {
        for i in 0..500 {
            let (x, y) = (i as f64 * 0.173 - 40.0, i as f64 * 0.071 - 9.0);
            let v = value_noise(x, y, 1);
            assert!((0.0..1.0).contains(&v));
            assert!(
                (value_noise(x + 1e-6, y, 1) - v).abs() < 1e-4,
                "continuity at {x},{y}"
            );
            assert!((0.0..1.0).contains(&fractal_noise(x, y, 2)));
        }
        assert_eq!(value_noise(3.0, 4.0, 9), lattice(3, 4, 9));
        assert_ne!(value_noise(0.5, 0.5, 1), value_noise(0.5, 0.5, 2));
    }
}
