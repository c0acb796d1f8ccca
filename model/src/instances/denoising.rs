//! Denoising instances (DN-DETR / DINO contrastive denoising): noised copies of the frame's ground
//! truth, fed to the decoder in training only, so every layer learns to reconstruct boxes from
//! the first step without waiting for the Hungarian matching to settle.

use burn::nn::{Embedding, EmbeddingConfig};
use burn::prelude::*;
use omnitrack_data::rng::Rng;

use super::layout::QueryLayout;
use super::noise::host_noise;
use crate::boxes::{cxcywh_to_xyxy, xyxy_to_cxcywh};

/// Configuration of [`DenoisingInstances`].
#[derive(Config, Debug)]
pub struct DenoisingConfig {
    /// Embedding dimension.
    pub d_model: usize,
    /// Number of object classes.
    #[config(default = 1)]
    pub num_classes: usize,
    /// Budget of denoising queries per frame; groups = budget / (2 · objects), at least one.
    #[config(default = 100)]
    pub max_queries: usize,
    /// Upper bound on the number of groups.
    #[config(default = 5)]
    pub max_groups: usize,
    /// Box noise λ: each corner moves by up to λ·(w/2, h/2) (positives) or between λ and 2λ of
    /// it (negatives).
    #[config(default = 1.0)]
    pub box_noise_scale: f64,
    /// Probability scale of replacing a label by a random class (half of it flips).
    #[config(default = 0.5)]
    pub label_noise_ratio: f64,
}

impl DenoisingConfig {
    /// Builds the label embedding that gives each denoising query its content.
    pub fn init<B: Backend>(&self, device: &B::Device) -> DenoisingInstances<B> {
        DenoisingInstances {
            label_embed: EmbeddingConfig::new(self.num_classes.max(1), self.d_model).init(device),
            num_classes: self.num_classes.max(1),
            max_queries: self.max_queries,
            max_groups: self.max_groups.max(1),
            box_noise_scale: self.box_noise_scale,
            label_noise_ratio: self.label_noise_ratio,
        }
    }
}

/// Builds the denoising part of the decoder's queries from ground truth.
#[derive(Module, Debug)]
pub struct DenoisingInstances<B: Backend> {
    label_embed: Embedding<B>,
    num_classes: usize,
    max_queries: usize,
    max_groups: usize,
    box_noise_scale: f64,
    label_noise_ratio: f64,
}

/// The denoising queries of one frame.
#[derive(Debug, Clone)]
pub struct DenoisingQueries<B: Backend> {
    /// Content vectors, `[1, 2·G·M, d]`.
    pub content: Tensor<B, 3>,
    /// Noised anchor boxes, normalised cxcywh, `[1, 2·G·M, 4]`.
    pub anchors: Tensor<B, 3>,
    /// Number of groups G.
    pub groups: usize,
    /// Ground-truth objects M per group.
    pub group_size: usize,
}

impl<B: Backend> DenoisingInstances<B> {
    /// Number of groups for a frame with `objects` ground-truth boxes.
    pub(crate) fn groups_for(&self, objects: usize) -> usize {
        (self.max_queries / (2 * objects.max(1))).clamp(1, self.max_groups)
    }

    /// Noised copies of the ground truth: group g holds M positives (noise < λ) then M negatives
    /// (λ ≤ noise < 2λ, to be classified as background). `None` when the frame has no object.
    ///
    /// The noise is drawn on the host from `seed` alone (`noise.rs` says why).
    ///
    /// # Shapes
    /// - `boxes`: `[M, 4]` normalised cxcywh; `labels`: `M` class indices
    pub fn build(
        &self,
        boxes: Tensor<B, 2>,
        labels: &[usize],
        seed: u64,
    ) -> Option<DenoisingQueries<B>> {
        let [m, _] = boxes.dims();
        if m == 0 {
            return None;
        }
        let groups = self.groups_for(m);
        let device = boxes.device();
        let mut rng = Rng::new(seed);
        let anchors = self.noised_boxes(boxes, groups, &mut rng);
        let labels = self.noised_labels(labels, groups, &mut rng, &device);
        Some(DenoisingQueries {
            content: self.label_embed.forward(labels),
            anchors: anchors.reshape([1, 2 * groups * m, 4]),
            groups,
            group_size: m,
        })
    }

    /// The layout of the decoder queries once these denoising queries follow `flexi` FlexiTrack
    /// and `learnable` learnable instances.
    pub fn layout(
        queries: Option<&DenoisingQueries<B>>,
        flexi: usize,
        learnable: usize,
    ) -> QueryLayout {
        QueryLayout {
            flexi,
            learnable,
            dn_groups: queries.map_or(0, |q| q.groups),
            dn_group_size: queries.map_or(0, |q| q.group_size),
        }
    }

