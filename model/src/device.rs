//! Checking, before any work, that a GPU backend has a device to run on.
//!
//! Burn's wgpu and CUDA runtimes panic deep inside their first kernel launch when there is no
//! adapter or no driver. The binaries call [`probe`] first and turn that into one line that
//! names the backend and says how to run on the CPU default instead.

use burn::tensor::{Tensor, backend::Backend};

/// Why the backend cannot run.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "the {backend} backend found no usable device ({detail}); to run on the CPU default \
     (Flex) instead, build without `--features {backend}`"
)]
pub struct DeviceUnavailable {
    /// The backend's name, as its cargo feature: `wgpu` or `cuda`.
    pub backend: &'static str,
    /// The first line of the runtime's own message.
    pub detail: String,
}

/// Runs one tiny tensor operation on `device` and reads it back; a panic of the runtime
/// (no adapter, no driver) becomes a [`DeviceUnavailable`]. The panic message is not printed.
pub fn probe<B: Backend>(
    backend: &'static str,
    device: &B::Device,
) -> Result<(), DeviceUnavailable> {
    use std::sync::{Arc, Mutex};
    // The runtimes panic on their own device thread first (wgpu: "No possible adapter…"), and
    // the caller then on a closed channel: keep the first message, print none.
    let first: Arc<Mutex<Option<String>>> = Arc::default();
    let seen = first.clone();
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let text = payload
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "the runtime panicked".to_string());
        if let Ok(mut slot) = seen.lock() {
            slot.get_or_insert(text);
        }
    }));
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        Tensor::<B, 1>::ones([2], device).sum().into_scalar()
    }));
    std::panic::set_hook(hook);
    match result {
        Ok(_) => Ok(()),
        Err(_) => {
            let text = first
                .lock()
                .ok()
                .and_then(|s| s.clone())
                .unwrap_or_else(|| "the runtime panicked".to_string());
            // The first line, without wgpu's long `NotFound { … }` tail.
            let line = text.lines().next().unwrap_or("").trim();
            let detail = line.split(": NotFound").next().unwrap_or(line).to_string();
            Err(DeviceUnavailable { backend, detail })
        }
    }
}

/// Device memory figures of a backend's memory pool, for benchmarks and the GPU check.
pub trait DeviceMemory: burn::tensor::backend::Backend {
    /// Bytes the memory pool has reserved on the device (cubecl keeps reserved pages until
    /// [`Backend::memory_cleanup`], so read after a run this is the pool's peak during it);
    /// `None` where the backend has no device pool.
    fn reserved_bytes(device: &Self::Device) -> Option<u64>;
}

#[cfg(feature = "cube")]
impl<
    R: burn_cubecl::CubeRuntime,
    F: burn_cubecl::FloatElement,
    I: burn_cubecl::IntElement,
    BT: burn_cubecl::BoolElement,
> DeviceMemory for burn_cubecl::CubeBackend<R, F, I, BT>
{
    fn reserved_bytes(device: &Self::Device) -> Option<u64> {
        R::client(device)
            .memory_usage()
            .ok()
            .map(|m| m.bytes_reserved)
    }
}

impl<B: DeviceMemory, C: burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy>
    DeviceMemory for burn::backend::Autodiff<B, C>
{
    fn reserved_bytes(device: &Self::Device) -> Option<u64> {
        B::reserved_bytes(device)
    }
}

macro_rules! host_memory {
    ($($b:ty),*) => {$(
        impl DeviceMemory for $b {
            fn reserved_bytes(_: &Self::Device) -> Option<u64> {
                None
            }
        }
    )*};
}

host_memory!(
    burn::backend::Flex,
    burn::backend::NdArray<f32>,
    burn::backend::NdArray<f64>
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cpu_backend_always_probes_fine() {
        probe::<burn::backend::NdArray>("ndarray", &Default::default()).unwrap();
    }

    #[test]
    fn the_message_names_the_backend_and_the_cpu_default() {
        let e = DeviceUnavailable {
            backend: "wgpu",
            detail: "No adapter".into(),
        };
        let line = e.to_string();
        assert!(!line.contains('\n'));
        assert!(line.contains("wgpu backend") && line.contains("without `--features wgpu`"));
    }
}
