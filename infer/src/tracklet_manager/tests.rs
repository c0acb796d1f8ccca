//! Scenario tests of the [`TrackletManager`]: births, deaths, the branches and the modes over
//! scripted frames.

use std::collections::HashMap;

use super::*;
use crate::ensemble::Preference;
use crate::frame_outputs::Detection;
use crate::test_support::{W, out as obj};
use omnitrack_data::rng::Rng;

fn emb(x: f64, score: f64, e: [f32; 2]) -> Detection {
    Detection {
        embedding: e.to_vec(),
        ..obj(x, score)
    }
}

fn manager(mode: Mode) -> TrackletManager {
    TrackletManager::new(ManagerConfig::default(), mode, W).unwrap()
}

fn step(
    m: &mut TrackletManager,
    tracks: Vec<Detection>,
    candidates: Vec<Detection>,
) -> FrameResult {
    m.step(FrameOutputs::new(tracks, candidates)).unwrap()
}

fn ids(r: &FrameResult) -> Vec<u64> {
    r.tracks.iter().map(|t| t.id).collect()
}

#[test]
fn birth_update_and_death() {
    let config = ManagerConfig {
        lifecycle: LifecycleConfig {
            max_lost_frames: 3,
            ..LifecycleConfig::default()
        },
        ..ManagerConfig::default()
    };
    let mut m = TrackletManager::new(config, Mode::E2e, W).unwrap();
    // First frame: births are visible at once.
    assert_eq!(ids(&step(&mut m, vec![], vec![obj(100.0, 0.9)])), vec![1]);
    // Later births are tentative until their second observation.
    let r = step(&mut m, vec![obj(102.0, 0.9)], vec![obj(600.0, 0.8)]);
    assert_eq!(
        (ids(&r), m.tracklets()[1].state()),
        (vec![1], TrackState::Tentative)
    );
    let r = step(&mut m, vec![obj(104.0, 0.9), obj(601.0, 0.8)], vec![]);
    assert_eq!(ids(&r), vec![1, 2]);
    assert!((r.tracks[0].bbox.x - 104.0).abs() < 1e-9 && (r.tracks[0].score - 0.9).abs() < 1e-12);
    // Track 2 fades: lost for three frames, removed at the fourth miss.
    for n in 1..=3 {
        let r = step(&mut m, vec![obj(106.0, 0.9), obj(602.0, 0.2)], vec![]);
        assert_eq!(
            (
                ids(&r),
                m.tracklets()[1].state(),
                m.tracklets()[1].frames_lost()
            ),
            (vec![1], TrackState::Lost, n)
        );
    }
    let r = step(&mut m, vec![obj(108.0, 0.9), obj(602.0, 0.2)], vec![]);
    assert_eq!(
        (ids(&r), r.removed.clone(), m.tracklets().len()),
        (vec![1], vec![2], 1)
    );
    assert!(matches!(
        m.step(FrameOutputs::new(vec![], vec![])),
        Err(InferError::TrackOutputCount {
            expected: 1,
            got: 0,
            ..
        })
    ));
}

#[test]
fn reentry_within_the_lost_buffer_keeps_the_identity() {
    let config = ManagerConfig {
        embedding_dim: 2,
        ..ManagerConfig::default()
    };
    let mut m = TrackletManager::new(config, Mode::E2e, W).unwrap();
    let me = [1.0, 0.0];
    step(&mut m, vec![], vec![emb(100.0, 0.9, me)]);
    for k in 1..4 {
        step(&mut m, vec![emb(100.0 + 3.0 * k as f64, 0.9, me)], vec![]);
    }
    // Occluded for five frames: its own output is weak, nothing else fires.
    for _ in 0..5 {
        let r = step(&mut m, vec![emb(110.0, 0.1, me)], vec![]);
        assert!(r.tracks.is_empty());
    }
    assert_eq!(m.tracklets()[0].state(), TrackState::Lost);
    // It re-enters as a new-object candidate near its prediction, with its appearance.
    let r = step(
        &mut m,
        vec![emb(125.0, 0.1, me)],
        vec![emb(128.0, 0.9, [0.9, 0.1])],
    );
    assert_eq!((ids(&r), m.tracklets().len()), (vec![1], 1));
    // A different-looking object at the same place later on is someone else.
    for _ in 0..5 {
        step(&mut m, vec![emb(130.0, 0.1, me)], vec![]);
    }
    step(
        &mut m,
        vec![emb(130.0, 0.1, me)],
        vec![emb(140.0, 0.9, [0.0, 1.0])],
    );
    assert_eq!(
        m.tracklets().iter().map(Tracklet::id).collect::<Vec<_>>(),
        vec![1, 2]
    );
}

