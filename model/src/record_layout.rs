//! Checks that a saved network record fits a network before it is loaded.
//!
//! Burn's `Module::load_record` asserts that every list of sub-modules has the record's length
//! (a panic) and takes tensors of any shape (a panic, or wrong numbers, at the first forward).
//! A `model.mpk` that does not belong to its `state.json` (files of two checkpoints mixed, a
//! record written by another version of this code) would take either path. So the record is
//! compared with one written from the freshly initialised network first: it must hold every
//! field of the network, with lists of the same lengths and tensors of the same shapes. What
//! the record holds beyond that is ignored, as Burn's loading ignores it: fields the network no
//! longer has, and a module where the network's optional one is absent (such as a bias that a
//! later version dropped). So is an absent optional module the record has no field for at all
//! (one added since the record was written): Burn reads the missing field as `None`, as the
//! network has it. A module the network has but the record leaves out is a mismatch:
//! Burn would drop it from the network without a word. Values, parameter ids and the metadata
//! are not compared.

use std::collections::BTreeMap;
use std::fmt;

use burn::module::Module;
use burn::record::{FullPrecisionSettings, NamedMpkBytesRecorder, Recorder, RecorderError};

/// How network records are written and read: named MessagePack at full precision.
type NetworkRecorder = NamedMpkBytesRecorder<FullPrecisionSettings>;
use burn::tensor::backend::Backend;
use serde::de::{Deserialize, Deserializer, MapAccess, SeqAccess, Visitor};

/// Why a record does not fit a network.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RecordLayoutError {
    /// The bytes are not a named MessagePack record.
    #[error("not a network record: {0}")]
    Unreadable(String),
    /// The record is readable but belongs to another network.
    #[error("the record does not fit the network of its configuration: {0}")]
    Mismatch(String),
}

/// Decodes `bytes`, a record written by [`NamedMpkBytesRecorder`] at full precision, for
/// `module` once [`check_record_fits`] has found that it fits.
pub fn decode_fitting_record<B: Backend, M: Module<B>>(
    module: &M,
    bytes: Vec<u8>,
    device: &B::Device,
) -> Result<M::Record, RecordLayoutError> {
    let module = module.clone();
    on_record_stack(move || {
        record_fits(&module, &bytes)?;
        NetworkRecorder::default()
            .load(bytes, device)
            .map_err(|e| RecordLayoutError::Unreadable(load_error_message(&e)))
    })
    .map_err(RecordLayoutError::Unreadable)?
}

/// Stack of the thread that encodes or decodes a record. Serde's walk over a whole network
/// record (every module's tensors held inline in one nested value) recurses deeply; unoptimised
/// it needs more than the 2 MiB of a test thread, and the record only grows with the network.
const RECORD_STACK_BYTES: usize = 64 << 20;

/// Runs `work` (encoding or decoding a record) on its own thread with a
/// `RECORD_STACK_BYTES` stack (reserved, not touched, until used), so that saving and
/// loading records work from any thread. A panic inside `work` goes on in the caller; a
/// thread that cannot be started is an error.
pub fn on_record_stack<T: Send>(work: impl FnOnce() -> T + Send) -> Result<T, String> {
    std::thread::scope(|scope| {
        let handle = std::thread::Builder::new()
            .name("record".into())
            .stack_size(RECORD_STACK_BYTES)
            .spawn_scoped(scope, work)
            .map_err(|e| {
                format!("cannot start the thread that encodes or decodes the record: {e}")
            })?;
        handle
            .join()
            .map_err(|panic| std::panic::resume_unwind(panic))
    })
}

/// What a failed [`Recorder::load`] of bytes means, in one line: they cannot be decoded, so the
/// file is damaged or cut short. (Burn's own message for some of these blames a format change
/// of version 0.14, over several lines.)
pub fn load_error_message(error: &RecorderError) -> String {
    let (RecorderError::DeserializeError(detail)
    | RecorderError::FileNotFound(detail)
    | RecorderError::Unknown(detail)) = error;
    let first = detail.lines().next().unwrap_or_default().trim();
    format!("not a complete record: the file is truncated or damaged ({first})")
}

/// Checks that `bytes`, a record written by [`NamedMpkBytesRecorder`] at full precision, holds
/// the fields, list lengths and tensor shapes of `module`'s record.
pub fn check_record_fits<B: Backend, M: Module<B>>(
    module: &M,
    bytes: &[u8],
) -> Result<(), RecordLayoutError> {
    let module = module.clone();
    on_record_stack(move || record_fits(&module, bytes)).map_err(RecordLayoutError::Unreadable)?
}

/// [`check_record_fits`] on the calling thread.
fn record_fits<B: Backend, M: Module<B>>(
    module: &M,
    bytes: &[u8],
) -> Result<(), RecordLayoutError> {
    let expected = NetworkRecorder::default()
        .record(module.clone().into_record(), ())
        .map_err(|e| RecordLayoutError::Unreadable(format!("{e}")))?;
    let expected = item_of(&expected)?;
    let found = item_of(bytes)?;
    compare(&expected, &found, "item").map_err(RecordLayoutError::Mismatch)
}

