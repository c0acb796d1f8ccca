//! The camera's turn between two frames, and the targets' own motion, read off the FlexiTrack
//! outputs.
//!
//! A legged robot turning about its vertical axis moves every object of an equirectangular
//! panorama sideways by the same number of pixels. The Kalman prediction of each tracklet cannot
//! know of a turn that starts or changes speed, so its prior lags behind the object and the TBD
//! branch's overlap gates reject the match. Each tracked tracklet's FlexiTrack output, when
//! confident, marks where its object really is; the median of the outputs' sideways offsets
//! from their priors (the shorter way round the panorama) is the camera's turn. The median
//! ignores the people's own accelerations and the odd track instance that lost its target, as
//! long as most confident outputs follow their objects.
//!
//! What is left of each offset once the turn is taken out is how far the target itself strayed
//! from its constant-velocity prediction; in box widths, its median is the scene's
//! [`target_motion`], which the `auto` rule reads (see [`crate::branch_controller`]).

use crate::frame_outputs::FrameOutputs;
use crate::kalman::unwrap_near;
use crate::tracklet::{TrackState, Tracklet};

/// The sideways shift, in pixels, of the objects since the priors were predicted: the median
/// offset of the FlexiTrack outputs scoring above `min_score` from the priors of their
/// tracked tracklets; 0 with fewer than `min_tracks` such outputs.
pub(crate) fn estimate_rotation(
    tracklets: &[Tracklet],
    outputs: &FrameOutputs,
    min_score: f64,
    min_tracks: usize,
    width: f64,
) -> f64 {
    let offsets = confident_offsets(tracklets, outputs, min_score, width);
    turn_of(&offsets, min_tracks).unwrap_or(0.0)
}

/// The median distance, in box widths, between the confident FlexiTrack outputs (score above
/// `min_score`) of the tracked tracklets and their priors moved by the camera's turn; `None`
/// with fewer than `min_tracks` such outputs.
pub(crate) fn target_motion(
    tracklets: &[Tracklet],
    outputs: &FrameOutputs,
    min_score: f64,
    min_tracks: usize,
    width: f64,
) -> Option<f64> {
    let offsets = confident_offsets(tracklets, outputs, min_score, width);
    let turn = turn_of(&offsets, min_tracks)?;
    let mut strays: Vec<f64> = offsets
        .iter()
        .map(|&(dx, box_width)| (dx - turn).abs() / box_width)
        .collect();
    Some(median(&mut strays))
}

/// Each confident tracked output's sideways offset from its prior, with the prior's width.
fn confident_offsets(
    tracklets: &[Tracklet],
    outputs: &FrameOutputs,
    min_score: f64,
    width: f64,
) -> Vec<(f64, f64)> {
    tracklets
        .iter()
        .zip(&outputs.track_outputs)
        .filter(|(t, o)| t.state() == TrackState::Tracked && o.score > min_score)
        .map(|(t, o)| {
            let prior = t.prior_box(width);
            let x = prior.center().0;
            (unwrap_near(o.bbox.center().0, x, width) - x, prior.w)
        })
        .collect()
}

/// The median offset, given at least `min_tracks` (and one) offsets.
fn turn_of(offsets: &[(f64, f64)], min_tracks: usize) -> Option<f64> {
    if offsets.len() < min_tracks.max(1) {
        return None;
    }
    let mut dx: Vec<f64> = offsets.iter().map(|o| o.0).collect();
    Some(median(&mut dx))
}

/// The median of a non-empty list (the mean of the middle two for an even length).
fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{W, out, tracked_at};

    #[test]
    fn the_median_offset_ignores_one_lost_target_and_crosses_the_seam() {
        let tracks = tracked_at(&[100.0, 400.0, 975.0, 700.0]);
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
        let tracks = tracked_at(&[100.0, 400.0, 700.0]);
        let outputs = FrameOutputs::new(
            vec![out(130.0, 0.9), out(430.0, 0.9), out(730.0, 0.2)],
            vec![],
        );
        assert_eq!(estimate_rotation(&tracks, &outputs, 0.5, 3, W), 0.0);
        assert!((estimate_rotation(&tracks, &outputs, 0.5, 2, W) - 30.0).abs() < 1e-9);
    }

    #[test]
    fn target_motion_is_what_the_turn_leaves_in_box_widths() {
        let tracks = tracked_at(&[100.0, 400.0, 700.0]);
        // A 30 px turn; the first target strayed 20 px (half a box width) beyond it, so the
        // median target kept to its moved prior.
        let outputs = FrameOutputs::new(
            vec![out(150.0, 0.9), out(430.0, 0.9), out(730.0, 0.9)],
            vec![],
        );
        let motion = target_motion(&tracks, &outputs, 0.5, 3, W).unwrap();
        assert!(motion.abs() < 1e-9, "{motion}");
        // Two targets strayed half a box width, one each way, around the same turn.
        let outputs = FrameOutputs::new(
            vec![out(150.0, 0.9), out(430.0, 0.9), out(710.0, 0.9)],
            vec![],
        );
        let motion = target_motion(&tracks, &outputs, 0.5, 3, W).unwrap();
        assert!((motion - 0.5).abs() < 1e-9, "{motion}");
        assert_eq!(target_motion(&tracks, &outputs, 0.5, 4, W), None);
    }
}