#[test]
fn reentry_by_its_own_flexitrack_output() {
    let mut m = manager(Mode::E2e);
    step(&mut m, vec![], vec![obj(100.0, 0.9)]);
    step(&mut m, vec![obj(100.0, 0.1)], vec![]);
    step(&mut m, vec![obj(100.0, 0.1)], vec![]);
    let r = step(&mut m, vec![obj(101.0, 0.8)], vec![]);
    assert_eq!(
        (ids(&r), m.tracklets()[0].state()),
        (vec![1], TrackState::Tracked)
    );
}

#[test]
fn a_track_crossing_the_seam_keeps_its_id_in_every_mode() {
    for mode in [Mode::E2e, Mode::Tbd, Mode::Ensemble, Mode::Auto] {
        let mut m = manager(mode);
        for k in 0..20 {
            let x = (900.0 + 15.0 * k as f64).rem_euclid(W);
            let tracks = vec![obj(x, 0.9); m.tracklets().len()];
            let r = step(&mut m, tracks, vec![obj(x + 1.0, 0.85)]);
            assert_eq!(ids(&r), vec![1], "{mode} frame {k}");
            let b = r.tracks[0].bbox;
            assert!((0.0..W).contains(&b.x), "{mode}: box {b:?}");
            assert!(
                crate::kalman::unwrap_near(b.x, x, W) - x < 2.0,
                "{mode}: box {b:?} vs {x}"
            );
        }
        let cx = m.tracklets()[0].kalman().center_x();
        assert!(cx > W, "{mode}: the filter's x stays unwrapped ({cx})");
    }
}

#[test]
fn duplicate_candidates_of_live_tracks_are_suppressed() {
    let mut m = manager(Mode::E2e);
    step(&mut m, vec![], vec![obj(100.0, 0.9), obj(103.0, 0.8)]);
    assert_eq!(m.tracklets().len(), 1);
    step(
        &mut m,
        vec![obj(101.0, 0.9)],
        vec![obj(102.0, 0.95), obj(500.0, 0.9)],
    );
    assert_eq!(
        m.tracklets().iter().map(Tracklet::id).collect::<Vec<_>>(),
        vec![1, 2]
    );
    assert!((m.tracklets()[1].prior_box(W).x - 500.0).abs() < 1.0);
}

/// One scripted frame: the FlexiTrack output of each listed tracklet id (unlisted ones see
/// nothing: a weak output at their anchor), and the candidates.
type Script = (Vec<(u64, f64, f64)>, Vec<Detection>);

/// Drives managers in the three fixed modes through the same frames.
fn run_modes(frames: &[Script]) -> Vec<Vec<Vec<u64>>> {
    [Mode::E2e, Mode::Tbd, Mode::Ensemble]
        .into_iter()
        .map(|mode| {
            let mut m = manager(mode);
            frames
                .iter()
                .map(|(listed, cands)| {
                    let tracks = m
                        .live_tracklets()
                        .iter()
                        .map(|t| match listed.iter().find(|l| l.0 == t.id) {
                            Some(&(_, x, score)) => obj(x, score),
                            None => obj(t.anchor.x, 0.05),
                        })
                        .collect();
                    ids(&step(&mut m, tracks, cands.clone()))
                })
                .collect()
        })
        .collect()
}

