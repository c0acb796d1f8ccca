//! The gradients of one optimizer step over several clips: gradient accumulation on one device
//! (`--grad-accum K`) and data parallelism over several (`--devices N`).
//!
//! A step takes `N × K` clips from the loader, in order. Device `d` trains clips
//! `d, d + N, d + 2N, …` of them one after the other and sums their gradients; the sums are
//! then averaged over the devices with Burn's collective all-reduce (`burn::collective`), and
//! the mean over all `N × K` clips is stepped once, on the first device. Every clip's denoising
//! noise is fixed by its place in the step, not by the device it ran on, so one device with
//! `K = 2` and two devices with `K = 1` take the same step (`tests/data_parallel.rs`).
//!
//! Each step starts every device from a copy of the first device's network, so the replicas
//! cannot drift apart, and checkpoints, validation and resume see one network as before. The
//! first device trains on the network itself. BatchNorm's running statistics are not
//! gradients: the first device's clips update them, as on one device, and the other devices'
//! copies of them are dropped (PyTorch's DistributedDataParallel without SyncBatchNorm keeps
//! the first process's likewise). The calibration before each validation and checkpoint
//! (`bn_calibration_frames`) re-estimates them anyway. Burn shares a module's running
//! statistics between its clones, so each other device keeps a network of its own, made once,
//! into which the first device's is loaded at every step.
//!
//! Two phases keep a failing clip from leaving the other devices waiting in an all-reduce:
//! the clips are trained on every device and joined first; only when all succeeded do the
//! devices meet in the all-reduce.
//!
//! On walks (`omnitrack_data::clip::WalkConfig`, a multiple of the clips of a step, taken in
//! turn) a clip that continues its walk's last clip starts from the memory banks that clip left
//! ([`crate::step::clip_loss`]). Walk `i` is trained by device `i mod N` at every step, so its
//! banks stay on that device; a walk whose clip lands elsewhere (after a clip left out as
//! unreadable shifted the stream) starts with empty banks. Checkpoints do not hold the banks,
//! so every checkpoint empties them, and a resumed run trains exactly like one that went on.
//!
//! A parameter that a clip's graph does not reach (the FlexiTrack projections in a clip with
//! no carried object) has no gradient, and the all-reduce needs the same parameters on every
//! device. Each device fills such gradients with zeros, and a count of the devices that had
//! one is reduced with them: a parameter that no device reached stays without a gradient, so
//! that AdamW leaves it alone, as it does on one device.

use burn::collective::{self, CollectiveConfig, CollectiveError, PeerId, ReduceOperation};
use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::optim::{GradientsAccumulator, GradientsParams};
use burn::prelude::*;
use burn::tensor::TensorPrimitive;
use burn::tensor::backend::AutodiffBackend;
use omnitrack_data::clip::{Clip, WalkPlace};
use omnitrack_model::ops::TrackerBackend;
use omnitrack_model::{FeedbackLoop, OmniTrack, OmniTrackConfig};

use crate::criterion::CriterionConfig;
use crate::optim::{self, for_rank};
use crate::step::{ClipStats, clip_loss};
use crate::{Result, TrainError};

/// A clip of a step and the seed of its training noise.
pub(crate) struct StepClip {
    /// The clip.
    pub clip: Clip,
    /// Seed of its noise, fixed by the step and the clip's place in it.
    pub seed: u64,
}

/// A clip with the feedback state it starts from.
struct DeviceClip<B: Backend> {
    clip: StepClip,
    memory: Option<FeedbackLoop<B>>,
}

/// What a walk's latest clip left: where it was, on which device, and the feedback state.
struct WalkState<B: Backend> {
    place: WalkPlace,
    device: usize,
    feedback: FeedbackLoop<B>,
}

/// The gradients of one step and the statistics of its clips.
pub(crate) struct StepGradients {
    /// The mean gradient over the step's clips; `None` when a clip's loss was not finite, and
    /// the step is skipped.
    pub grads: Option<GradientsParams>,
    /// The clips' statistics, averaged.
    pub stats: ClipStats,
}

