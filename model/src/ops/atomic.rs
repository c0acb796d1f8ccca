//! Float accumulation into device memory from many invocations at once, for the CubeCL
//! kernels' scatters: native float atomic add where the device reports it, and otherwise a
//! compare-and-swap loop on the `u32` bits of an `f32` (every device has 32-bit integer CAS).
//! The accumulators are `f32` buffers whichever the backend's float type.

use cubecl::features::AtomicUsage;
use cubecl::ir::FloatKind;
use cubecl::prelude::*;

/// How a kernel adds an `f32` into an accumulator.
#[cube]
pub trait AtomicAccumulate: Send + Sync + 'static {
    /// The element type the accumulator buffer is bound as.
    type Store: Numeric;

    /// `*ptr += value`, atomically.
    fn add(ptr: &mut Atomic<Self::Store>, value: f32);
}

/// The device's own float atomic add.
#[derive(CubeType)]
pub struct NativeAdd;

/// A compare-and-swap loop on the bits (the fallback for devices without float atomics).
#[derive(CubeType)]
pub struct CasAdd;

#[cube]
impl AtomicAccumulate for NativeAdd {
    type Store = f32;

    fn add(ptr: &mut Atomic<f32>, value: f32) {
        ptr.fetch_add(value);
    }
}

#[cube]
impl AtomicAccumulate for CasAdd {
    type Store = u32;

    fn add(ptr: &mut Atomic<u32>, value: f32) {
        if value != 0.0 {
            let mut seen = ptr.load();
            loop {
                let expected = seen;
                let next = (f32::from_bits(expected) + value).to_bits();
                seen = ptr.compare_exchange_weak(expected, next);
                if seen == expected {
                    break;
                }
            }
        }
    }
}

/// Whether the device adds `f32` atomically in hardware (on wgpu: `SHADER_FLOAT32_ATOMIC`).
pub fn supports_f32_atomic_add<R: Runtime>(client: &ComputeClient<R>) -> bool {
    client
        .properties()
        .atomic_type_usage(Type::new(StorageType::Atomic(FloatKind::F32.into())))
        .contains(AtomicUsage::Add)
}