/// A target at x = 100 moving 2 px per frame, tracked as id 1 for four frames.
fn steady_start() -> Vec<Script> {
    let mut frames: Vec<Script> = (0..4)
        .map(|k| (vec![(1, 100.0 + 2.0 * k as f64, 0.9)], vec![]))
        .collect();
    frames[0].1 = vec![obj(100.0, 0.9)];
    frames
}

#[test]
fn the_ensemble_recovers_a_track_e2e_dropped() {
    let mut frames = steady_start();
    // Its track instance falters while a learnable instance sees it clearly.
    frames.push((vec![(1, 108.0, 0.3)], vec![obj(108.0, 0.9)]));
    let [e2e, tbd, ens] = <[_; 3]>::try_from(run_modes(&frames)).unwrap();
    assert!(
        e2e[..4]
            .iter()
            .chain(&tbd[..4])
            .chain(&ens[..4])
            .all(|f| f == &vec![1])
    );
    assert_eq!(
        e2e[4],
        Vec::<u64>::new(),
        "E2E drops it and starts a tentative new id"
    );
    assert_eq!((tbd[4].clone(), ens[4].clone()), (vec![1], vec![1]));
}

#[test]
fn the_ensemble_recovers_a_track_tbd_dropped() {
    let mut frames = steady_start();
    // A jump the motion model cannot follow, but the track instance does (and a learnable
    // instance sees the object there, which the ensemble asks of an E2E-only update).
    frames.push((vec![(1, 300.0, 0.9)], vec![obj(300.0, 0.8)]));
    frames.push((vec![(1, 302.0, 0.9)], vec![obj(302.0, 0.8)]));
    let [e2e, tbd, ens] = <[_; 3]>::try_from(run_modes(&frames)).unwrap();
    assert_eq!((e2e[4].clone(), e2e[5].clone()), (vec![1], vec![1]));
    assert_eq!(
        (tbd[4].clone(), tbd[5].clone()),
        (vec![], vec![2]),
        "TBD loses it and starts id 2"
    );
    assert_eq!((ens[4].clone(), ens[5].clone()), (vec![1], vec![1]));
}

#[test]
fn tbd_two_stage_rescues_a_low_score_detection() {
    let run = |tbd: TbdConfig| {
        let mut m = TrackletManager::new(
            ManagerConfig {
                tbd,
                ..ManagerConfig::default()
            },
            Mode::Tbd,
            W,
        )
        .unwrap();
        let mut out = vec![ids(&step(
            &mut m,
            vec![],
            vec![obj(100.0, 0.9), obj(400.0, 0.8)],
        ))];
        for k in 1..4 {
            let d = 3.0 * k as f64;
            out.push(ids(&step(
                &mut m,
                vec![obj(100.0 + d, 0.9), obj(400.0 - d, 0.8)],
                vec![],
            )));
        }
        // A is occluded (score 0.35), clutter at 700 (0.3), a new object at 800 (0.9).
        let frame = (
            vec![obj(112.0, 0.35), obj(388.0, 0.8)],
            vec![obj(700.0, 0.3), obj(800.0, 0.9)],
        );
        out.push(ids(&step(&mut m, frame.0, frame.1)));
        let tracks = m
            .tracklets()
            .iter()
            .map(|t| obj(t.prior_box(W).x, 0.9))
            .collect();
        out.push(ids(&step(&mut m, tracks, vec![])));
        out
    };
    let byte = run(TbdConfig::default());
    assert!(byte[..4].iter().all(|f| f == &vec![1, 2]));
    // Stage 2 keeps A; the clutter starts nothing; the new object is confirmed next frame.
    assert_eq!(byte[4], vec![1, 2]);
    assert_eq!(byte[5], vec![1, 2, 3]);
    // Without the second stage A is lost at frame 4 and comes back from its lost state.
    let single = run(TbdConfig {
        low_thresh: 0.6,
        ..TbdConfig::default()
    });
    assert_eq!(
        (single[4].clone(), single[5].clone()),
        (vec![2], vec![1, 2, 3])
    );
}

