//! Loading torchvision ImageNet weights (`resnet18/34/50` state dicts, as `.pth` or safetensors)
//! into a [`ResNet`], through Burn's `burn-store`.
//!
//! Key mapping, torchvision → module:
//! - convolutions keep their names (`conv1.weight`, `layer1.0.conv2.weight`, …);
//! - BatchNorm `weight`/`bias` become `gamma`/`beta`, `running_mean`/`running_var` stay
//!   (done by burn-store's PyTorch adapter, which knows the BatchNorm containers);
//! - the shortcut `downsample.0` (conv) / `downsample.1` (norm) becomes `downsample.conv` /
//!   `downsample.bn`;
//! - `fc.*` (the classifier) and `*.num_batches_tracked` are not part of the backbone and are skipped.
//!
//! Any other difference is an error naming the torchvision key. Nothing is downloaded: the file
//! must be on disk (torchvision publishes e.g. `resnet50-0676ba61.pth`).

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn_store::{
    ApplyError, ApplyResult, KeyRemapper, ModuleSnapshot, ModuleStore, PyTorchToBurnAdapter,
    PytorchStore, SafetensorsStore,
};

use super::resnet::ResNet;

/// torchvision key fragment → module path fragment, for the projection shortcut.
const SHORTCUT_RENAMES: [(&str, &str); 2] = [
    (".downsample.0.", ".downsample.conv."),
    (".downsample.1.", ".downsample.bn."),
];

/// torchvision BatchNorm parameter suffix → Burn's (burn-store's PyTorch adapter applies it).
const NORM_RENAMES: [(&str, &str); 2] = [(".weight", ".gamma"), (".bias", ".beta")];

/// Errors loading torchvision weights. Each names the file, and the tensor key where one is at fault.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// The file does not exist.
    #[error("{}: weights file not found", path.display())]
    NotFound {
        /// The file.
        path: PathBuf,
    },
    /// The extension is neither `.pth`/`.pt` nor `.safetensors`.
    #[error("{}: unknown weights format (expected .pth, .pt or .safetensors)", path.display())]
    UnknownFormat {
        /// The file.
        path: PathBuf,
    },
    /// The file could not be read or parsed.
    #[error("{}: cannot read weights: {message}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The reader's explanation.
        message: String,
    },
    /// A tensor's shape differs from the module's (wrong depth or width).
    #[error("{}: tensor `{key}` has shape {found:?}, the model expects {expected:?}", path.display())]
    ShapeMismatch {
        /// The file.
        path: PathBuf,
        /// The torchvision key.
        key: String,
        /// The module's shape.
        expected: Vec<usize>,
        /// The file's shape.
        found: Vec<usize>,
    },
    /// A tensor could not be converted (e.g. an unsupported element type).
    #[error("{}: tensor `{key}`: {message}", path.display())]
    BadTensor {
        /// The file.
        path: PathBuf,
        /// The torchvision key.
        key: String,
        /// What went wrong.
        message: String,
    },
    /// The model needs a tensor the file lacks.
    #[error("{}: tensor `{key}` is missing ({count} missing in all)", path.display())]
    MissingKey {
        /// The file.
        path: PathBuf,
        /// The first missing torchvision key.
        key: String,
        /// How many are missing.
        count: usize,
    },
    /// The file holds a tensor the backbone has no place for (e.g. a deeper ResNet).
    #[error("{}: unexpected tensor `{key}` ({count} unexpected in all)", path.display())]
    UnexpectedKey {
        /// The first unexpected torchvision key.
        key: String,
        /// The file.
        path: PathBuf,
        /// How many are unexpected.
        count: usize,
    },
}

/// What a successful [`ResNet::load_torchvision`] did. Nothing was missing or unexpected: either
/// is an error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TorchvisionLoad {
    /// Tensors of the file written into the network.
    pub loaded: usize,
    /// Entries of the file that are not part of the backbone (the classifier `fc.*` and the
    /// BatchNorm `num_batches_tracked` counters).
    pub skipped: usize,
}

