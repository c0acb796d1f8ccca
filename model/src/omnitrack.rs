//! The OmniTrack++ network (paper Fig. 3, Sec. 3): backbone → DynamicSSM (on S4 by default) →
//! projected S3/S4/S5 → deformable encoder → learnable instances (query selection) + FlexiTrack instances
//! (+ denoising instances in training) → deformable decoder; the ExpertTrack Memory turns the
//! decoder's track embeddings into the next frame's FlexiTrack contents.

use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{GroupNorm, GroupNormConfig};
use burn::prelude::*;

use crate::backbone::{ResNet, ResNetConfig};
use crate::dssm::{
    DssmLevels, DynamicSsm, DynamicSsmConfig, DynamicSsmPlacementConfig, apply_placed,
};
use crate::error::ModelError;
use crate::instances::{
    DenoisingConfig, DenoisingInstances, DenoisingQueries, FlexiTrackInstances,
    FlexiTrackInstancesConfig, LearnableInstances, LearnableInstancesConfig, Proposals,
    QueryLayout, QuerySelection, QuerySelectionConfig, TrackQueries,
};
use crate::memory::{ExpertTrackMemory, ExpertTrackMemoryConfig};
use crate::ops::TrackerBackend;
use crate::transformer::{
    DeformableDecoder, DeformableDecoderConfig, DeformableEncoder, DeformableEncoderConfig,
    LayerPrediction,
};

/// Configuration of the whole network; one per preset ([`Preset`](crate::Preset)), saved with every
/// checkpoint.
#[derive(Config, Debug)]
pub struct OmniTrackConfig {
    /// Network input `[height, width]` in pixels (the panorama is resized to it).
    pub input_size: [usize; 2],
    /// The ResNet backbone.
    pub backbone: ResNetConfig,
    /// The DynamicSSM block (its `channels` must be the backbone's S4 channels; a block on S3 or
    /// S5 takes that level's width).
    pub dssm: DynamicSsmConfig,
    /// Ablation switch: without DynamicSSM, the features go to the encoder as they are.
    #[config(default = true)]
    pub use_dssm: bool,
    /// Which of S3, S4, S5 carry a DynamicSSM block (Table 7); `None`, as in configurations
    /// written before the placement could be chosen, is S4 only.
    pub dssm_at: Option<DssmLevels>,
    /// Embedding dimension of the transformer.
    pub d_model: usize,
    /// Groups of the GroupNorm after each input projection (batch-1 safe).
    #[config(default = 8)]
    pub projection_groups: usize,
    /// The encoder.
    pub encoder: DeformableEncoderConfig,
    /// The decoder.
    pub decoder: DeformableDecoderConfig,
    /// Learnable instances per frame, N_q.
    pub num_queries: usize,
    /// Number of object classes.
    #[config(default = 1)]
    pub num_classes: usize,
    /// Select the learnable instances from the encoder tokens (two-stage); otherwise they are
    /// purely learned (the ablation).
    #[config(default = true)]
    pub query_selection: bool,
    /// Denoising instances (training only).
    pub denoising: DenoisingConfig,
    /// Ablation switch for the denoising instances.
    #[config(default = true)]
    pub use_denoising: bool,
    /// FlexiTrack instance noise.
    pub flexitrack: FlexiTrackInstancesConfig,
    /// Ablation switch: without FlexiTrack instances no track query is fed back.
    #[config(default = true)]
    pub use_flexitrack: bool,
    /// The ExpertTrack Memory.
    pub memory: ExpertTrackMemoryConfig,
    /// Ablation switch: without the memory, a tracklet's next content is its last decoder
    /// embedding.
    #[config(default = true)]
    pub use_memory: bool,
}

/// Checks that an input `[height, width]` suits the backbone: positive multiples of 32, the
/// stride of S5, so that every level's grid divides the image evenly.
pub fn check_input_size(size: [usize; 2]) -> Result<(), ModelError> {
    input_size_problem(size).map_or(Ok(()), |p| Err(ModelError::InvalidConfig(p)))
}

fn input_size_problem([h, w]: [usize; 2]) -> Option<String> {
    let fits = |s: usize| s > 0 && s.is_multiple_of(32);
    (!fits(h) || !fits(w)).then(|| {
        format!("input size {h}x{w} must be positive multiples of 32 (the backbone's stride at S5)")
    })
}

