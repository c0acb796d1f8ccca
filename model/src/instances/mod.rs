//! The decoder's instances (paper Sec. 3.3): learnable instances for new objects, FlexiTrack
//! instances carrying the live tracklets, denoising instances in training, and the layout and
//! attention mask that combine them.
//!
//! Equations (numbered in order of appearance in the paper's source, Sec. 3 starting at Eq. 1):
//! - Eq. 9, the training noise `X' = X + N_X`, `Y' = Y + N_Y` —
//!   [`flexitrack::FlexiTrackInstances::forward`] with `training` on;
//! - Eq. 10, the set `I_F = {(X'_i, Y'_i)}` of N tracklets — [`flexitrack::TrackQueries`], built
//!   by [`crate::omnitrack::OmniTrack::track_queries`].
//!
//! Fig. 3's boxes:
//! - learnable instances — [`query_selection::QuerySelection::forward`] (the best encoder
//!   tokens), or [`learnable::LearnableInstances::forward`] without query selection;
//! - FlexiTrack Instances from frame t−1 — [`flexitrack::FlexiTrackInstances::forward`];
//! - their concatenation into the decoder's queries — [`layout::QueryLayout`].
//!
//! The denoising instances `I_dn` of Sec. 5.3 (training only, in no figure) —
//! [`denoising::DenoisingInstances::build`], kept apart by
//! [`layout::QueryLayout::attention_mask`].

pub(crate) mod denoising;
pub(crate) mod flexitrack;
pub(crate) mod layout;
pub(crate) mod learnable;
mod noise;
pub(crate) mod query_selection;

pub(crate) use denoising::{DenoisingConfig, DenoisingInstances, DenoisingQueries};
pub use flexitrack::TrackQueries;
pub(crate) use flexitrack::{FlexiTrackInstances, FlexiTrackInstancesConfig};
pub use layout::QueryLayout;
pub(crate) use learnable::{LearnableInstances, LearnableInstancesConfig};
pub(crate) use query_selection::{Proposals, QuerySelection, QuerySelectionConfig};
