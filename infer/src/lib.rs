//! Tracklet Management of OmniTrack++ (paper Sec. 3.5, Alg. 1).
//!
//! Driven by the decoder's outputs for each frame — `D^F`, one FlexiTrack output per live
//! tracklet in tracklet order, and `D^L`, new-object candidates, each with a box, a score and an
//! embedding ([`FrameOutputs`]) — the [`TrackletManager`] runs the end-to-end branch
//! ([`E2eConfig`]), the tracking-by-detection branch ([`TbdConfig`]) or both fused (the
//! ensemble, [`EnsembleConfig`]), as the mode and, in `auto` mode, the [`BranchController`]
//! decide; it keeps every tracklet's explicit, bounded lifecycle ([`Tracklet`]) with a Kalman
//! filter in unwrapped panoramic x ([`KalmanBox`]), outputs tracks with boxes wrapped into
//! `[0, W)`, and hands back the live tracklets that seed the next frame's FlexiTrack instances.
//!
//! [`track_dataset`] drives it with a [`FrameModel`] (the network through [`network`], or a
//! scripted stand-in in tests) over whole data sets, [`writer`] writes MOTChallenge or JRDB
//! result files, [`visualize`] draws the tracks, and [`run_dir`] finds the checkpoint; the
//! `infer` binary ties them together.

#![warn(unreachable_pub)]

mod association;
mod branch_controller;
mod decision;
mod e2e;
mod ego_rotation;
mod ensemble;
mod error;
mod frame_outputs;
mod kalman;
pub mod network;
mod pipeline;
pub mod run_dir;
mod spatial;
mod tbd;
#[cfg(test)]
mod test_support;
mod tracklet;
mod tracklet_manager;
pub mod visualize;
pub mod writer;

pub use association::wrap_iou;
pub use branch_controller::{Branch, BranchController, ControllerConfig, Mode, SceneState};
pub use e2e::E2eConfig;
pub use ensemble::{EnsembleConfig, Preference};
pub use error::{InferError, Result};
pub use frame_outputs::{Detection, FrameOutputs, OutputRef, OutputSource};
pub use kalman::{KalmanBox, KalmanConfig};
pub use pipeline::{
    FrameEvent, FrameModel, GroundTruthModel, Observer, SequenceTracks, TrackOptions,
    TrackedSequence, track_dataset, track_sequence,
};
pub use run_dir::{CheckpointOrigin, ResolvedCheckpoint, resolve_checkpoint};
pub use tbd::TbdConfig;
pub use tracklet::{LifecycleConfig, Observation, TrackState, Tracklet};
pub use tracklet_manager::{
    FrameResult, LiveTracklet, ManagerConfig, OutputTrack, TrackletManager,
};
