//! The decoder's instances (paper Sec. 3.3): learnable instances for new objects, FlexiTrack
//! instances carrying the live tracklets, denoising instances in training, and the layout and
//! attention mask that combine them.

pub mod denoising;
pub mod flexitrack;
pub mod layout;
pub mod learnable;
pub mod query_selection;

pub use denoising::{DenoisingConfig, DenoisingInstances, DenoisingQueries};
pub use flexitrack::{FlexiTrackInstances, FlexiTrackInstancesConfig, TrackQueries};
pub use layout::QueryLayout;
pub use learnable::{LearnableInstances, LearnableInstancesConfig};
pub use query_selection::{Proposals, QuerySelection, QuerySelectionConfig, Selection};