/// The devices a run trains on. The first holds the network, the optimizer and validation.
pub(crate) struct Devices<B: AutodiffBackend> {
    devices: Vec<B::Device>,
    /// The network's configuration, to make the other devices' copies.
    network: OmniTrackConfig,
    /// The other devices' copies of the network, made at the first step.
    replicas: Vec<Option<OmniTrack<B>>>,
    /// The feedback state each walk's latest clip left, by walk.
    walks: Vec<Option<WalkState<B>>>,
}

impl<B> Devices<B>
where
    B: AutodiffBackend + TrackerBackend,
{
    /// The devices, registered as collective peers when there are several (Burn's
    /// registration waits for all of them, so each registers on a thread of its own).
    pub(crate) fn new(devices: Vec<B::Device>, network: &OmniTrackConfig) -> Result<Self> {
        if devices.is_empty() {
            return Err(TrainError::InvalidInput(
                "no device to train on".to_string(),
            ));
        }
        if devices.len() > 1 {
            register::<B>(&devices)?;
        }
        let replicas = (1..devices.len()).map(|_| None).collect();
        Ok(Self {
            devices,
            network: network.clone(),
            replicas,
            walks: Vec::new(),
        })
    }

    /// The first device: the network's, the optimizer's and validation's.
    pub(crate) fn main(&self) -> &B::Device {
        &self.devices[0]
    }

    /// How many devices there are.
    pub(crate) fn len(&self) -> usize {
        self.devices.len()
    }

    /// The mean gradient of `model` over `clips` (`len() × K` of them, in the step's order).
    pub(crate) fn step_gradients(
        &mut self,
        model: &OmniTrack<B>,
        criterion: &CriterionConfig,
        clips: Vec<StepClip>,
    ) -> Result<StepGradients> {
        let n = self.devices.len();
        let count = clips.len();
        let mut shares: Vec<Vec<DeviceClip<B>>> = (0..n).map(|_| Vec::new()).collect();
        for (i, clip) in clips.into_iter().enumerate() {
            let memory = self.walk_memory(&clip.clip, i % n);
            shares[i % n].push(DeviceClip { clip, memory });
        }
        let mut sums = if n == 1 {
            let share = shares.pop().unwrap_or_default();
            vec![device_sum(model, criterion, share, self.main())?]
        } else {
            self.sums_in_parallel(model, criterion, shares)?
        };
        for (device, sum) in sums.iter_mut().enumerate() {
            for (place, feedback) in sum.walks.drain(..) {
                self.keep_walk(WalkState {
                    place,
                    device,
                    feedback,
                });
            }
        }
        let finite = sums.iter().all(|s| s.finite);
        let stats = mean_stats(sums.iter().flat_map(|s| s.stats.iter()), count);
        let grads = if n == 1 {
            sums.into_iter().next().map(|s| s.grads)
        } else {
            Some(self.all_reduce(model, sums)?)
        };
        let grads = grads.filter(|_| finite).map(|mut g| {
            // The sums are over K clips per device (the all-reduce already averaged over
            // the devices).
            optim::scale_grads(model, &mut g, (n as f64) / count.max(1) as f64);
            g
        });
        Ok(StepGradients { grads, stats })
    }

    /// The feedback state `clip` starts from on `device`: its walk's, when it continues the
    /// clip that walk trained last, on the same device.
    fn walk_memory(&mut self, clip: &Clip, device: usize) -> Option<FeedbackLoop<B>> {
        let place = clip.walk?;
        let state = self.walks.get_mut(place.walk)?.take()?;
        (place.follows(&state.place) && state.device == device).then_some(state.feedback)
    }

    /// Empties every walk's memory banks (at a checkpoint, which does not hold them).
    pub(crate) fn forget_walks(&mut self) {
        self.walks.clear();
    }

    fn keep_walk(&mut self, state: WalkState<B>) {
        let walk = state.place.walk;
        if self.walks.len() <= walk {
            self.walks.resize_with(walk + 1, || None);
        }
        self.walks[walk] = Some(state);
    }

    /// Phase one: every device trains its share of the clips, the first on `model` itself on
    /// this thread, the others on their copies on threads of their own.
    fn sums_in_parallel(
        &mut self,
        model: &OmniTrack<B>,
        criterion: &CriterionConfig,
        mut shares: Vec<Vec<DeviceClip<B>>>,
    ) -> Result<Vec<DeviceSum<B>>> {
        let replicas = self.take_replicas(model)?;
        let first = shares.remove(0);
        let main = self.main();
        let (first, others) = std::thread::scope(|scope| {
            let handles: Vec<_> = replicas
                .into_iter()
                .zip(&self.devices[1..])
                .zip(shares)
                .map(|((replica, device), share)| {
                    scope.spawn(move || {
                        device_sum(&replica, criterion, share, device).map(|sum| (sum, replica))
                    })
                })
                .collect();
            let first = device_sum(model, criterion, first, main);
            (first, handles.into_iter().map(join).collect::<Vec<_>>())
        });
        let mut sums = vec![first?];
        for (slot, other) in self.replicas.iter_mut().zip(others) {
            let (sum, replica) = other?;
            *slot = Some(replica);
            sums.push(sum);
        }
        Ok(sums)
    }

    /// The other devices' copies of the network, set to `model`'s parameters and statistics.
    fn take_replicas(&mut self, model: &OmniTrack<B>) -> Result<Vec<OmniTrack<B>>> {
        self.replicas
            .iter_mut()
            .zip(&self.devices[1..])
            .map(|(slot, device)| {
                let replica = match slot.take() {
                    Some(replica) => replica,
                    None => self.network.init::<B>(device).map_err(|e| {
                        TrainError::Device(format!("copying the network to a device: {e}"))
                    })?,
                };
                Ok(replica
                    .load_record(model.clone().into_record())
                    .fork(device))
            })
            .collect()
    }

    /// Phase two: the devices average their sums; the first device's copy of the mean comes
    /// back.
    fn all_reduce(&self, model: &OmniTrack<B>, sums: Vec<DeviceSum<B>>) -> Result<GradientsParams> {
        let shapes = param_shapes(model);
        let shapes = &shapes;
        let mut sums = sums.into_iter();
        let first = sums.next().map(|s| s.grads).unwrap_or_default();
        let means = std::thread::scope(|scope| {
            let handles: Vec<_> = self.devices[1..]
                .iter()
                .zip(sums)
                .enumerate()
                .map(|(d, (device, sum))| {
                    scope.spawn(move || {
                        reduce_peer::<B>(PeerId::from(d + 1), sum.grads, shapes, device)
                    })
                })
                .collect();
            let first = reduce_peer::<B>(PeerId::from(0), first, shapes, self.main());
            for handle in handles {
                join(handle)?;
            }
            first
        })?;
        Ok(means)
    }
}

