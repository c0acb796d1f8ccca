//! The switches of training at the paper's scale, on the tiny preset: a backbone started from
//! torchvision weights (the committed ResNet-18 fixture of base width 2), its BatchNorm frozen,
//! and the ablations of Tables 3, 4, 7 and 8 saved with the network and read back by `infer`.

mod common;

use std::path::Path;

use burn::backend::NdArray;
use burn::module::{ModuleVisitor, Param};
use burn::prelude::*;
use common::{B, Silent, flatten, tiny_config, trained};
use omnitrack_model::OmniTrack;
use omnitrack_model::{BatchNormMode, ResNet, TorchvisionLoad};
use omnitrack_train::config::{BackboneWeights, NetworkChange, TrainConfig};
use omnitrack_train::trainer::Trainer;

const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../model/fixtures/resnet18_w2_torchvision.pth"
);

/// `sha256sum model/fixtures/resnet18_w2_torchvision.pth`.
const FIXTURE_SHA256: &str = "95ac5a5d9beef2fba5febb69089fad3e6ce4f46939e90d1ff22040f52f8bbd04";

/// The tiny preset at the fixture's width, started from it, without BatchNorm re-estimation
/// (which would change the statistics under test).
fn from_fixture(steps: u64) -> TrainConfig {
    let mut c = tiny_config(steps);
    c.model.backbone.base_width = 2;
    c.model.dssm.channels = c.model.backbone.out_channels()[1];
    c.bn_calibration_frames = 0;
    c.backbone_weights = Some(BackboneWeights::of(Path::new(FIXTURE)).unwrap());
    c
}

/// The fixture loaded straight into a backbone of `config`'s.
fn fixture_backbone(config: &TrainConfig) -> ResNet<B> {
    let net = config.model.backbone.init(&Default::default()).unwrap();
    net.load_torchvision(FIXTURE).unwrap().0
}

fn state_json(run: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(run.join("checkpoint/state.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

#[test]
fn a_run_from_torchvision_weights_starts_with_them_and_records_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let config = from_fixture(0);
    let trainer = Trainer::<B>::new(config.clone(), dir.path(), false, Default::default()).unwrap();
    // ResNet-18: 20 convolutions and 20 norms of 4 tensors; fc.weight, fc.bias and a counter per
    // norm are skipped.
    assert_eq!(
        trainer.backbone_load(),
        Some(TorchvisionLoad {
            loaded: 100,
            skipped: 22
        })
    );
    trainer.run(&mut Silent).unwrap();
    let model: OmniTrack<B> = common::load_network(&config, dir.path());
    assert_eq!(
        flatten(&model.backbone),
        flatten(&fixture_backbone(&config))
    );
    let recorded = &state_json(dir.path())["config"]["backbone_weights"];
    assert_eq!(recorded["sha256"], FIXTURE_SHA256);
    assert_eq!(recorded["path"], FIXTURE);
}

/// A module's tensors (parameters and running statistics), split into those of its BatchNorm
/// layers and the others.
#[derive(Default)]
struct NormsAndRest {
    containers: Vec<String>,
    norms: Vec<f32>,
    rest: Vec<f32>,
}

impl ModuleVisitor<B> for NormsAndRest {
    fn enter_module(&mut self, _name: &str, container_type: &str) {
        self.containers.push(container_type.to_string());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.containers.pop();
    }

    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<B, D>>) {
        let values = param.val().into_data().to_vec::<f32>().unwrap();
        match self.containers.last() {
            Some(c) if c.ends_with(":BatchNorm") => self.norms.extend(values),
            _ => self.rest.extend(values),
        }
    }
}

fn norms_and_rest(backbone: &ResNet<B>) -> (Vec<f32>, Vec<f32>) {
    let mut split = NormsAndRest::default();
    backbone.visit(&mut split);
    (split.norms, split.rest)
}

#[test]
fn frozen_norms_keep_the_loaded_statistics_and_affine_map_while_the_convolutions_train() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = from_fixture(2);
    NetworkChange::FreezeBackboneBn(true).apply(&mut config.model);
    assert_eq!(config.model.backbone.norm_mode, BatchNormMode::Frozen);
    let (norms, convs) = norms_and_rest(&trained(&config, dir.path()).backbone);
    let (norms0, convs0) = norms_and_rest(&fixture_backbone(&config));
    assert!(!norms.is_empty(), "no BatchNorm tensor was found");
    assert_eq!(norms, norms0);
    assert_ne!(convs, convs0, "the convolutions must still train");
}

#[test]
fn ablations_are_saved_with_the_network_and_infer_builds_it_from_the_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = tiny_config(1);
    for change in [
        NetworkChange::DssmAt("s3,s5".parse().unwrap()),
        NetworkChange::NoDconv,
        NetworkChange::NoFusion,
        NetworkChange::NoQuerySelection,
    ] {
        change.apply(&mut config.model);
    }
    trained(&config, dir.path());
    let model = &state_json(dir.path())["config"]["model"];
    assert_eq!(model["dssm_at"], serde_json::json!(["s3", "s5"]));
    assert_eq!(model["dssm"]["dconv"], false);
    assert_eq!(model["dssm"]["fusion"], false);
    assert_eq!(model["dssm"]["ssm"], true);
    assert_eq!(model["query_selection"], false);
    let checkpoint = dir.path().join("checkpoint");
    let loaded = omnitrack_infer::network::load_tracker::<NdArray>(
        &checkpoint,
        omnitrack_infer::network::NormStatistics::Frame,
        &Default::default(),
    );
    assert!(loaded.is_ok(), "{:?}", loaded.err());
}