#[test]
fn auto_mode_switches_with_the_scene() {
    let mut m = manager(Mode::Auto);
    let r = step(&mut m, vec![], vec![obj(100.0, 0.9), obj(500.0, 0.9)]);
    assert_eq!(
        (r.branch, r.scene.map(|s| s.mean_track_confidence)),
        (Some(Branch::Ensemble), Some(None))
    );
    // E2E once the scene has stayed stable for `stable_frames` frames.
    let streak = m.config().controller.stable_frames;
    let mut expected = vec![Some(Branch::Ensemble); streak - 1];
    expected.push(Some(Branch::E2e));
    let stable_run = |m: &mut TrackletManager| -> Vec<Option<Branch>> {
        (0..streak)
            .map(|_| step(m, vec![obj(101.0, 0.9), obj(501.0, 0.9)], vec![]).branch)
            .collect()
    };
    assert_eq!(stable_run(&mut m), expected);
    let r = step(
        &mut m,
        vec![obj(102.0, 0.2), obj(502.0, 0.25)],
        vec![obj(102.0, 0.9), obj(502.0, 0.9)],
    );
    assert_eq!((r.branch, ids(&r)), (Some(Branch::Tbd), vec![1, 2]));
    // The streak starts again after it.
    assert_eq!(stable_run(&mut m), expected);
    // A target that E2E loses (its output below τ_U) sends the next frames to the ensemble,
    // where TBD may recover it.
    let r = step(&mut m, vec![obj(101.0, 0.9), obj(501.0, 0.45)], vec![]);
    assert_eq!((r.branch, ids(&r)), (Some(Branch::E2e), vec![1]));
    let r = step(&mut m, vec![obj(101.0, 0.9), obj(501.0, 0.9)], vec![]);
    assert_eq!(r.branch, Some(Branch::Ensemble));
    assert!(
        manager(Mode::Tbd)
            .step(FrameOutputs::default())
            .unwrap()
            .scene
            .is_none()
    );
}

#[test]
fn the_tbd_frames_of_auto_follow_the_camera_turn() {
    // Every frame with target motion goes to TBD; the robot turns 30 px, too far for the
    // overlap gates of priors that expect no turn (see `tbd.rs`).
    let ids_after_turn = |mode, compensate| {
        let mut config = ManagerConfig::default();
        config.controller.fast_motion = Some(0.0);
        config.controller.motion_frames = 1;
        config.controller.compensate_rotation = compensate;
        let mut m = TrackletManager::new(config, mode, W).unwrap();
        let first = vec![obj(100.0, 0.9), obj(400.0, 0.9), obj(980.0, 0.9)];
        step(&mut m, vec![], first);
        let turned = vec![obj(130.0, 0.9), obj(430.0, 0.9), obj(10.0, 0.9)];
        let r = step(&mut m, turned, vec![]);
        (r.branch, ids(&r))
    };
    assert_eq!(
        ids_after_turn(Mode::Auto, true),
        (Some(Branch::Tbd), vec![1, 2, 3])
    );
    assert_eq!(
        ids_after_turn(Mode::Auto, false),
        (Some(Branch::Tbd), vec![])
    );
    assert_eq!(ids_after_turn(Mode::Tbd, true), (Some(Branch::Tbd), vec![]));
}

