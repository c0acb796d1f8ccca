//! The multi-scale deformable transformer of the network (docs/architecture.md, "Fig. 3, the
//! pipeline"; Deformable DETR, Zhu et al. 2021, with DAB-DETR box queries, Liu et al. 2022):
//! bilinear sampling with PyTorch `grid_sample` semantics, multi-scale deformable attention, sine
//! position embeddings, a post-norm encoder over the projected S3/S4/S5 levels and a post-norm
//! decoder with per-layer heads and iterative box refinement.
//!
//! The paper gives the transformer no equation of its own (the attention is Deformable DETR's).
//! Fig. 3's boxes:
//! - encoder — [`encoder::DeformableEncoder::forward`], over the levels that the DynamicSSM
//!   block (Fig. 4, "integrated into a standard DAB encoder") has refined;
//! - decoder, fed the concatenated FlexiTrack and learnable instances, giving the proposals
//!   `D^F` and `D^L` — [`decoder::DeformableDecoder::forward`], its layers
//!   [`decoder::DecoderLayer::forward`] with the feed-forward sub-layer [`ffn::FeedForward`],
//!   and after each layer the prediction heads of [`heads`].

pub(crate) mod decoder;
pub(crate) mod deformable_attention;
pub(crate) mod encoder;
pub(crate) mod ffn;
pub(crate) mod heads;
pub(crate) mod position;
pub(crate) mod sampling;

pub(crate) use decoder::{DeformableDecoder, DeformableDecoderConfig};
pub(crate) use encoder::{DeformableEncoder, DeformableEncoderConfig, EncoderMemory};
pub(crate) use heads::LayerPrediction;

/// Errors of the transformer modules: invalid configurations and inputs whose shapes do not
/// match the configuration or each other.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TransformerError {
    /// A configuration that cannot be built.
    #[error("transformer config: {0}")]
    InvalidConfig(String),
    /// A feature level with no pixel.
    #[error("transformer: feature level {level} has the empty size {h}×{w}")]
    EmptyLevel {
        /// Index of the level.
        level: usize,
        /// Its height.
        h: usize,
        /// Its width.
        w: usize,
    },
    /// A number of feature levels different from the configured one.
    #[error("transformer: {actual} feature levels given, the config expects {expected}")]
    LevelCount {
        /// Levels the config expects.
        expected: usize,
        /// Levels given.
        actual: usize,
    },
    /// An input whose shape does not fit.
    #[error("transformer: {input} has shape {actual:?}, expected {expected}")]
    Shape {
        /// Which input.
        input: &'static str,
        /// Its shape.
        actual: Vec<usize>,
        /// What was expected, in words.
        expected: String,
    },
}

/// Checks that `dims` equals `expected` (a `None` entry matches any size).
pub(crate) fn check_shape(
    input: &'static str,
    dims: &[usize],
    expected: &[Option<usize>],
) -> Result<(), TransformerError> {
    let fits = dims.len() == expected.len()
        && dims
            .iter()
            .zip(expected)
            .all(|(d, e)| e.is_none_or(|e| e == *d));
    if fits {
        return Ok(());
    }
    let words: Vec<String> = expected
        .iter()
        .map(|e| e.map_or("_".to_string(), |e| e.to_string()))
        .collect();
    Err(TransformerError::Shape {
        input,
        actual: dims.to_vec(),
        expected: format!("[{}]", words.join(", ")),
    })
}

/// Checks the sizes shared by every deformable module: `d_model` split evenly into `n_heads`
/// heads, and at least one head, level and sampling point.
pub(crate) fn check_attention_sizes(
    d_model: usize,
    n_heads: usize,
    n_levels: usize,
    n_points: usize,
) -> Result<(), TransformerError> {
    if n_heads == 0 || n_levels == 0 || n_points == 0 {
        return Err(TransformerError::InvalidConfig(format!(
            "n_heads {n_heads}, n_levels {n_levels} and n_points {n_points} must all be at least 1"
        )));
    }
    if d_model == 0 || !d_model.is_multiple_of(n_heads) {
        return Err(TransformerError::InvalidConfig(format!(
            "d_model {d_model} cannot be split into {n_heads} heads"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shape_check_names_the_input_and_the_expected_shape() {
        assert!(check_shape("x", &[2, 3], &[Some(2), None]).is_ok());
        let err = check_shape("anchors", &[2, 3, 5], &[Some(2), Some(3), Some(4)]).unwrap_err();
        assert_eq!(
            err.to_string(),
            "transformer: anchors has shape [2, 3, 5], expected [2, 3, 4]"
        );
        assert!(check_shape("x", &[2], &[Some(2), None]).is_err());
    }

    #[test]
    fn attention_sizes_reject_uneven_heads_and_zero_counts() {
        assert!(check_attention_sizes(8, 2, 3, 4).is_ok());
        assert!(check_attention_sizes(10, 4, 3, 4).is_err());
        assert!(check_attention_sizes(8, 0, 3, 4).is_err());
        assert!(check_attention_sizes(8, 2, 0, 4).is_err());
        assert!(check_attention_sizes(8, 2, 3, 0).is_err());
    }
}