impl<B: AutodiffBackend> Drop for Devices<B> {
    fn drop(&mut self) {
        if self.devices.len() > 1 {
            for d in 0..self.devices.len() {
                // Leaving the collective cannot fail for a registered peer, and a run that
                // ends has nothing left to do with an error here.
                let _ = collective::finish_collective::<B::InnerBackend>(PeerId::from(d));
            }
        }
    }
}

/// What one device trained: the sum of its clips' gradients, their statistics, and the
/// feedback state its walks' clips left.
struct DeviceSum<B: Backend> {
    grads: GradientsParams,
    stats: Vec<ClipStats>,
    finite: bool,
    walks: Vec<(WalkPlace, FeedbackLoop<B>)>,
}

/// Trains `clips` on `device` one after the other and sums their gradients. A clip whose loss
/// is not finite adds no gradient (the step is skipped anyway).
fn device_sum<B: AutodiffBackend + TrackerBackend>(
    model: &OmniTrack<B>,
    criterion: &CriterionConfig,
    clips: Vec<DeviceClip<B>>,
    device: &B::Device,
) -> Result<DeviceSum<B>> {
    let mut sum = GradientsAccumulator::<OmniTrack<B>>::new();
    let mut stats = Vec::with_capacity(clips.len());
    let mut finite = true;
    let mut walks = Vec::new();
    for DeviceClip { clip, memory } in clips {
        let (loss, clip_stats, feedback) =
            clip_loss(model, criterion, &clip.clip, device, clip.seed, memory)?;
        if clip_stats.loss.is_finite() {
            sum.accumulate(model, optim::gradients(model, loss.backward()));
        } else {
            finite = false;
        }
        stats.push(clip_stats);
        if let Some(place) = clip.clip.walk {
            walks.push((place, feedback));
        }
    }
    Ok(DeviceSum {
        grads: sum.grads(),
        stats,
        finite,
        walks,
    })
}