#[test]
fn an_e2e_frame_of_auto_starts_only_confident_births() {
    // Candidates at 0.6 (above τ_I, below the ensemble's 0.7) and at 0.8; arrivals and a
    // single stable frame suffice for E2E here.
    let config = ManagerConfig {
        controller: ControllerConfig {
            max_new_rate: None,
            stable_frames: 1,
            ..ControllerConfig::default()
        },
        ..ManagerConfig::default()
    };
    let tracklets_after = |mode| {
        let mut m = TrackletManager::new(config, mode, W).unwrap();
        step(&mut m, vec![], vec![obj(100.0, 0.9)]);
        let r = step(
            &mut m,
            vec![obj(101.0, 0.9)],
            vec![obj(600.0, 0.6), obj(800.0, 0.8)],
        );
        let hundreds = |t: &Tracklet| (t.prior_box(W).x / 100.0).round() as i64;
        (
            r.branch,
            m.tracklets().iter().map(hundreds).collect::<Vec<_>>(),
        )
    };
    assert_eq!(tracklets_after(Mode::Auto), (Some(Branch::E2e), vec![1, 8]));
    assert_eq!(
        tracklets_after(Mode::E2e),
        (Some(Branch::E2e), vec![1, 8, 6])
    );
}

#[test]
fn an_unobserved_frame_misses_every_tracklet() {
    let config = ManagerConfig {
        lifecycle: LifecycleConfig {
            max_lost_frames: 2,
            ..LifecycleConfig::default()
        },
        ..ManagerConfig::default()
    };
    let mut m = TrackletManager::new(config, Mode::Auto, W).unwrap();
    step(&mut m, vec![], vec![obj(100.0, 0.9), obj(600.0, 0.9)]);
    step(
        &mut m,
        vec![obj(104.0, 0.9), obj(604.0, 0.9)],
        vec![obj(300.0, 0.9)],
    );
    let prior = m.tracklets()[0].prior_box(W).x;
    let r = m.step_unobserved();
    // No branch ran and nothing is output; the tentative birth ends, the two tracks wait in
    // the lost buffer while their filters predict on.
    assert_eq!((r.branch, r.tracks.len(), r.removed), (None, 0, vec![3]));
    let states: Vec<_> = m.tracklets().iter().map(Tracklet::state).collect();
    assert_eq!(states, [TrackState::Lost, TrackState::Lost]);
    assert!(m.tracklets()[0].prior_box(W).x > prior);
    assert_eq!(m.frame(), 3);
    // Seen again, they keep their identities.
    let r = step(&mut m, vec![obj(112.0, 0.9), obj(612.0, 0.9)], vec![]);
    assert_eq!(ids(&r), vec![1, 2]);
    // More unobserved frames than the lost buffer holds end them.
    let removed: Vec<Vec<u64>> = (0..3).map(|_| m.step_unobserved().removed).collect();
    assert_eq!(removed, [vec![], vec![], vec![1, 2]]);
    assert!(m.tracklets().is_empty());
}

#[test]
fn reset_clears_tracks_between_sequences() {
    let mut m = manager(Mode::Ensemble);
    step(&mut m, vec![], vec![obj(100.0, 0.9), obj(300.0, 0.9)]);
    step(
        &mut m,
        vec![obj(100.0, 0.9), obj(300.0, 0.9)],
        vec![obj(600.0, 0.9)],
    );
    assert_eq!((m.tracklets().len(), m.frame()), (3, 2));
    m.reset();
    assert_eq!((m.tracklets().len(), m.frame()), (0, 0));
    // Identities restart and first-frame births are visible at once again.
    assert_eq!(ids(&step(&mut m, vec![], vec![obj(700.0, 0.9)])), vec![1]);
    m.start_sequence(2000.0).unwrap();
    assert_eq!((m.width(), m.tracklets().len()), (2000.0, 0));
    assert!(m.start_sequence(0.0).is_err());
}