impl OmniTrackConfig {
    /// Where the DynamicSSM blocks sit.
    pub(crate) fn dssm_levels(&self) -> DssmLevels {
        self.dssm_at.unwrap_or_default()
    }

    /// The configuration with the DynamicSSM blocks at `levels`; S4 only is saved as `None`, so
    /// that it reads and compares as the configurations written before the field existed.
    pub fn with_dssm_levels(mut self, levels: DssmLevels) -> Self {
        self.dssm_at = (levels != DssmLevels::S4).then_some(levels);
        self
    }

    /// Checks the parts fit together, then builds the network.
    pub fn init<B: Backend>(&self, device: &B::Device) -> Result<OmniTrack<B>, ModelError> {
        self.validate()?;
        let channels = self.backbone.out_channels();
        let input_proj = channels
            .iter()
            .map(|&c| InputProjection::new(c, self.d_model, self.projection_groups, device))
            .collect();
        let [dssm_s3, dssm, dssm_s5] = match self.use_dssm {
            true => DynamicSsmPlacementConfig::new(channels, self.dssm.clone())
                .with_levels(self.dssm_levels())
                .init(device),
            false => [None, None, None],
        };
        Ok(OmniTrack {
            backbone: self.backbone.init(device)?,
            dssm,
            dssm_s3,
            dssm_s5,
            input_proj,
            encoder: self.encoder.init(device)?,
            learnable: match self.query_selection {
                true => LearnableSource::Selected(
                    QuerySelectionConfig::new(self.d_model, self.num_queries)
                        .with_num_classes(self.num_classes)
                        .init(device),
                ),
                false => LearnableSource::Learned(
                    LearnableInstancesConfig::new(self.num_queries, self.d_model).init(device),
                ),
            },
            decoder: self.decoder.init(device)?,
            denoising: self.use_denoising.then(|| self.denoising.init(device)),
            memory: match self.use_memory {
                true => Some(self.memory.init(device)?),
                false => None,
            },
            flexitrack: self.flexitrack.init(),
            use_flexitrack: self.use_flexitrack,
            input_size: self.input_size,
            d_model: self.d_model,
        })
    }

    fn validate(&self) -> Result<(), ModelError> {
        let s4 = self.backbone.out_channels()[1];
        let d = self.d_model;
        let mut problems = Vec::new();
        problems.extend(input_size_problem(self.input_size));
        if self.use_dssm && self.dssm.channels != s4 {
            problems.push(format!(
                "DynamicSSM channels {} ≠ backbone S4 channels {s4}",
                self.dssm.channels
            ));
        }
        for (name, value) in [
            ("encoder", self.encoder.d_model),
            ("decoder", self.decoder.d_model),
            ("denoising", self.denoising.d_model),
            ("memory", self.memory.d_model),
        ] {
            if value != d {
                problems.push(format!("{name} d_model {value} ≠ d_model {d}"));
            }
        }
        if self.projection_groups == 0 || !d.is_multiple_of(self.projection_groups) {
            problems.push(format!(
                "d_model {d} is not divisible into {} groups",
                self.projection_groups
            ));
        }
        if self.decoder.num_classes != self.num_classes
            || self.denoising.num_classes != self.num_classes
        {
            problems.push("decoder/denoising classes differ from num_classes".into());
        }
        if self.num_queries == 0 {
            problems.push("num_queries must be at least 1".into());
        }
        match problems.is_empty() {
            true => Ok(()),
            false => Err(ModelError::InvalidConfig(problems.join("; "))),
        }
    }
}

/// 1×1 convolution to d_model followed by GroupNorm, one per feature level.
#[derive(Module, Debug)]
pub struct InputProjection<B: Backend> {
    conv: Conv2d<B>,
    norm: GroupNorm<B>,
}

impl<B: Backend> InputProjection<B> {
    fn new(channels: usize, d_model: usize, groups: usize, device: &B::Device) -> Self {
        Self {
            conv: Conv2dConfig::new([channels, d_model], [1, 1]).init(device),
            norm: GroupNormConfig::new(groups, d_model).init(device),
        }
    }

    /// # Shapes
    /// - `x`: `[B, C_l, H, W]` → `[B, d, H, W]`
    pub fn forward(&self, x: Tensor<B, 4>) -> Tensor<B, 4> {
        self.norm.forward(self.conv.forward(x))
    }
}

