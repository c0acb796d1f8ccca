//! The ExpertTrack Memory learns what it runs: in the default training configuration the clips
//! follow each other on walks (taken in turn), the memory banks carry from one clip to the
//! next, and the router's and the gated selector's query and key projections get gradients. A
//! clip that starts with empty banks reads banks of one entry, which pass those projections
//! none.

mod common;

use std::sync::Arc;

use burn::module::{Module, ModuleVisitor, Param};
use burn::prelude::*;
use burn::tensor::backend::AutodiffBackend;
use common::B;
use omnitrack_data::clip::ClipLoader;
use omnitrack_data::synth::{DEFAULT_SEED, SynthConfig, SynthSequence, SynthSplit};
use omnitrack_model::{OmniTrack, Preset};
use omnitrack_train::config::TrainConfig;
use omnitrack_train::step::clip_loss;

/// The largest gradient magnitude of each `memory.{router,selector}.{query,key}.weight`.
struct MemoryProjections<'a> {
    grads: &'a <B as AutodiffBackend>::Gradients,
    path: Vec<String>,
    found: Vec<(String, f32)>,
}

impl ModuleVisitor<B> for MemoryProjections<'_> {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }

    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<B, D>>) {
        let path = self.path.join(".");
        let projection = [
            "router.query",
            "router.key",
            "selector.query",
            "selector.key",
        ]
        .iter()
        .any(|p| path.ends_with(&format!("{p}.weight")));
        if path.starts_with("memory") && projection {
            let largest = param
                .val()
                .grad(self.grads)
                .map_or(0.0, |g| g.abs().max().into_scalar());
            self.found.push((path, largest));
        }
    }
}

fn projection_grads(
    model: &OmniTrack<B>,
    grads: &<B as AutodiffBackend>::Gradients,
) -> Vec<(String, f32)> {
    let mut visitor = MemoryProjections {
        grads,
        path: Vec::new(),
        found: Vec::new(),
    };
    model.visit(&mut visitor);
    visitor.found
}

#[test]
fn the_memory_projections_learn_on_walks_and_not_from_empty_banks() {
    let config = TrainConfig::for_preset(Preset::Tiny);
    assert!(config.walk_clips > 1, "walks are the default");
    let device = Default::default();
    B::seed(&device, 3);
    let model = config.model.init::<B>(&device).unwrap();
    let synth = SynthConfig {
        frames: 40,
        ..SynthConfig::default()
    };
    let sequence = SynthSequence::for_split(&synth, DEFAULT_SEED, SynthSplit::Train, 0)
        .and_then(|s| s.into_sequence())
        .unwrap();
    let clips = config.clip_config();
    let sequences = Arc::new(vec![sequence]);
    // The walks are taken in turn, so the clip that continues walk 0's first one comes one
    // round of walks later.
    let walks = clips.walks.unwrap().walks as u64;
    let clip_at = |index| {
        ClipLoader::new(sequences.clone(), &clips, index)
            .and_then(|mut l| l.next_clip())
            .unwrap()
    };
    let (first, second) = (clip_at(0), clip_at(walks));
    assert!(second.walk.unwrap().follows(&first.walk.unwrap()));
    let criterion = &config.criterion;
    let (_, _, after_first) = clip_loss(&model, criterion, &first, &device, 1, None).unwrap();

    let (carried, _, _) =
        clip_loss(&model, criterion, &second, &device, 2, Some(after_first)).unwrap();
    let on_walk = projection_grads(&model, &carried.backward());
    assert_eq!(on_walk.len(), 4, "{on_walk:?}");
    for (path, largest) in &on_walk {
        assert!(*largest > 0.0, "{path} got no gradient on a walk");
    }

    let (fresh, _, _) = clip_loss(&model, criterion, &second, &device, 2, None).unwrap();
    let from_empty = projection_grads(&model, &fresh.backward());
    for (path, largest) in &from_empty {
        assert_eq!(*largest, 0.0, "{path} learned from a bank of one entry");
    }
}
