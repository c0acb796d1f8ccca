//! Filter taps: for every output sample, the input samples it sums and their weights. The
//! resampler's triangle filter ([`resampling`]) and the blurs' kernels ([`convolution`]) are
//! both taps, so one [`Taps::apply`] runs them all.

/// Filter taps of every output row or column, stored flat: output `o` uses
/// `taps[start[o]..start[o + 1]]`, pairs of source index and weight summing to 1.
#[derive(Debug, Clone)]
pub(super) struct Taps {
    start: Vec<usize>,
    taps: Vec<(u32, f32)>,
}

impl Taps {
    /// The taps of output `o`.
    pub(super) fn of(&self, o: usize) -> &[(u32, f32)] {
        &self.taps[self.start[o]..self.start[o + 1]]
    }

    /// The source of each output when every output copies exactly one source sample.
    pub(super) fn single_sources(&self) -> Option<impl Iterator<Item = usize> + '_> {
        let single =
            self.start.windows(2).all(|w| w[1] == w[0] + 1) && self.taps.iter().all(|t| t.1 == 1.0);
        single.then(|| self.taps.iter().map(|t| t.0 as usize))
    }

    /// `dst[o] = Σ weight · sample(index)` over the taps of each output `o`.
    pub(super) fn apply(&self, dst: &mut [[f32; 3]], sample: impl Fn(usize) -> [f32; 3]) {
        for (o, d) in dst.iter_mut().enumerate() {
            let mut acc = [0f32; 3];
            for &(c, wt) in self.of(o) {
                let s = sample(c as usize);
                acc = [acc[0] + wt * s[0], acc[1] + wt * s[1], acc[2] + wt * s[2]];
            }
            *d = acc;
        }
    }

    /// Output row `o` of the vertical filter: `line = Σ weight · rows[index]`, `rows` holding
    /// rows `line.len()` pixels wide.
    pub(super) fn filter_row(&self, o: usize, rows: &[[f32; 3]], line: &mut [[f32; 3]]) {
        let width = line.len();
        line.fill([0.0; 3]);
        for &(r, wt) in self.of(o) {
            let at = r as usize * width;
            for (d, s) in line.iter_mut().zip(&rows[at..at + width]) {
                *d = [d[0] + wt * s[0], d[1] + wt * s[1], d[2] + wt * s[2]];
            }
        }
    }
}

/// Triangle-filter taps from a window `span` source samples long, starting at source position
/// `origin`, to `out_len` outputs; the filter widens with the down-scaling factor so shrinking
/// averages rather than aliases. `index` maps a (possibly out-of-range) source position to a
/// pixel.
pub(super) fn resampling(
    span: f64,
    origin: f64,
    out_len: usize,
    index: impl Fn(i64) -> u32,
) -> Taps {
    let scale = span / out_len as f64;
    let radius = scale.max(1.0);
    let mut start = Vec::with_capacity(out_len + 1);
    let mut taps = Vec::new();
    for o in 0..out_len {
        start.push(taps.len());
        let centre = (o as f64 + 0.5) * scale + origin;
        let first = (centre - radius - 0.5).floor() as i64;
        let last = (centre + radius - 0.5).ceil() as i64;
        let weights: Vec<(i64, f64)> = (first..=last)
            .map(|j| (j, 1.0 - ((j as f64 + 0.5 - centre) / radius).abs()))
            .filter(|&(_, wt)| wt > 1e-9)
            .collect();
        let sum: f64 = weights.iter().map(|w| w.1).sum();
        taps.extend(
            weights
                .into_iter()
                .map(|(j, wt)| (index(j), (wt / sum) as f32)),
        );
    }
    start.push(taps.len());
    Taps { start, taps }
}