/// The record's content, without the metadata that names the Burn version and settings.
fn item_of(bytes: &[u8]) -> Result<Layout, RecordLayoutError> {
    use RecordLayoutError::Unreadable;
    match rmp_serde::from_slice::<Layout>(bytes).map_err(|e| Unreadable(e.to_string()))? {
        Layout::Map(mut fields) => fields
            .remove("item")
            .ok_or_else(|| Unreadable("it has no `item` field".into())),
        _ => Err(Unreadable("it is not a map of fields".into())),
    }
}

/// The shape of a decoded record: what is compared, with every other value collapsed.
#[derive(Debug, Clone, PartialEq)]
enum Layout {
    Map(BTreeMap<String, Layout>),
    List(Vec<Layout>),
    Integer(i128),
    /// An absent optional module, or a constant's empty record.
    Nil,
    Other,
}

impl fmt::Display for Layout {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Map(fields) => write!(f, "a group of {} fields", fields.len()),
            Self::List(items) => write!(f, "a list of {}", items.len()),
            Self::Integer(v) => write!(f, "{v}"),
            Self::Nil => f.write_str("nothing"),
            Self::Other => f.write_str("a value"),
        }
    }
}

/// The first difference between the record a network writes (`expected`) and `found`, at
/// `path` (fields joined by dots, list entries by their index).
fn compare(expected: &Layout, found: &Layout, path: &str) -> Result<(), String> {
    match (expected, found) {
        (Layout::Map(e), Layout::Map(f)) => e.iter().try_for_each(|(k, v)| match f.get(k) {
            Some(found) => compare(v, found, &format!("{path}.{k}")),
            None if *v == Layout::Nil => Ok(()),
            None => Err(format!("{path}.{k} is missing")),
        }),
        (Layout::List(e), Layout::List(f)) if path.ends_with(".shape") => {
            if e == f {
                Ok(())
            } else {
                Err(format!(
                    "{path} is {} where the network has {}",
                    dims(f),
                    dims(e)
                ))
            }
        }
        (Layout::List(e), Layout::List(f)) => {
            if e.len() != f.len() {
                return Err(format!(
                    "{path} has {} entries where the network has {}",
                    f.len(),
                    e.len()
                ));
            }
            e.iter()
                .zip(f)
                .enumerate()
                .try_for_each(|(i, (e, f))| compare(e, f, &format!("{path}.{i}")))
        }
        // The network has no module here: Burn ignores what the record holds.
        (Layout::Nil, _) => Ok(()),
        (Layout::Map(_) | Layout::List(_), _) | (_, Layout::Map(_) | Layout::List(_)) => Err(
            format!("{path} is {found} where the network has {expected}"),
        ),
        _ => Ok(()),
    }
}

fn dims(items: &[Layout]) -> String {
    let dims: Vec<String> = items.iter().map(Layout::to_string).collect();
    format!("[{}]", dims.join(", "))
}

impl<'de> Deserialize<'de> for Layout {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        deserializer.deserialize_any(LayoutVisitor)
    }
}

struct LayoutVisitor;

impl<'de> Visitor<'de> for LayoutVisitor {
    type Value = Layout;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a record value")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Layout, A::Error> {
        let mut fields = BTreeMap::new();
        while let Some((key, value)) = map.next_entry::<String, Layout>()? {
            fields.insert(key, value);
        }
        Ok(Layout::Map(fields))
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Layout, A::Error> {
        let mut items = Vec::new();
        while let Some(item) = seq.next_element::<Layout>()? {
            items.push(item);
        }
        Ok(Layout::List(items))
    }

    fn visit_u64<E>(self, v: u64) -> Result<Layout, E> {
        Ok(Layout::Integer(i128::from(v)))
    }

    fn visit_i64<E>(self, v: i64) -> Result<Layout, E> {
        Ok(Layout::Integer(i128::from(v)))
    }

