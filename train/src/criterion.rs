//! The training loss of one frame (docs/architecture.md, "One frame"): per decoder layer, the
//! learnable instances are Hungarian-matched to all ground truth, each FlexiTrack instance is
//! supervised by the object with its identity (background once the object is gone) and each
//! denoising instance by the object it was made from; the encoder's dense proposals get a
//! one-to-many matched loss. All terms are focal + L1 + GIoU, normalised by their number of targets
//! and summed over layers.

use burn::prelude::*;
use burn::tensor::activation::sigmoid;
use omnitrack_model::FrameOutput;
use omnitrack_model::QueryLayout;
use omnitrack_model::host;
use serde::{Deserialize, Serialize};

use crate::Result;
use crate::loss::{DetrLossConfig, LayerTargets, LossTerms, LossValues, layer_loss};
use crate::matcher::{GroundTruth, HungarianMatcherConfig, Predictions};
use crate::targets::{FrameTargets, TrackKey};

/// Weights and matching of the frame loss.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CriterionConfig {
    /// Matching cost.
    pub matcher: HungarianMatcherConfig,
    /// Loss weights.
    pub loss: DetrLossConfig,
    /// Encoder proposals matched to each object (one-to-many, H-DETR style).
    pub proposal_k: usize,
    /// Weight of the proposal loss.
    pub proposal_weight: f64,
}

impl Default for CriterionConfig {
    fn default() -> Self {
        Self {
            matcher: HungarianMatcherConfig::default(),
            loss: DetrLossConfig::default(),
            proposal_k: 4,
            proposal_weight: 1.0,
        }
    }
}

/// What a tracked object carries to the next frame: the query that represents it now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Carried {
    /// The object's identity.
    pub key: TrackKey,
    /// Query index in the frame's output (a FlexiTrack instance if the object was tracked,
    /// otherwise the learnable instance matched to it in the last layer).
    pub query: usize,
}

/// One frame's loss and the assignment the feedback loop continues from.
#[derive(Debug, Clone)]
pub(crate) struct FrameLoss<B: Backend> {
    /// The weighted total, `[1]`.
    pub total: Tensor<B, 1>,
    /// Unweighted terms of the learnable + FlexiTrack instances, summed over layers.
    pub matched: LossValues,
    /// Unweighted terms of the denoising instances, summed over layers (zero without).
    pub denoising: LossValues,
    /// Unweighted terms of the encoder proposals (zero without query selection).
    pub proposals: LossValues,
    /// Objects of the frame and the queries that represent them (last layer).
    pub carried: Vec<Carried>,
}

/// Parts of one frame's supervision.
struct Parts<B: Backend> {
    matched: Vec<LossTerms<B>>,
    denoising: Vec<LossTerms<B>>,
    carried: Vec<Carried>,
}

impl CriterionConfig {
    /// The loss of `output` against `targets`; `tracks[i]` is the identity FlexiTrack instance
    /// `i` follows.
    pub(crate) fn frame_loss<B: Backend>(
        &self,
        output: &FrameOutput<B>,
        targets: &FrameTargets,
        tracks: &[TrackKey],
    ) -> Result<FrameLoss<B>> {
        let parts = self.layer_terms(output, targets, tracks)?;
        let proposals = self.proposal_terms(output, targets)?;
        let matched = LossTerms::sum_layers(parts.matched);
        let denoising = LossTerms::sum_layers(parts.denoising);
        let device = output.hidden.device();
        let mut total = Tensor::<B, 1>::zeros([1], &device);
        for terms in [&matched, &denoising].into_iter().flatten() {
            total = total + terms.total(&self.loss);
        }
        if let Some(p) = &proposals {
            total = total + p.total(&self.loss) * self.proposal_weight;
        }
        Ok(FrameLoss {
            total,
            matched: values(&matched),
            denoising: values(&denoising),
            proposals: values(&proposals),
            carried: parts.carried,
        })
    }