#[test]
fn live_tracklets_seed_the_next_frame() {
    let config = ManagerConfig {
        embedding_dim: 2,
        ..ManagerConfig::default()
    };
    let mut m = TrackletManager::new(config, Mode::E2e, W).unwrap();
    step(&mut m, vec![], vec![emb(990.0, 0.9, [0.5, 0.5])]);
    step(&mut m, vec![emb(996.0, 0.8, [0.6, 0.4])], vec![]);
    let live = m.live_tracklets();
    assert_eq!(live.len(), 1);
    assert_eq!(
        (live[0].id, live[0].state, live[0].embedding, live[0].score),
        (1, TrackState::Tracked, &[0.6f32, 0.4][..], 0.8)
    );
    // The anchor is the prediction for the next frame: ahead of the last observation.
    let a = live[0].anchor;
    assert!((0.0..W).contains(&a.x) && a.x > 996.0, "anchor {a:?}");
    let bad = m.step(FrameOutputs::new(
        vec![emb(1.0, 0.9, [1.0, 0.0]); 1],
        vec![obj(5.0, 0.5)],
    ));
    assert!(matches!(
        bad,
        Err(InferError::InvalidOutput { index: 0, .. })
    ));
}

#[test]
fn configuration_files_keep_defaults_and_name_their_errors() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("tracker.json");
    std::fs::write(
        &path,
        r#"{"tbd": {"new_track_thresh": 0.8}, "duplicate_iou": 0.5,
            "ensemble": {"on_disagreement": "tbd"}}"#,
    )
    .unwrap();
    let c = ManagerConfig::from_json_file(&path).unwrap();
    assert_eq!((c.tbd.new_track_thresh, c.duplicate_iou), (0.8, 0.5));
    assert_eq!(c.ensemble.on_disagreement, Preference::Tbd);
    assert_eq!(c.tbd.high_thresh, TbdConfig::default().high_thresh);
    assert_eq!(c.controller, ControllerConfig::default());
    // As Windows editors save it, with a byte-order mark.
    std::fs::write(&path, "\u{feff}{\"duplicate_iou\": 0.25}").unwrap();
    assert_eq!(
        ManagerConfig::from_json_file(&path).unwrap().duplicate_iou,
        0.25
    );
    for (text, needle) in [
        ("{\n  \"tbd\": {\"new_trak_thresh\": 0.8}\n}", "line 2"),
        ("{\"duplicate_iou\": 1.5}", "duplicate_iou"),
        (
            "{\"ensemble\": {\"on_disagreement\": \"both\"}}",
            "unknown variant",
        ),
        ("{\"e2e\": ", "EOF"),
        ("[0.5, 100, 0]", "the configuration is an array"),
        ("{\"tbd\": [0.8, 0.3]}", "`tbd` is an array"),
        (
            "{\"tbd\": {\"high_thresh\": [0.8]}}",
            "`tbd.high_thresh` is an array",
        ),
    ] {
        std::fs::write(&path, text).unwrap();
        let e = ManagerConfig::from_json_file(&path)
            .unwrap_err()
            .to_string();
        assert!(e.contains("tracker.json") && e.contains(needle), "{e}");
    }
    let missing = dir.path().join("none.json");
    let e = ManagerConfig::from_json_file(&missing).unwrap_err();
    assert!(e.to_string().contains("none.json"), "{e}");
}

#[test]
fn invalid_configuration_is_an_error() {
    let bad = ManagerConfig {
        duplicate_iou: 1.5,
        ..ManagerConfig::default()
    };
    assert!(TrackletManager::new(bad, Mode::Auto, W).is_err());
    assert!(TrackletManager::new(ManagerConfig::default(), Mode::Auto, f64::NAN).is_err());
}