impl<B: Backend> ResNet<B> {
    /// Loads a torchvision ResNet state dict (`.pth`/`.pt`, or `.safetensors` with the same keys)
    /// into this network and returns it. Every backbone tensor must be present with the right
    /// shape; the classifier `fc.*` and `num_batches_tracked` counters are skipped.
    ///
    /// The network is taken by value: after a failed load it would be partly overwritten.
    pub fn load_torchvision(
        mut self,
        path: impl AsRef<Path>,
    ) -> Result<(Self, TorchvisionLoad), WeightsError> {
        let path = path.as_ref();
        if !path.is_file() {
            return Err(WeightsError::NotFound {
                path: path.to_path_buf(),
            });
        }
        let read_error = |message: String| WeightsError::Read {
            path: path.to_path_buf(),
            message,
        };
        let renames = KeyRemapper::from_patterns(
            SHORTCUT_RENAMES
                .iter()
                .map(|(tv, ours)| (tv.replace('.', r"\."), ours.to_string()))
                .collect(),
        )
        .map_err(|e| read_error(e.to_string()))?;
        let extension = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        let result = match extension {
            "safetensors" => load(
                &mut self,
                SafetensorsStore::from_file(path)
                    .with_from_adapter(PyTorchToBurnAdapter)
                    .remap(renames)
                    .allow_partial(true)
                    .validate(false),
            ),
            // burn-store's PyTorch reader applies the PyTorch adapter itself.
            "pth" | "pt" => load(
                &mut self,
                PytorchStore::from_file(path)
                    .remap(renames)
                    .allow_partial(true)
                    .validate(false),
            ),
            _ => {
                return Err(WeightsError::UnknownFormat {
                    path: path.to_path_buf(),
                });
            }
        }
        .map_err(read_error)?;
        let report = check(&result, path)?;
        Ok((self, report))
    }
}

fn load<B: Backend, S: ModuleStore>(
    model: &mut ResNet<B>,
    mut store: S,
) -> Result<ApplyResult, String> {
    model.load_from(&mut store).map_err(|e| e.to_string())
}

/// Turns burn-store's report into the first error, in torchvision names, or the counts.
fn check(result: &ApplyResult, path: &Path) -> Result<TorchvisionLoad, WeightsError> {
    let path = path.to_path_buf();
    if let Some(error) = result.errors.first() {
        return Err(match error {
            ApplyError::ShapeMismatch {
                path: key,
                expected,
                found,
            } => WeightsError::ShapeMismatch {
                path,
                key: torchvision_key(key),
                expected: expected.to_vec(),
                found: found.to_vec(),
            },
            ApplyError::DTypeMismatch { path: key, .. }
            | ApplyError::AdapterError { path: key, .. }
            | ApplyError::LoadError { path: key, .. } => WeightsError::BadTensor {
                path,
                key: torchvision_key(key),
                message: error.to_string(),
            },
        });
    }
    if let Some((key, _)) = result.missing.first() {
        return Err(WeightsError::MissingKey {
            path,
            key: torchvision_key(key),
            count: result.missing.len(),
        });
    }
    // burn-store lists BatchNorm `weight`/`bias` as unused even when it applied them under their
    // Burn names, so a key only counts as unexpected if its Burn name was not applied either.
    let applied: HashSet<&str> = result.applied.iter().map(String::as_str).collect();
    let (skipped, kept): (Vec<&String>, Vec<&String>) = result
        .unused
        .iter()
        .partition(|key| key.starts_with("fc.") || key.ends_with(".num_batches_tracked"));
    let unexpected: Vec<&String> = kept
        .into_iter()
        .filter(|key| !norm_burn_name(key).is_some_and(|name| applied.contains(name.as_str())))
        .collect();
    if let Some(key) = unexpected.first() {
        return Err(WeightsError::UnexpectedKey {
            path,
            key: torchvision_key(key),
            count: unexpected.len(),
        });
    }
    Ok(TorchvisionLoad {
        loaded: result.applied.len(),
        skipped: skipped.len(),
    })
}

/// The torchvision name of a module path (the inverse of the mapping in the module docs).
fn torchvision_key(module_path: &str) -> String {
    let mut key = SHORTCUT_RENAMES
        .iter()
        .fold(module_path.to_string(), |k, (tv, ours)| k.replace(ours, tv));
    for (tv, ours) in NORM_RENAMES {
        if let Some(stem) = key.strip_suffix(ours) {
            key = format!("{stem}{tv}");
        }
    }
    key
}