/// Where the learnable instances come from.
// A network holds one, so the size of the larger variant costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum LearnableSource<B: Backend> {
    /// Two-stage query selection from the encoder tokens.
    Selected(QuerySelection<B>),
    /// Purely learned instances (the ablation).
    Learned(LearnableInstances<B>),
}

/// The OmniTrack++ network.
#[derive(Module, Debug)]
pub struct OmniTrack<B: Backend> {
    /// Backbone giving S3/S4/S5.
    pub backbone: ResNet<B>,
    /// DynamicSSM block on S4 (named `dssm`, as in the checkpoints written before the block
    /// could sit elsewhere).
    pub dssm: Option<DynamicSsm<B>>,
    /// DynamicSSM block on S3.
    pub dssm_s3: Option<DynamicSsm<B>>,
    /// DynamicSSM block on S5.
    pub dssm_s5: Option<DynamicSsm<B>>,
    /// Input projections of S3, S4 (after DynamicSSM), S5.
    pub input_proj: Vec<InputProjection<B>>,
    /// Deformable encoder.
    pub encoder: DeformableEncoder<B>,
    /// Where the learnable instances come from.
    pub learnable: LearnableSource<B>,
    /// Deformable decoder with per-layer heads.
    pub decoder: DeformableDecoder<B>,
    /// Denoising instance builder.
    pub denoising: Option<DenoisingInstances<B>>,
    /// ExpertTrack Memory.
    pub memory: Option<ExpertTrackMemory<B>>,
    #[module(skip)]
    flexitrack: FlexiTrackInstances,
    use_flexitrack: bool,
    input_size: [usize; 2],
    d_model: usize,
}

/// One frame's input.
#[derive(Debug, Clone)]
pub struct FrameInput<B: Backend> {
    /// The normalised image, `[1, 3, H, W]` with `[H, W]` the configured input size.
    pub image: Tensor<B, 4>,
    /// FlexiTrack instances of the live tracklets ([`OmniTrack::track_queries`]).
    pub tracks: Option<TrackQueries<B>>,
    /// Denoising instances (training only, [`OmniTrack::denoising_queries`]).
    pub denoising: Option<DenoisingQueries<B>>,
}

/// One frame's output: per-layer predictions of all queries, in [`QueryLayout`] order.
#[derive(Debug, Clone)]
pub struct FrameOutput<B: Backend> {
    /// Class logits and boxes of every decoder layer, `[1, Q, C]` and `[1, Q, 4]`.
    pub layers: Vec<LayerPrediction<B>>,
    /// The last layer's query embeddings, `[1, Q, d]` (what the memory stores).
    pub hidden: Tensor<B, 3>,
    /// Where each kind of instance is.
    pub layout: QueryLayout,
    /// Dense encoder proposals (with query selection).
    pub proposals: Option<Proposals<B>>,
}

impl<B: Backend> FrameOutput<B> {
    /// The last decoder layer's prediction.
    pub fn last(&self) -> &LayerPrediction<B> {
        // `init` rejects decoders without layers.
        &self.layers[self.layers.len() - 1]
    }
}

impl<B: Backend> OmniTrack<B> {
    /// The configured input `[height, width]`.
    pub fn input_size(&self) -> [usize; 2] {
        self.input_size
    }

    /// Width of the query embeddings (d_model).
    pub fn hidden_dim(&self) -> usize {
        self.d_model
    }

    /// The network for inference with the backbone's BatchNorms folded into its convolutions
    /// ([`ResNet::fold_batchnorm`]); the same function, fewer passes per frame.
    pub fn fold_batchnorm(mut self) -> Self {
        self.backbone = self.backbone.fold_batchnorm();
        self
    }

    /// The network for inference with every frame normalised by its own statistics
    /// ([`ResNet::with_frame_statistics`]), as batch-1 training normalised it.
    pub fn with_frame_statistics(mut self) -> Self {
        self.backbone = self.backbone.with_frame_statistics();
        self
    }

    /// Whether FlexiTrack instances are fed back (the ablation switch).
    pub fn uses_flexitrack(&self) -> bool {
        self.use_flexitrack
    }