fn join<T>(handle: std::thread::ScopedJoinHandle<'_, Result<T>>) -> Result<T> {
    handle.join().unwrap_or_else(|_| {
        Err(TrainError::Device(
            "a training device's thread panicked".into(),
        ))
    })
}

/// Registers one collective peer per device, each on its own thread.
fn register<B: AutodiffBackend>(devices: &[B::Device]) -> Result<()> {
    let config = CollectiveConfig::default().with_num_devices(devices.len());
    std::thread::scope(|scope| {
        let handles: Vec<_> = devices
            .iter()
            .enumerate()
            .map(|(d, device)| {
                let config = config.clone();
                let device = device.clone();
                scope.spawn(move || {
                    collective::register::<B::InnerBackend>(PeerId::from(d), device, config)
                        .map_err(collective_error)
                })
            })
            .collect();
        handles.into_iter().map(join).collect::<Result<Vec<()>>>()
    })?;
    Ok(())
}

fn collective_error(e: CollectiveError) -> TrainError {
    TrainError::Device(format!("collective operation failed: {e:?}"))
}

/// Every parameter of a network, by id, with its rank and shape, in id order (the order in
/// which every peer reduces them).
fn param_shapes<B: Backend, M: Module<B>>(module: &M) -> Vec<(ParamId, usize, Vec<usize>)> {
    struct Shapes(Vec<(ParamId, usize, Vec<usize>)>);
    impl<B: Backend> ModuleVisitor<B> for Shapes {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<B, D>>) {
            self.0.push((param.id, D, param.val().dims().to_vec()));
        }
    }
    let mut shapes = Shapes(Vec::new());
    module.visit(&mut shapes);
    shapes.0.sort_by_key(|(id, _, _)| *id);
    shapes.0
}

/// One peer's part of the all-reduce: fills the gradients it lacks with zeros, averages them
/// with the other peers' and drops those that no peer had.
fn reduce_peer<B: AutodiffBackend>(
    peer: PeerId,
    mut grads: GradientsParams,
    shapes: &[(ParamId, usize, Vec<usize>)],
    device: &B::Device,
) -> Result<GradientsParams> {
    let mut had = Vec::with_capacity(shapes.len());
    for (id, dims, shape) in shapes {
        for_rank!(*dims, |D| {
            let present = grads.get::<B::InnerBackend, D>(*id).is_some();
            if !present {
                let zeros = Tensor::<B::InnerBackend, D>::zeros(shape.clone(), device);
                grads.register::<B::InnerBackend, D>(*id, zeros);
            }
            had.push(if present { 1.0f32 } else { 0.0 });
        });
    }
    let counts = reduce_counts::<B::InnerBackend>(peer, had, device)?;
    let mut mean = grads
        .all_reduce::<B::InnerBackend>(peer, ReduceOperation::Mean)
        .map_err(collective_error)?;
    for ((id, dims, _), count) in shapes.iter().zip(counts) {
        if count == 0.0 {
            for_rank!(*dims, |D| {
                mean.remove::<B::InnerBackend, D>(*id);
            });
        }
    }
    Ok(mean)
}

/// How many peers had a gradient for each parameter.
fn reduce_counts<B: Backend>(peer: PeerId, had: Vec<f32>, device: &B::Device) -> Result<Vec<f32>> {
    let len = had.len();
    let local = Tensor::<B, 1>::from_data(TensorData::new(had, [len]), device);
    let total =
        collective::all_reduce::<B>(peer, local.into_primitive().tensor(), ReduceOperation::Sum)
            .map_err(collective_error)?;
    let total = Tensor::<B, 1>::from_primitive(TensorPrimitive::Float(total));
    total
        .into_data()
        .to_vec::<f32>()
        .map_err(|e| TrainError::Device(format!("reading the gradient counts: {e:?}")))
}

/// The mean of the clips' statistics.
fn mean_stats<'a>(stats: impl Iterator<Item = &'a ClipStats>, count: usize) -> ClipStats {
    let mut mean = ClipStats::default();
    for s in stats {
        mean.add(s);
    }
    mean.scale(1.0 / count.max(1) as f64);
    mean
}