/// The Burn name a torchvision BatchNorm `weight`/`bias` key takes, if it is one of those.
fn norm_burn_name(key: &str) -> Option<String> {
    NORM_RENAMES
        .iter()
        .find_map(|(tv, ours)| key.strip_suffix(tv).map(|stem| format!("{stem}{ours}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backbone::{ResNetConfig, ResNetDepth};
    use burn::backend::NdArray;

    type Nd = NdArray<f32>;

    /// Made by `scripts/make_resnet_fixture.py`: a torchvision-keyed ResNet-50 state dict of base
    /// width 2 (every key of the real one, including `fc.*` and `num_batches_tracked`).
    const FIXTURE: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/fixtures/resnet50_w2_torchvision.safetensors"
    );

    /// The same for ResNet-18, in the zip/pickle format `torch.save` writes.
    const PTH_FIXTURE: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/fixtures/resnet18_w2_torchvision.pth"
    );

    fn fixture_tensor(key: &str) -> TensorData {
        let mut store = SafetensorsStore::from_file(FIXTURE);
        store
            .get_snapshot(key)
            .unwrap()
            .unwrap_or_else(|| panic!("fixture lacks {key}"))
            .to_data()
            .unwrap()
    }

    fn fixture_keys() -> Vec<String> {
        SafetensorsStore::from_file(FIXTURE).keys().unwrap()
    }

    fn r50(width: usize) -> ResNet<Nd> {
        ResNetConfig::new(ResNetDepth::R50)
            .with_base_width(width)
            .init(&Default::default())
            .unwrap()
    }

    fn assert_same(actual: TensorData, key: &str) {
        actual.assert_eq(&fixture_tensor(key), true);
    }

    #[test]
    fn loaded_weights_equal_the_file() {
        let net = r50(2).load_torchvision(FIXTURE).unwrap().0;
        assert_same(net.conv1.weight.val().into_data(), "conv1.weight");
        assert_same(net.bn1.gamma.val().into_data(), "bn1.weight");
        assert_same(net.bn1.beta.val().into_data(), "bn1.bias");
        assert_same(net.bn1.running_mean.value().into_data(), "bn1.running_mean");
        assert_same(net.bn1.running_var.value().into_data(), "bn1.running_var");
        let b = &net.layer1[0];
        assert_same(b.conv2.weight.val().into_data(), "layer1.0.conv2.weight");
        let ds = b.downsample.as_ref().unwrap();
        assert_same(
            ds.conv.weight.val().into_data(),
            "layer1.0.downsample.0.weight",
        );
        assert_same(
            ds.bn.gamma.val().into_data(),
            "layer1.0.downsample.1.weight",
        );
        assert_same(
            ds.bn.running_var.value().into_data(),
            "layer1.0.downsample.1.running_var",
        );
        let (conv3, bn3) = net.layer4[2].expand_stage().unwrap();
        assert_same(conv3.weight.val().into_data(), "layer4.2.conv3.weight");
        assert_same(bn3.beta.val().into_data(), "layer4.2.bn3.bias");
        assert_same(
            net.layer3[5].bn2.running_mean.value().into_data(),
            "layer3.5.bn2.running_mean",
        );
    }

    #[test]
    fn every_backbone_tensor_of_the_file_is_loaded() {
        let (net, report) = r50(2).load_torchvision(FIXTURE).unwrap();
        // fc.weight, fc.bias and one counter per norm.
        assert_eq!(
            report,
            TorchvisionLoad {
                loaded: 53 * 5,
                skipped: 2 + 53
            }
        );
        let loaded: std::collections::HashMap<String, TensorData> = net
            .collect(None, None, false)
            .into_iter()
            .map(|s| (torchvision_key(&s.full_path()), s.to_data().unwrap()))
            .collect();
        let backbone_keys: Vec<String> = fixture_keys()
            .into_iter()
            .filter(|k| !k.starts_with("fc.") && !k.ends_with("num_batches_tracked"))
            .collect();
        // 53 convs + 53 norms × 4 tensors in torchvision's resnet50 without fc.
        assert_eq!(backbone_keys.len(), 53 * 5);
        assert_eq!(loaded.len(), backbone_keys.len());
        for key in backbone_keys {
            loaded[&key].assert_eq(&fixture_tensor(&key), true);
        }
    }

    #[test]
    fn pth_basic_block_weights_equal_the_file() {
        let net = ResNetConfig::new(ResNetDepth::R18)
            .with_base_width(2)
            .init::<Nd>(&Default::default())
            .unwrap()
            .load_torchvision(PTH_FIXTURE)
            .unwrap()
            .0;
        let mut store = PytorchStore::from_file(PTH_FIXTURE);
        let mut expect = |actual: TensorData, key: &str| {
            let file = store.get_snapshot(key).unwrap().unwrap().to_data().unwrap();
            actual.assert_eq(&file, true);
        };
        expect(net.conv1.weight.val().into_data(), "conv1.weight");
        expect(net.bn1.gamma.val().into_data(), "bn1.weight");
        expect(
            net.layer1[1].conv2.weight.val().into_data(),
            "layer1.1.conv2.weight",
        );
        expect(
            net.layer1[1].bn2.running_mean.value().into_data(),
            "layer1.1.bn2.running_mean",
        );
        let ds = net.layer3[0].downsample.as_ref().unwrap();
        expect(
            ds.conv.weight.val().into_data(),
            "layer3.0.downsample.0.weight",
        );
        expect(ds.bn.beta.val().into_data(), "layer3.0.downsample.1.bias");
        expect(
            net.layer4[1].bn1.running_var.value().into_data(),
            "layer4.1.bn1.running_var",
        );
        assert!(net.layer1[0].downsample.is_none());
    }

    #[test]
    fn loaded_network_runs() {
        let net = r50(2).load_torchvision(FIXTURE).unwrap().0;
        let f = net.forward(Tensor::ones([1, 3, 32, 32], &Default::default()));
        assert_eq!(f.s5.dims(), [1, 64, 1, 1]);
        let finite = f.s5.is_finite().all().into_scalar();
        assert!(finite);
    }

    #[test]
    fn wrong_width_names_the_key() {
        let err = r50(4).load_torchvision(FIXTURE).unwrap_err();
        let WeightsError::ShapeMismatch {
            key,
            expected,
            found,
            ..
        } = &err
        else {
            panic!("unexpected error {err}");
        };
        assert!(
            fixture_keys().contains(key),
            "{key} is not a torchvision key"
        );
        assert_eq!(expected.len(), found.len());
        assert_ne!(expected, found);
        assert!(err.to_string().contains(key.as_str()));
        assert!(
            err.to_string()
                .contains("resnet50_w2_torchvision.safetensors")
        );
    }

    #[test]
    fn shallower_network_reports_unexpected_keys() {
        // ResNet-34 has the same stage lengths but basic blocks: conv3/bn3 have no place.
        let net = ResNetConfig::new(ResNetDepth::R34)
            .with_base_width(2)
            .init::<Nd>(&Default::default())
            .unwrap();
        let err = net.load_torchvision(FIXTURE).unwrap_err();
        assert!(
            matches!(
                err,
                WeightsError::ShapeMismatch { .. } | WeightsError::UnexpectedKey { .. }
            ),
            "{err}"
        );
    }

    #[test]
    fn missing_file_is_an_error() {
        let err = r50(2)
            .load_torchvision("/nonexistent/resnet50.pth")
            .unwrap_err();
        assert!(matches!(err, WeightsError::NotFound { .. }));
        assert!(err.to_string().contains("/nonexistent/resnet50.pth"));
    }

    #[test]
    fn unknown_extension_is_an_error() {
        let err = r50(2)
            .load_torchvision(concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml"))
            .unwrap_err();
        assert!(matches!(err, WeightsError::UnknownFormat { .. }));
    }

    #[test]
    fn corrupt_file_is_a_read_error() {
        let path = std::env::temp_dir().join(format!("corrupt-{}.safetensors", std::process::id()));
        std::fs::write(&path, b"not a safetensors file").unwrap();
        let err = r50(2).load_torchvision(&path).unwrap_err();
        std::fs::remove_file(&path).unwrap();
        assert!(matches!(err, WeightsError::Read { .. }), "{err}");
    }

    #[test]
    fn key_names_map_back_to_torchvision() {
        assert_eq!(torchvision_key("bn1.gamma"), "bn1.weight");
        assert_eq!(
            torchvision_key("layer2.0.downsample.bn.beta"),
            "layer2.0.downsample.1.bias"
        );
        assert_eq!(
            torchvision_key("layer2.0.downsample.conv.weight"),
            "layer2.0.downsample.0.weight"
        );
        assert_eq!(
            torchvision_key("layer1.1.bn2.running_var"),
            "layer1.1.bn2.running_var"
        );
    }
}