    fn visit_some<D: Deserializer<'de>>(self, deserializer: D) -> Result<Layout, D::Error> {
        Layout::deserialize(deserializer)
    }

    fn visit_newtype_struct<D: Deserializer<'de>>(self, d: D) -> Result<Layout, D::Error> {
        Layout::deserialize(d)
    }

    fn visit_bool<E>(self, _: bool) -> Result<Layout, E> {
        Ok(Layout::Other)
    }

    fn visit_f64<E>(self, _: f64) -> Result<Layout, E> {
        Ok(Layout::Other)
    }

    fn visit_str<E>(self, _: &str) -> Result<Layout, E> {
        Ok(Layout::Other)
    }

    fn visit_bytes<E>(self, _: &[u8]) -> Result<Layout, E> {
        Ok(Layout::Other)
    }

    fn visit_none<E>(self) -> Result<Layout, E> {
        Ok(Layout::Nil)
    }

    fn visit_unit<E>(self) -> Result<Layout, E> {
        Ok(Layout::Nil)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::NdArray;
    use burn::nn::{Linear, LinearConfig};

    type B = NdArray;

    #[derive(Module, Debug)]
    struct Net<B: Backend> {
        layers: Vec<Linear<B>>,
    }

    fn net(widths: &[usize]) -> Net<B> {
        net_with_bias(widths, true)
    }

    fn net_with_bias(widths: &[usize], bias: bool) -> Net<B> {
        let device = Default::default();
        Net {
            layers: widths
                .windows(2)
                .map(|w| LinearConfig::new(w[0], w[1]).with_bias(bias).init(&device))
                .collect(),
        }
    }

    fn bytes(n: &Net<B>) -> Vec<u8> {
        NetworkRecorder::default()
            .record(n.clone().into_record(), ())
            .unwrap()
    }

    #[test]
    fn a_record_of_the_same_layout_fits_whatever_its_values() {
        assert_eq!(
            check_record_fits(&net(&[3, 4, 2]), &bytes(&net(&[3, 4, 2]))),
            Ok(())
        );
    }

    #[test]
    fn what_the_network_does_not_have_is_ignored_as_burn_ignores_it() {
        let with_bias = bytes(&net(&[3, 4]));
        assert_eq!(
            check_record_fits(&net_with_bias(&[3, 4], false), &with_bias),
            Ok(())
        );
        let without_bias = bytes(&net_with_bias(&[3, 4], false));
        let err = check_record_fits(&net(&[3, 4]), &without_bias).unwrap_err();
        assert_eq!(
            err,
            RecordLayoutError::Mismatch(
                "item.layers.0.bias is nothing where the network has a group of 2 fields".into()
            )
        );
    }

    #[test]
    fn a_fitting_record_decodes_and_a_misfit_is_refused_before_burn_sees_it() {
        let device = Default::default();
        let weights = |n: &Net<B>| n.layers[1].weight.val().into_data();
        let saved = net(&[3, 4, 2]);
        // Read first: Burn initialises parameters lazily, and a clone read before would draw
        // values of its own.
        let expected = weights(&saved);
        let Ok(record) = decode_fitting_record(&net(&[3, 4, 2]), bytes(&saved), &device) else {
            panic!("a fitting record was refused");
        };
        let loaded = net(&[3, 4, 2]).load_record(record);
        assert_eq!(weights(&loaded), expected);
        // Burn's own loading would panic on the list length.
        let Err(err) = decode_fitting_record(&net(&[3, 4]), bytes(&saved), &device) else {
            panic!("a record of another network was decoded");
        };
        assert!(matches!(err, RecordLayoutError::Mismatch(_)), "{err}");
    }

    #[derive(Module, Debug)]
    struct Grown<B: Backend> {
        layers: Vec<Linear<B>>,
        extra: Option<Linear<B>>,
    }

    #[test]
    fn a_record_without_a_field_for_an_absent_optional_module_fits_and_loads() {
        let device = Default::default();
        let old = net(&[3, 4]);
        let grown = |extra: bool| Grown::<B> {
            layers: net(&[3, 4]).layers,
            extra: extra.then(|| LinearConfig::new(4, 4).init(&device)),
        };
        let Ok(record) = decode_fitting_record(&grown(false), bytes(&old), &device) else {
            panic!("a record written before the optional module existed was refused");
        };
        assert!(grown(false).load_record(record).extra.is_none());
        let err = check_record_fits(&grown(true), &bytes(&old)).unwrap_err();
        assert_eq!(
            err,
            RecordLayoutError::Mismatch("item.extra is missing".into())
        );
    }

    #[test]
    fn a_list_of_another_length_is_named() {
        let err = check_record_fits(&net(&[3, 4]), &bytes(&net(&[3, 4, 2]))).unwrap_err();
        assert_eq!(
            err,
            RecordLayoutError::Mismatch("item.layers has 2 entries where the network has 1".into())
        );
    }

    #[test]
    fn a_tensor_of_another_shape_is_named() {
        let err = check_record_fits(&net(&[3, 4, 2]), &bytes(&net(&[3, 5, 2]))).unwrap_err();
        assert_eq!(
            err,
            RecordLayoutError::Mismatch(
                "item.layers.0.bias.param.shape is [5] where the network has [4]".into()
            )
        );
    }

    #[test]
    fn bytes_that_are_no_record_are_unreadable() {
        let err = check_record_fits(&net(&[3, 4]), &[0xc1, 0x00, 0x17]).unwrap_err();
        assert!(matches!(err, RecordLayoutError::Unreadable(_)), "{err}");
        let truncated = bytes(&net(&[3, 4]));
        let err = check_record_fits(&net(&[3, 4]), &truncated[..truncated.len() / 2]);
        assert!(
            matches!(err, Err(RecordLayoutError::Unreadable(_))),
            "{err:?}"
        );
    }
}
