//! The camera's turn between two frames, read off the FlexiTrack outputs.
//!
//! A legged robot turning about its vertical axis moves every object of an equirectangular
//! panorama sideways by the same number of pixels. The Kalman prediction of each tracklet cannot
//! know of a turn that starts or changes speed, so its prior lags behind the object and the TBD
//! branch's overlap gates reject the match. Each tracked tracklet's FlexiTrack output, when
//! confident, marks where its object really is; the median of the outputs' sideways offsets
//! from their priors (the shorter way round the panorama) is the camera's turn. The median
//! ignores the people's own accelerations and the odd track instance that lost its target, as
//! long as most confident outputs follow their objects.

use crate::decoder::FrameOutputs;
use crate::kalman::unwrap_near;
use crate::tracklet::{TrackState, Tracklet};

/// The sideways shift, in pixels, of the objects since the priors were predicted: the median
/// offset of the FlexiTrack outputs scoring above `min_score` from the priors of their
/// tracked tracklets; 0 with fewer than `min_tracks` such outputs.
pub fn estimate_rotation(
    tracklets: &[Tracklet],
    outputs: &FrameOutputs,
    min_score: f64,
    min_tracks: usize,
    width: f64,
) -> f64 {
    let mut offsets: Vec<f64> = tracklets
        .iter()
        .zip(&outputs.track_outputs)
        .filter(|(t, o)| t.state() == TrackState::Tracked && o.score > min_score)
        .map(|(t, o)| {
            let prior = t.prior_box(width).center().0;
            unwrap_near(o.bbox.center().0, prior, width) - prior
        })
        .collect();
    if offsets.len() < min_tracks.max(1) {
        return 0.0;
    }
    offsets.sort_by(f64::total_cmp);
    let n = offsets.len();
    if n % 2 == 1 {
        offsets[n / 2]
    } else {
        0.5 * (offsets[n / 2 - 1] + offsets[n / 2])
    }
}

#[cfg(test)]
mod tests {
    use omnitrack_data::BBox;

    use super::*;
    use crate::decoder::DecoderOutput;
    use crate::kalman::KalmanConfig;
    use crate::tracklet::LifecycleConfig;

    const W: f64 = 1000.0;

    fn out(x: f64, score: f64) -> DecoderOutput {
        DecoderOutput::new(BBox::new(x, 100.0, 40.0, 100.0), score, vec![])
    }

    fn tracked(x: f64) -> Tracklet {
        let life = LifecycleConfig::default();
        Tracklet::birth(1, &out(x, 0.9), 0, true, &KalmanConfig::default(), &life)
    }

    #[test]
    fn the_median_offset_ignores_one_lost_target_and_crosses_the_seam() {
        let tracks = [
            tracked(100.0),
            tracked(400.0),
            tracked(975.0),
            tracked(700.0),
        ];
        // Three objects 12 px to the right (one across the seam), one output far off.
        let outputs = FrameOutputs::new(
            vec![
                out(112.0, 0.9),
                out(412.0, 0.8),
                out(-13.0, 0.7),
                out(300.0, 0.9),
            ],
            vec![],
        );
        let shift = estimate_rotation(&tracks, &outputs, 0.5, 3, W);
        assert!((shift - 12.0).abs() < 1e-9, "{shift}");
    }

    #[test]
    fn too_few_confident_outputs_give_no_turn() {
        let tracks = [tracked(100.0), tracked(400.0), tracked(700.0)];
        let outputs = FrameOutputs::new(
            vec![out(130.0, 0.9), out(430.0, 0.9), out(730.0, 0.2)],
            vec![],
        );
        assert_eq!(estimate_rotation(&tracks, &outputs, 0.5, 3, W), 0.0);
        assert!((estimate_rotation(&tracks, &outputs, 0.5, 2, W) - 30.0).abs() < 1e-9);
    }
}