    /// FlexiTrack instances from tracklet contents and last boxes; noise only in training,
    /// fixed by the seed `noise` ([`FlexiTrackInstances::forward`]).
    ///
    /// # Shapes
    /// - `content`: `[N, d]`, `anchors`: `[N, 4]` normalised cxcywh
    pub fn track_queries(
        &self,
        content: Tensor<B, 2>,
        anchors: Tensor<B, 2>,
        noise: Option<u64>,
    ) -> TrackQueries<B> {
        self.flexitrack.forward(content, anchors, noise)
    }

    /// Denoising instances from the frame's ground truth, when denoising is on and the frame has
    /// objects; their noise is fixed by `seed` ([`DenoisingInstances::build`]).
    ///
    /// # Shapes
    /// - `boxes`: `[M, 4]` normalised cxcywh; `labels`: `M` class indices
    pub fn denoising_queries(
        &self,
        boxes: Tensor<B, 2>,
        labels: &[usize],
        seed: u64,
    ) -> Option<DenoisingQueries<B>> {
        self.denoising.as_ref()?.build(boxes, labels, seed)
    }
}

impl<B: TrackerBackend> OmniTrack<B> {
    /// Runs the network on one frame.
    pub fn forward(&self, input: FrameInput<B>) -> Result<FrameOutput<B>, ModelError> {
        self.check_image(&input.image)?;
        let levels = self.levels(input.image);
        let memory = self.encoder.forward(levels)?;
        let (content, anchors, proposals) = self.learnable_instances(&memory);
        let learnable = content.dims()[1];
        let flexi = input.tracks.as_ref().map_or(0, |t| t.content.dims()[1]);
        let layout = DenoisingInstances::layout(input.denoising.as_ref(), flexi, learnable);
        let mut contents = Vec::with_capacity(3);
        let mut boxes = Vec::with_capacity(3);
        if let Some(t) = input.tracks {
            contents.push(t.content);
            boxes.push(t.anchors);
        }
        contents.push(content);
        boxes.push(anchors);
        if let Some(dn) = input.denoising {
            contents.push(dn.content);
            boxes.push(dn.anchors);
        }
        let mask = layout.attention_mask(&memory.tokens.device());
        let decoded = self.decoder.forward(
            Tensor::cat(contents, 1),
            Tensor::cat(boxes, 1),
            &memory,
            mask,
        )?;
        Ok(FrameOutput {
            layers: decoded.layers,
            hidden: decoded.hidden,
            layout,
            proposals,
        })
    }

    /// Backbone, DynamicSSM blocks and the input projections.
    fn levels(&self, image: Tensor<B, 4>) -> Vec<Tensor<B, 4>> {
        let f = self.backbone.forward(image);
        let blocks = [&self.dssm_s3, &self.dssm, &self.dssm_s5];
        apply_placed(blocks, [f.s3, f.s4, f.s5])
            .into_iter()
            .zip(&self.input_proj)
            .map(|(f, proj)| proj.forward(f))
            .collect()
    }

    fn learnable_instances(
        &self,
        memory: &crate::transformer::EncoderMemory<B>,
    ) -> (Tensor<B, 3>, Tensor<B, 3>, Option<Proposals<B>>) {
        match &self.learnable {
            LearnableSource::Selected(selection) => {
                let picked = selection.forward(memory.tokens.clone(), memory.shapes.sizes());
                (picked.content, picked.anchors, Some(picked.proposals))
            }
            LearnableSource::Learned(learned) => {
                let (content, anchors) = learned.forward();
                (content, anchors, None)
            }
        }
    }