/// 10,000 frames of random outputs: each tracklet's object vanishes with probability 2 %
/// per frame (its output then scores below 0.4); up to 6 random candidates per frame.
/// Returns the largest tracklet count in the first and second halves, the largest history
/// and the births dropped by the cap.
fn long_run(mode: Mode, max_tracklets: usize) -> (usize, usize, usize, usize) {
    let config = ManagerConfig {
        embedding_dim: 4,
        max_tracklets,
        ..ManagerConfig::default()
    };
    let mut m = TrackletManager::new(config, mode, W).unwrap();
    let mut rng = Rng::new(7);
    let mut gone: HashMap<u64, bool> = HashMap::new();
    let (mut first, mut second, mut history, mut capped) = (0, 0, 0, 0);
    for frame in 0..10_000 {
        let random = |x: f64, score: f64, rng: &mut Rng| {
            let e = (0..4).map(|_| rng.unit() as f32).collect();
            Detection::new(BBox::new(x, 50.0 + 10.0 * rng.unit(), 30.0, 80.0), score, e)
        };
        let live: Vec<_> = m
            .live_tracklets()
            .iter()
            .map(|t| (t.id, t.anchor.x))
            .collect();
        let tracks = live
            .iter()
            .map(|&(id, x)| {
                let dead = *gone.entry(id).or_insert(false) || rng.unit() < 0.02;
                gone.insert(id, dead);
                let score = if dead { 0.4 * rng.unit() } else { rng.unit() };
                random(x + 4.0 * (rng.unit() - 0.5), score, &mut rng)
            })
            .collect();
        let n = (rng.unit() * 7.0) as usize;
        let candidates = (0..n)
            .map(|_| random(W * rng.unit(), rng.unit(), &mut rng))
            .collect();
        let r = m.step(FrameOutputs::new(tracks, candidates)).unwrap();
        let mut seen = ids(&r);
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(
            seen.len(),
            r.tracks.len(),
            "{mode}: duplicate ids in frame {frame}"
        );
        for id in &r.removed {
            gone.remove(id);
        }
        let count = m.tracklets().len();
        if frame < 5_000 {
            first = first.max(count)
        } else {
            second = second.max(count)
        }
        history = history.max(
            m.tracklets()
                .iter()
                .map(|t| t.history().len())
                .max()
                .unwrap_or(0),
        );
        capped += r.capped_births;
    }
    (first, second, history, capped)
}

#[test]
fn ten_thousand_random_frames_stay_bounded() {
    for mode in [Mode::E2e, Mode::Tbd, Mode::Ensemble, Mode::Auto] {
        let (first, second, history, capped) = long_run(mode, 1000);
        assert_eq!(capped, 0, "{mode}: bounded by the lifecycle, not the cap");
        assert!(
            first > 0 && second <= 2 * first,
            "{mode}: {first} then {second} tracklets"
        );
        assert!(second < 200, "{mode}: {second} tracklets");
        assert!(history <= LifecycleConfig::default().history_len);
    }
    let (first, second, _, capped) = long_run(Mode::Ensemble, 12);
    assert!(first <= 12 && second <= 12 && capped > 0);
}

proptest::proptest! {
    /// Arbitrary outputs, NaN and infinities included, give an error or a frame whose ids
    /// are unique and whose boxes start in [0, W); never a panic.
    #[test]
    fn arbitrary_outputs_never_panic(
        frames in proptest::collection::vec(
            proptest::collection::vec((-3000.0..3000.0f64, 0.0..1.0f64, proptest::prop_oneof![proptest::num::f64::ANY, 1.0..200.0f64]), 0..8),
            1..12,
        ),
    ) {
        let mut m = manager(Mode::Auto);
        for cands in frames {
            let tracks: Vec<_> = m.live_tracklets().iter().map(|t| obj(t.anchor.x + 1.0, 0.7)).collect();
            let candidates = cands
                .iter()
                .map(|&(x, s, w)| Detection::new(BBox::new(x, 100.0, w, 90.0), s, vec![]))
                .collect();
            match m.step(FrameOutputs::new(tracks, candidates)) {
                Ok(r) => {
                    let mut seen = ids(&r);
                    seen.sort_unstable();
                    seen.dedup();
                    proptest::prop_assert_eq!(seen.len(), r.tracks.len());
                    proptest::prop_assert!(r.tracks.iter().all(|t| (0.0..W).contains(&t.bbox.x)));
                }
                Err(e) => {
                    let invalid_output = matches!(e, InferError::InvalidOutput { .. });
                    proptest::prop_assert!(invalid_output, "unexpected error {}", e);
                }
            }
        }
    }
}