    /// `[G, 2, M, 4]` noised boxes (index 1: 0 positive, 1 negative).
    fn noised_boxes(&self, boxes: Tensor<B, 2>, groups: usize, rng: &mut Rng) -> Tensor<B, 4> {
        let [m, _] = boxes.dims();
        let device = boxes.device();
        let base = boxes
            .reshape([1, 1, m, 4])
            .repeat_dim(0, groups)
            .repeat_dim(1, 2);
        let half_wh = base.clone().narrow(3, 2, 2).repeat_dim(3, 2) * 0.5;
        let shape = [groups, 2, m, 4];
        let sign = host_noise::<B, 4>(shape, &device, || rng.sign());
        let negative = Tensor::<B, 1>::from_floats([0.0, 1.0], &device).reshape([1, 2, 1, 1]);
        let magnitude = host_noise::<B, 4>(shape, &device, || rng.unit()) + negative;
        let shift = sign * magnitude * half_wh * self.box_noise_scale;
        let xyxy = (cxcywh_to_xyxy(base) + shift).clamp(0.0, 1.0);
        let cxcywh = xyxy_to_cxcywh(xyxy);
        // A box squeezed to nothing by the clamp still needs a positive size to be a valid anchor.
        let centre = cxcywh.clone().narrow(3, 0, 2);
        let size = cxcywh.narrow(3, 2, 2).clamp_min(1e-3);
        Tensor::cat(vec![centre, size], 3)
    }

    /// `[1, 2·G·M]` labels, a fraction replaced by random classes.
    fn noised_labels(
        &self,
        labels: &[usize],
        groups: usize,
        rng: &mut Rng,
        device: &B::Device,
    ) -> Tensor<B, 2, Int> {
        let m = labels.len();
        let n = 2 * groups * m;
        let flips = self.num_classes >= 2 && self.label_noise_ratio > 0.0;
        let values: Vec<i64> = (0..n)
            .map(|k| {
                if flips && rng.chance(self.label_noise_ratio * 0.5) {
                    rng.below(self.num_classes) as i64
                } else {
                    labels[k % m] as i64
                }
            })
            .collect();
        Tensor::<B, 1, Int>::from_data(TensorData::new(values, [n]), device).reshape([1, n])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;

    fn instances(max_queries: usize) -> DenoisingInstances<NdArray> {
        DenoisingConfig::new(8)
            .with_max_queries(max_queries)
            .init(&Default::default())
    }

    fn gt() -> Tensor<NdArray, 2> {
        Tensor::from_floats(
            [[0.3, 0.5, 0.1, 0.4], [0.8, 0.6, 0.05, 0.2]],
            &Default::default(),
        )
    }

    #[test]
    fn groups_follow_the_budget() {
        let dn = instances(20);
        assert_eq!(dn.groups_for(2), 5);
        assert_eq!(dn.groups_for(4), 2);
        assert_eq!(dn.groups_for(50), 1);
        assert_eq!(dn.groups_for(0), 5);
    }

    #[test]
    fn positives_stay_close_and_negatives_move_further() {
        let dn = instances(400);
        let q = dn.build(gt(), &[0, 0], 7).unwrap();
        assert_eq!((q.groups, q.group_size), (5, 2));
        assert_eq!(q.content.dims(), [1, 20, 8]);
        let anchors = q.anchors.reshape([5, 2, 2, 4]);
        let corners = cxcywh_to_xyxy(anchors);
        let truth = cxcywh_to_xyxy(gt()).reshape([1, 1, 2, 4]);
        let half_wh = gt().narrow(1, 2, 2).repeat_dim(1, 2).reshape([1, 1, 2, 4]) * 0.5;
        // Relative corner displacement: < 1 for positives, in [1, 2) for negatives unless the
        // clamp to the image shortened it.
        let rel = ((corners - truth).abs() / half_wh)
            .into_data()
            .to_vec::<f32>()
            .unwrap();
        for (k, r) in rel.iter().enumerate() {
            let negative = (k / 8) % 2 == 1;
            if negative {
                assert!(*r < 2.0 + 1e-4, "negative moved {r}");
            } else {
                assert!(*r < 1.0 + 1e-4, "positive moved {r}");
            }
        }
        let pos_mean: f32 = rel
            .iter()
            .enumerate()
            .filter(|(k, _)| (k / 8) % 2 == 0)
            .map(|(_, r)| r)
            .sum::<f32>()
            / 20.0;
        let neg_mean: f32 = rel
            .iter()
            .enumerate()
            .filter(|(k, _)| (k / 8) % 2 == 1)
            .map(|(_, r)| r)
            .sum::<f32>()
            / 20.0;
        assert!(
            neg_mean > pos_mean + 0.4,
            "negatives {neg_mean} vs positives {pos_mean}"
        );
    }

    #[test]
    fn no_ground_truth_no_queries() {
        let empty = Tensor::<NdArray, 2>::zeros([0, 4], &Default::default());
        assert!(instances(100).build(empty, &[], 7).is_none());
        let layout = DenoisingInstances::<NdArray>::layout(None, 3, 10);
        assert_eq!(layout.len(), 13);
    }
}