    fn check_image(&self, image: &Tensor<B, 4>) -> Result<(), ModelError> {
        let [b, c, h, w] = image.dims();
        if b != 1 || c != 3 || [h, w] != self.input_size {
            return Err(ModelError::InvalidInput(format!(
                "image is {:?}, expected [1, 3, {}, {}]",
                image.dims(),
                self.input_size[0],
                self.input_size[1]
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::feedback::{FeedbackEntry, TrackFeedback};
    use crate::preset::Preset;
    use crate::testing::{TestAutodiff, assert_every_param_has_grad, copy_weights, jitter_params};
    use burn::backend::{Flex, NdArray};
    use burn::tensor::{Distribution, Tolerance};

    /// Inputs of the tiny preset: an image, three tracklets and two ground-truth boxes.
    struct Inputs {
        image: Vec<f32>,
        content: Vec<f32>,
        anchors: Vec<f32>,
        gt: Vec<f32>,
    }

    /// Drawn from a local generator, not Burn's process-wide one, so tests running in parallel
    /// cannot change them between two calls with the same seed.
    fn inputs(seed: u64) -> Inputs {
        let config = Preset::Tiny.config();
        let [h, w] = config.input_size;
        let values = |seed, count| -> Vec<f32> {
            crate::ops::selective_scan::tests_support::uniform(seed, count, -1.7, 1.7)
                .into_iter()
                .map(|v| v as f32)
                .collect()
        };
        Inputs {
            image: values(seed, 3 * h * w),
            content: values(seed + 1, 3 * config.d_model),
            anchors: vec![
                0.2, 0.5, 0.05, 0.4, 0.6, 0.4, 0.1, 0.5, 0.95, 0.5, 0.05, 0.3,
            ],
            gt: vec![0.3, 0.5, 0.06, 0.4, 0.7, 0.45, 0.08, 0.5],
        }
    }

    fn frame<B: TrackerBackend>(
        model: &OmniTrack<B>,
        x: &Inputs,
        denoising: bool,
    ) -> FrameInput<B> {
        let device = model.backbone.conv1.weight.val().device();
        let [h, w] = model.input_size();
        let d = model.hidden_dim();
        let t2 = |v: &[f32], rows: usize, cols: usize| {
            Tensor::<B, 2>::from_data(TensorData::new(v.to_vec(), [rows, cols]), &device)
        };
        FrameInput {
            image: Tensor::from_data(TensorData::new(x.image.clone(), [1, 3, h, w]), &device),
            tracks: Some(model.track_queries(t2(&x.content, 3, d), t2(&x.anchors, 3, 4), None)),
            denoising: denoising
                .then(|| model.denoising_queries(t2(&x.gt, 2, 4), &[0, 0], 7))
                .flatten(),
        }
    }

    fn tiny<B: TrackerBackend>() -> OmniTrack<B> {
        Preset::Tiny
            .config()
            .init::<B>(&Default::default())
            .unwrap()
    }

    #[test]
    fn every_preset_builds_a_consistent_config() {
        for preset in Preset::ALL {
            let config = preset.config();
            assert!(
                config.validate().is_ok(),
                "{preset}: {:?}",
                config.validate()
            );
            assert_eq!(preset.name().parse::<Preset>().unwrap(), preset);
        }
        assert!("huge".parse::<Preset>().is_err());
    }

    #[test]
    fn tiny_forward_shapes_with_every_kind_of_instance() {
        let model = tiny::<NdArray>();
        let out = model.forward(frame(&model, &inputs(1), true)).unwrap();
        let layout = out.layout;
        assert_eq!((layout.flexi, layout.learnable), (3, 8));
        assert_eq!(layout.dn_group_size, 2);
        assert_eq!(out.layers.len(), 2);
        let q = layout.len();
        for layer in &out.layers {
            assert_eq!(layer.logits.dims(), [1, q, 1]);
            assert_eq!(layer.boxes.dims(), [1, q, 4]);
            let (lo, hi) = (
                layer.boxes.clone().min().into_scalar(),
                layer.boxes.clone().max().into_scalar(),
            );
            assert!(lo > 0.0 && hi < 1.0);
        }
        assert_eq!(out.hidden.dims(), [1, q, 16]);
        // 32×128 input: S3 4×16, S4 2×8, S5 1×4 tokens.
        assert_eq!(out.proposals.unwrap().logits.dims(), [1, 64 + 16 + 4, 1]);
    }

    #[test]
    fn small_and_paper_presets_accept_their_input_size() {
        for preset in [Preset::Small, Preset::Paper] {
            let config = preset.config();
            let [h, w] = config.input_size;
            assert!(h % 32 == 0 && w % 32 == 0);
            assert_eq!(config.dssm.channels, config.backbone.out_channels()[1]);
        }
    }

    #[test]
    fn a_configuration_written_without_the_placement_puts_the_block_on_s4() {
        let compact = |c: &OmniTrackConfig| c.to_string().split_whitespace().collect::<String>();
        let json = compact(&Preset::Tiny.config());
        let old = json.replace(r#""dssm_at":null,"#, "");
        assert_ne!(old, json, "the field must be in the written configuration");
        let config = OmniTrackConfig::load_binary(old.as_bytes()).unwrap();
        assert_eq!(config.dssm_levels(), DssmLevels::S4);
        let model = config.init::<NdArray>(&Default::default()).unwrap();
        assert!(model.dssm.is_some() && model.dssm_s3.is_none() && model.dssm_s5.is_none());
        // Chosen explicitly, S4 only is written as before, so the two compare equal.
        let explicit = Preset::Tiny.config().with_dssm_levels(DssmLevels::S4);
        assert_eq!(compact(&explicit), json);
    }

    #[test]
    fn blocks_on_s3_and_s5_take_their_level_width_and_run() {
        let levels = "s3,s5".parse().unwrap();
        let mut config = Preset::Tiny.config().with_dssm_levels(levels);
        config.dssm.dconv = false;
        let model = config.init::<NdArray>(&Default::default()).unwrap();
        assert!(model.dssm.is_none());
        let [c3, _, c5] = config.backbone.out_channels();
        let width = |b: &Option<DynamicSsm<NdArray>>| {
            b.as_ref()
                .and_then(|b| b.fusion.as_ref())
                .map(|f| f.residual.conv.weight.dims()[0])
        };
        assert_eq!(
            (width(&model.dssm_s3), width(&model.dssm_s5)),
            (Some(c3), Some(c5))
        );
        assert!(
            model
                .dssm_s3
                .as_ref()
                .is_some_and(|b| b.refinement.is_none())
        );
        let out = model.forward(frame(&model, &inputs(1), false)).unwrap();
        assert_eq!(out.hidden.dims()[2], config.d_model);
    }

    #[test]
    fn an_input_size_off_the_backbone_stride_is_refused() {
        assert!(check_input_size([32, 128]).is_ok());
        for size in [[0, 128], [48, 128], [32, 100]] {
            let err = check_input_size(size).unwrap_err();
            assert!(err.to_string().contains("multiples of 32"), "{err}");
            let mut config = Preset::Tiny.config();
            config.input_size = size;
            assert!(config.validate().is_err());
        }
    }

    #[test]
    fn a_wrong_image_size_is_an_error() {
        let model = tiny::<NdArray>();
        let mut input = frame(&model, &inputs(1), false);
        input.image = Tensor::zeros([1, 3, 32, 64], &Default::default());
        assert!(matches!(
            model.forward(input),
            Err(ModelError::InvalidInput(_))
        ));
    }

    /// The learnable and FlexiTrack part of the last layer: logits, boxes, embeddings.
    fn matching_part(out: &FrameOutput<NdArray>) -> [Tensor<NdArray, 3>; 3] {
        let n = out.layout.flexi + out.layout.learnable;
        let last = out.last();
        [last.logits.clone(), last.boxes.clone(), out.hidden.clone()].map(|t| t.narrow(1, 0, n))
    }

    #[test]
    fn denoising_instances_do_not_leak_into_the_other_instances() {
        let model = tiny::<NdArray>();
        let x = inputs(2);
        let plain = model.forward(frame(&model, &x, false)).unwrap();
        let with_dn = model.forward(frame(&model, &x, true)).unwrap();
        let mut moved = inputs(2);
        moved.gt = vec![0.1, 0.3, 0.02, 0.2, 0.5, 0.6, 0.2, 0.6];
        let with_other_dn = model.forward(frame(&model, &moved, true)).unwrap();
        for (a, b) in matching_part(&plain)
            .into_iter()
            .zip(matching_part(&with_dn))
        {
            a.into_data()
                .assert_approx_eq::<f32>(&b.into_data(), Tolerance::absolute(1e-6));
        }
        for (a, b) in matching_part(&with_dn)
            .into_iter()
            .zip(matching_part(&with_other_dn))
        {
            a.into_data()
                .assert_approx_eq::<f32>(&b.into_data(), Tolerance::absolute(1e-6));
        }
        // Control: without the mask the same denoising inputs do change the other outputs.
        let input = frame(&model, &x, true);
        let levels = model.levels(input.image.clone());
        let memory = model.encoder.forward(levels).unwrap();
        let (content, anchors, _) = model.learnable_instances(&memory);
        let tracks = input.tracks.clone().unwrap();
        let dn = input.denoising.clone().unwrap();
        let unmasked = model
            .decoder
            .forward(
                Tensor::cat(vec![tracks.content, content, dn.content], 1),
                Tensor::cat(vec![tracks.anchors, anchors, dn.anchors], 1),
                &memory,
                None,
            )
            .unwrap();
        let n = with_dn.layout.flexi + with_dn.layout.learnable;
        let diff = (unmasked.hidden.narrow(1, 0, n) - with_dn.hidden.clone().narrow(1, 0, n))
            .abs()
            .max()
            .into_scalar();
        assert!(
            diff > 1e-4,
            "the unmasked decoder should see the denoising queries ({diff})"
        );
    }

    #[test]
    fn every_parameter_of_the_tiny_preset_gets_a_gradient() {
        let device = Default::default();
        TestAutodiff::seed(&device, 4);
        let model = jitter_params(tiny::<TestAutodiff>(), 0.02);
        let x = inputs(3);
        let mut input = frame(&model, &x, true);
        // The FlexiTrack contents come through the ExpertTrack Memory, as in training, with an
        // earlier frame in the banks (a bank of identical entries gives its router and selector
        // uniform weights, which pass no gradient to their projections).
        let entries: Vec<FeedbackEntry> = (1..=3)
            .map(|id| FeedbackEntry {
                id,
                observed: true,
                confidence: 0.9,
            })
            .collect();
        let mut feedback = TrackFeedback::default();
        let earlier =
            Tensor::<TestAutodiff, 2>::random([3, 16], Distribution::Normal(0.0, 1.0), &device);
        feedback
            .next_contents(model.memory.as_ref(), &entries, earlier, 0)
            .unwrap();
        let embeddings = Tensor::<TestAutodiff, 2>::from_data(
            TensorData::new(x.content.clone(), [3, 16]),
            &device,
        );
        let content = feedback
            .next_contents(model.memory.as_ref(), &entries, embeddings, 1)
            .unwrap();
        let anchors = Tensor::from_data(TensorData::new(x.anchors.clone(), [3, 4]), &device);
        input.tracks = Some(model.track_queries(content, anchors, Some(5)));
        let out = model.forward(input).unwrap();
        let weighted = |t: Tensor<TestAutodiff, 3>| {
            let w = Tensor::random(t.dims(), Distribution::Normal(0.0, 1.0), &device);
            (t * w).sum()
        };
        let mut loss = weighted(out.hidden.clone());
        for layer in &out.layers {
            loss = loss + weighted(layer.logits.clone()) + weighted(layer.boxes.clone());
        }
        let p = out.proposals.unwrap();
        loss = loss + weighted(p.logits) + weighted(p.boxes);
        let grads = loss.backward();
        let checked = assert_every_param_has_grad(&model, &grads);
        assert!(checked > 100, "{checked} parameter tensors checked");
    }

    /// Runs the tiny preset with the same weights and inputs on NdArray and on `B`.
    fn assert_backend_matches_ndarray<B: TrackerBackend>(seed: u64, tolerance: f64) {
        let reference = tiny::<NdArray>();
        let mut other = tiny::<B>();
        copy_weights::<NdArray, B, _, _>(&reference, &mut other);
        let x = inputs(seed);
        let a = reference.forward(frame(&reference, &x, false)).unwrap();
        let b = other.forward(frame(&other, &x, false)).unwrap();
        let pairs = [
            (
                a.last().logits.clone().into_data(),
                b.last().logits.clone().into_data(),
            ),
            (
                a.last().boxes.clone().into_data(),
                b.last().boxes.clone().into_data(),
            ),
            (a.hidden.clone().into_data(), b.hidden.clone().into_data()),
        ];
        for (x, y) in pairs {
            x.assert_approx_eq::<f32>(&y, Tolerance::absolute(tolerance));
        }
    }

    #[test]
    fn flex_matches_ndarray_on_the_tiny_preset() {
        assert_backend_matches_ndarray::<Flex>(5, 1e-4);
    }

    #[cfg(feature = "wgpu")]
    #[test]
    fn wgpu_matches_ndarray_on_the_tiny_preset() {
        assert_backend_matches_ndarray::<burn::backend::Wgpu>(6, 1e-3);
    }
}
