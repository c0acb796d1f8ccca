//! The three network presets (docs/architecture.md, "Presets"): `tiny` for tests, `small` for
//! training on a CPU, and `paper`, the configuration of the paper's Sec. 5.1 (ResNet-50, 6 + 6
//! layers, d_model 256, 300 learnable instances, 8 heads, 4 points, d_state 16, expand 2).

use std::fmt;
use std::str::FromStr;

use crate::backbone::{ResNetConfig, ResNetDepth};
use crate::dssm::DynamicSsmConfig;
use crate::error::ModelError;
use crate::instances::{DenoisingConfig, FlexiTrackInstancesConfig};
use crate::memory::ExpertTrackMemoryConfig;
use crate::omnitrack::OmniTrackConfig;
use crate::transformer::{DeformableDecoderConfig, DeformableEncoderConfig};

/// A named network configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    /// A few thousand parameters per block at 32×128: unit and integration tests.
    Tiny,
    /// The CPU default: 128×512 input, ResNet-18 at quarter width, d_model 64, 1 + 3 layers.
    Small,
    /// The paper's network at 480×4160.
    Paper,
}

/// The sizes that differ between presets.
struct Sizes {
    input: [usize; 2],
    depth: ResNetDepth,
    base_width: usize,
    d_state: usize,
    expand: usize,
    d_model: usize,
    heads: usize,
    points: usize,
    enc_layers: usize,
    dec_layers: usize,
    ffn: usize,
    queries: usize,
    dn_queries: usize,
    groups: usize,
}

impl Preset {
    /// All presets, smallest first.
    pub(crate) const ALL: [Preset; 3] = [Preset::Tiny, Preset::Small, Preset::Paper];

    /// The preset's network configuration.
    pub fn config(self) -> OmniTrackConfig {
        let s = self.sizes();
        let backbone = ResNetConfig::new(s.depth).with_base_width(s.base_width);
        let s4 = backbone.out_channels()[1];
        let d = s.d_model;
        OmniTrackConfig::new(
            s.input,
            backbone,
            DynamicSsmConfig::new(s4)
                .with_d_state(s.d_state)
                .with_expand(s.expand),
            d,
            DeformableEncoderConfig::new(d, s.heads, 3, s.points, s.ffn, s.enc_layers),
            DeformableDecoderConfig::new(d, s.heads, 3, s.points, s.ffn, s.dec_layers, 1),
            s.queries,
            DenoisingConfig::new(d).with_max_queries(s.dn_queries),
            FlexiTrackInstancesConfig::new(),
            ExpertTrackMemoryConfig::new(d),
        )
        .with_projection_groups(s.groups)
    }

    fn sizes(self) -> Sizes {
        match self {
            Preset::Tiny => Sizes {
                input: [32, 128],
                depth: ResNetDepth::R18,
                base_width: 4,
                d_state: 4,
                expand: 1,
                d_model: 16,
                heads: 2,
                points: 2,
                enc_layers: 1,
                dec_layers: 2,
                ffn: 32,
                queries: 8,
                dn_queries: 16,
                groups: 4,
            },
            Preset::Small => Sizes {
                input: [128, 512],
                depth: ResNetDepth::R18,
                base_width: 16,
                d_state: 8,
                expand: 1,
                d_model: 64,
                heads: 4,
                points: 4,
                enc_layers: 1,
                dec_layers: 3,
                ffn: 256,
                queries: 40,
                dn_queries: 60,
                groups: 8,
            },
            Preset::Paper => Sizes {
                input: [480, 4160],
                depth: ResNetDepth::R50,
                base_width: 64,
                d_state: 16,
                expand: 2,
                d_model: 256,
                heads: 8,
                points: 4,
                enc_layers: 6,
                dec_layers: 6,
                ffn: 1024,
                queries: 300,
                dn_queries: 100,
                groups: 32,
            },
        }
    }

    /// The preset's name as the command lines spell it.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Tiny => "tiny",
            Preset::Small => "small",
            Preset::Paper => "paper",
        }
    }
}

impl fmt::Display for Preset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Preset {
    type Err = ModelError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Preset::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| ModelError::UnknownPreset(s.to_string()))
    }
}