/// Taps of the centred `kernel` (odd length, weights summing to 1) over `len` samples.
/// `position` maps a neighbour `o + k` that may lie outside `[0, len)` to a position inside
/// it, possibly fractional; the two samples around a fractional position share its weight.
pub(super) fn convolution(kernel: &[f32], len: usize, position: impl Fn(i64) -> f64) -> Taps {
    let radius = (kernel.len() / 2) as i64;
    let last = len.saturating_sub(1) as f64;
    let mut start = Vec::with_capacity(len + 1);
    let mut taps = Vec::new();
    for o in 0..len as i64 {
        start.push(taps.len());
        for (k, &wt) in (-radius..=radius).zip(kernel) {
            let p = position(o + k).clamp(0.0, last);
            let (below, frac) = (p.floor(), (p - p.floor()) as f32);
            taps.push((below as u32, wt * (1.0 - frac)));
            if frac > 0.0 {
                taps.push(((below + 1.0).min(last) as u32, wt * frac));
            }
        }
    }
    start.push(taps.len());
    Taps { start, taps }
}

/// The Gaussian of standard deviation `sigma` (samples) on `[-⌈3σ⌉, ⌈3σ⌉]`, normalised; the
/// identity for `sigma` ≤ 0.
pub(super) fn gaussian_kernel(sigma: f32) -> Vec<f32> {
    if sigma <= 0.0 {
        return vec![1.0];
    }
    let radius = (3.0 * sigma).ceil().max(0.0) as i32;
    normalised((-radius..=radius).map(|k| (-0.5 * (k as f32 / sigma).powi(2)).exp()))
}

/// A box `length` samples long (any real length ≥ 1), centred: each sample weighs the part of
/// it the box covers, so an even length does not shift the image by half a pixel.
pub(super) fn box_kernel(length: f32) -> Vec<f32> {
    let half = 0.5 * length.max(1.0);
    let radius = (half - 0.5).ceil() as i32;
    normalised((-radius..=radius).map(|k| {
        let k = k as f32;
        ((k + 0.5).min(half) - (k - 0.5).max(-half)).max(0.0)
    }))
}

/// The full discrete convolution of two centred kernels: a centred kernel of their combined
/// length.
pub(super) fn convolve(a: &[f32], b: &[f32]) -> Vec<f32> {
    let mut out = vec![0f32; a.len() + b.len() - 1];
    for (i, &x) in a.iter().enumerate() {
        for (j, &y) in b.iter().enumerate() {
            out[i + j] += x * y;
        }
    }
    out
}

fn normalised(weights: impl Iterator<Item = f32>) -> Vec<f32> {
    let weights: Vec<f32> = weights.collect();
    let sum: f32 = weights.iter().sum();
    weights.into_iter().map(|w| w / sum).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernels_are_centred_and_normalised() {
        for kernel in [
            gaussian_kernel(0.7),
            gaussian_kernel(2.0),
            box_kernel(1.0),
            box_kernel(4.0),
            box_kernel(5.5),
            convolve(&gaussian_kernel(1.0), &box_kernel(3.0)),
        ] {
            assert_eq!(kernel.len() % 2, 1, "{kernel:?}");
            assert!(
                (kernel.iter().sum::<f32>() - 1.0).abs() < 1e-5,
                "{kernel:?}"
            );
            let n = kernel.len();
            for k in 0..n / 2 {
                assert!((kernel[k] - kernel[n - 1 - k]).abs() < 1e-6, "{kernel:?}");
            }
        }
        assert_eq!(box_kernel(1.0), vec![1.0]);
        assert_eq!(box_kernel(2.0), vec![0.25, 0.5, 0.25]);
        assert_eq!(box_kernel(3.0).len(), 3);
    }

    #[test]
    fn convolution_shares_fractional_positions() {
        // Neighbours left of 0 land half-way between samples 2 and 3.
        let taps = convolution(&[0.25, 0.5, 0.25], 4, |j| {
            if j < 0 { j as f64 + 3.5 } else { j as f64 }
        });
        let mut of0 = taps.of(0).to_vec();
        of0.sort_by_key(|t| t.0);
        assert_eq!(of0, vec![(0, 0.5), (1, 0.25), (2, 0.125), (3, 0.125)]);
        let total: f32 = (0..4).flat_map(|o| taps.of(o)).map(|t| t.1).sum();
        assert!((total - 4.0).abs() < 1e-6);
    }
}