    fn layer_terms<B: Backend>(
        &self,
        output: &FrameOutput<B>,
        targets: &FrameTargets,
        tracks: &[TrackKey],
    ) -> Result<Parts<B>> {
        let layout = output.layout;
        let track_pairs: Vec<(usize, usize)> = tracks
            .iter()
            .enumerate()
            .filter_map(|(q, &key)| targets.index_of(key).map(|g| (q, g)))
            .collect();
        let dn_pairs = denoising_pairs(&layout, targets.len());
        let mut parts = Parts {
            matched: vec![],
            denoising: vec![],
            carried: vec![],
        };
        let last = output.layers.len().saturating_sub(1);
        for (l, layer) in output.layers.iter().enumerate() {
            let logits: Tensor<B, 2> = layer.logits.clone().squeeze_dim(0);
            let boxes: Tensor<B, 2> = layer.boxes.clone().squeeze_dim(0);
            let learn = layout.learnable_range();
            let learn_pairs = self.hungarian(
                logits.clone().slice([learn.clone()]),
                boxes.clone().slice([learn.clone()]),
                targets,
                1,
            )?;
            let mut pairs: Vec<(usize, usize)> = learn_pairs
                .iter()
                .map(|&(q, g)| (q + learn.start, g))
                .collect();
            let flexi = layout.flexi_range();
            let tracked = self.part_loss(
                &logits,
                &boxes,
                flexi,
                &track_pairs,
                targets,
                track_pairs.len(),
            )?;
            let learned = self.part_loss(
                &logits,
                &boxes,
                learn.clone(),
                &learn_pairs,
                targets,
                targets.len(),
            )?;
            parts.matched.push(tracked + learned);
            if layout.dn_groups > 0 {
                let dn = layout.denoising_range();
                parts.denoising.push(self.part_loss(
                    &logits,
                    &boxes,
                    dn,
                    &dn_pairs,
                    targets,
                    dn_pairs.len(),
                )?);
            }
            if l == last {
                pairs.extend(track_pairs.iter().copied());
                parts.carried = carried(targets, &track_pairs, &pairs);
            }
        }
        Ok(parts)
    }

    /// One part (a query range) of one layer, with `(local query, gt)` pairs.
    fn part_loss<B: Backend>(
        &self,
        logits: &Tensor<B, 2>,
        boxes: &Tensor<B, 2>,
        range: std::ops::Range<usize>,
        pairs: &[(usize, usize)],
        targets: &FrameTargets,
        num_targets: usize,
    ) -> Result<LossTerms<B>> {
        let layer_targets = LayerTargets {
            boxes: &targets.boxes,
            labels: &targets.labels,
            matches: pairs,
            num_targets,
        };
        if range.is_empty() {
            let zero = Tensor::<B, 1>::zeros([1], &logits.device());
            return Ok(LossTerms {
                class: zero.clone(),
                bbox: zero.clone(),
                giou: zero,
            });
        }
        layer_loss(
            &self.loss,
            logits.clone().slice([range.clone()]),
            boxes.clone().slice([range]),
            layer_targets,
        )
    }

    fn proposal_terms<B: Backend>(
        &self,
        output: &FrameOutput<B>,
        targets: &FrameTargets,
    ) -> Result<Option<LossTerms<B>>> {
        let Some(p) = &output.proposals else {
            return Ok(None);
        };
        let logits: Tensor<B, 2> = p.logits.clone().squeeze_dim(0);
        let boxes: Tensor<B, 2> = p.boxes.clone().squeeze_dim(0);
        let pairs = self.hungarian(logits.clone(), boxes.clone(), targets, self.proposal_k)?;
        let layer_targets = LayerTargets {
            boxes: &targets.boxes,
            labels: &targets.labels,
            matches: &pairs,
            num_targets: pairs.len(),
        };
        layer_loss(&self.loss, logits, boxes, layer_targets).map(Some)
    }

