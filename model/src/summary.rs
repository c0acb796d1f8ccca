//! Parameter counts of a network, per part and in total (`model summary`).

use std::fmt;

use burn::module::Module;
use burn::prelude::*;

use crate::omnitrack::{LearnableSource, OmniTrack};

/// Trainable-parameter counts of each part of an [`OmniTrack`] network.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParameterSummary {
    /// `(part, parameters)` in forward order.
    pub parts: Vec<(&'static str, usize)>,
}

impl ParameterSummary {
    /// Counts the parameters of `model`.
    pub fn of<B: Backend>(model: &OmniTrack<B>) -> Self {
        let learnable = match &model.learnable {
            LearnableSource::Selected(s) => s.num_params(),
            LearnableSource::Learned(l) => l.num_params(),
        };
        let parts = vec![
            ("backbone (ResNet)", model.backbone.num_params()),
            (
                "DynamicSSM",
                [&model.dssm_s3, &model.dssm, &model.dssm_s5]
                    .iter()
                    .map(|m| m.as_ref().map_or(0, |m| m.num_params()))
                    .sum(),
            ),
            ("input projections", model.input_proj.num_params()),
            ("encoder", model.encoder.num_params()),
            ("learnable instances", learnable),
            ("decoder + heads", model.decoder.num_params()),
            (
                "denoising instances",
                model.denoising.as_ref().map_or(0, |m| m.num_params()),
            ),
            (
                "ExpertTrack Memory",
                model.memory.as_ref().map_or(0, |m| m.num_params()),
            ),
        ];
        Self { parts }
    }

    /// Sum over all parts.
    pub fn total(&self) -> usize {
        self.parts.iter().map(|(_, n)| n).sum()
    }
}

impl fmt::Display for ParameterSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (name, n) in &self.parts {
            writeln!(f, "{name:<22} {n:>12}  {:>8.3} M", *n as f64 / 1e6)?;
        }
        let total = self.total();
        write!(
            f,
            "{:<22} {total:>12}  {:>8.3} M",
            "total",
            total as f64 / 1e6
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preset::Preset;
    use burn::backend::NdArray;

    #[test]
    fn parts_add_up_to_the_whole_network() {
        let model = Preset::Tiny
            .config()
            .init::<NdArray>(&Default::default())
            .unwrap();
        let summary = ParameterSummary::of(&model);
        assert_eq!(summary.total(), model.num_params());
        assert!(summary.parts.iter().all(|(_, n)| *n > 0));
        assert!(summary.to_string().contains("total"));
    }
}