    /// `(local query, gt)` pairs of a one-to-`k` matching on host copies of the predictions.
    fn hungarian<B: Backend>(
        &self,
        logits: Tensor<B, 2>,
        boxes: Tensor<B, 2>,
        targets: &FrameTargets,
        k: usize,
    ) -> Result<Vec<(usize, usize)>> {
        if targets.is_empty() || logits.dims()[0] == 0 {
            return Ok(vec![]);
        }
        let logits = host::values(logits);
        let boxes: Vec<[f32; 4]> = host::values(boxes)
            .chunks_exact(4)
            .map(|c| [c[0], c[1], c[2], c[3]])
            .collect();
        let pred = Predictions {
            logits: &logits,
            boxes: &boxes,
        };
        let gt = GroundTruth {
            boxes: &targets.boxes,
            labels: &targets.labels,
        };
        self.matcher.match_one_to_many(pred, gt, k)
    }
}

/// Positive denoising copies and the objects they were made from, local to the denoising range.
fn denoising_pairs(layout: &QueryLayout, objects: usize) -> Vec<(usize, usize)> {
    if layout.dn_groups == 0 {
        return vec![];
    }
    let start = layout.denoising_range().start;
    (0..layout.dn_groups)
        .flat_map(|g| (0..objects.min(layout.dn_group_size)).map(move |j| (g, j)))
        .map(|(g, j)| (layout.dn_positive(g, j) - start, j))
        .collect()
}

/// Each object with the query that represents it: its FlexiTrack instance when tracked, else
/// its matched learnable instance.
fn carried(
    targets: &FrameTargets,
    track_pairs: &[(usize, usize)],
    all: &[(usize, usize)],
) -> Vec<Carried> {
    (0..targets.len())
        .filter_map(|g| {
            let tracked = track_pairs.iter().find(|p| p.1 == g);
            let query = tracked
                .or_else(|| all.iter().find(|p| p.1 == g))
                .map(|p| p.0)?;
            Some(Carried {
                key: targets.keys[g],
                query,
            })
        })
        .collect()
}

fn values<B: Backend>(terms: &Option<LossTerms<B>>) -> LossValues {
    terms.as_ref().map_or(
        LossValues {
            class: 0.0,
            bbox: 0.0,
            giou: 0.0,
        },
        |t| t.values(),
    )
}

/// Scores of the last layer, `[Q]` (sigmoid of the best class).
pub(crate) fn last_scores<B: Backend>(output: &FrameOutput<B>) -> Tensor<B, 1> {
    let [_, q, _] = output.last().logits.dims();
    sigmoid(output.last().logits.clone().max_dim(2)).reshape([q])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn denoising_pairs_point_at_positive_copies() {
        let layout = QueryLayout {
            flexi: 1,
            learnable: 2,
            dn_groups: 2,
            dn_group_size: 3,
        };
        let pairs = denoising_pairs(&layout, 3);
        assert_eq!(pairs, vec![(0, 0), (1, 1), (2, 2), (6, 0), (7, 1), (8, 2)]);
    }

    #[test]
    fn tracked_objects_stay_with_their_flexitrack_instance() {
        let key = |id| TrackKey { id, clone: false };
        let targets = FrameTargets {
            boxes: vec![[0.5; 4]; 3],
            labels: vec![0; 3],
            keys: vec![key(1), key(2), key(3)],
        };
        // Object 0 is tracked by query 0 and also matched by learnable query 4; object 2 only
        // by learnable query 5; object 1 by nothing.
        let track_pairs = [(0, 0)];
        let all = [(4, 0), (5, 2), (0, 0)];
        let c = carried(&targets, &track_pairs, &all);
        assert_eq!(
            c,
            vec![
                Carried {
                    key: key(1),
                    query: 0
                },
                Carried {
                    key: key(3),
                    query: 5
                }
            ]
        );
    }
}
