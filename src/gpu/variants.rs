//! Which shape of kernel a device runs: the portable kernels (register blocks,
//! no workgroup memory, no barriers: right for CPU drivers such as lavapipe,
//! which run a workgroup's invocations as loops and pay dearly for each
//! barrier) or the tiled ones (operands staged in workgroup memory, made for
//! discrete and integrated GPUs). Chosen from the adapter's type when the
//! device is created; `STA_TFM_KERNELS=portable|tiled` overrides the choice
//! for every device, and [`with_kernel_set`] for the calling thread (the
//! selftest runs every case under each set).

use crate::error::{Error, Result};
use std::cell::Cell;

/// The environment variable that overrides the adapter-based choice.
pub const KERNELS_ENV: &str = "STA_TFM_KERNELS";

/// A family of kernel variants.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum KernelSet {
    /// Register-blocked kernels without workgroup memory or barriers.
    Portable,
    /// Kernels that tile their operands through workgroup memory.
    Tiled,
}

impl KernelSet {
    /// Both sets, in the order the selftest runs them.
    pub const ALL: [KernelSet; 2] = [KernelSet::Portable, KernelSet::Tiled];

    /// Its name, as `STA_TFM_KERNELS` and `--kernels` spell it.
    pub fn name(self) -> &'static str {
        match self {
            KernelSet::Portable => "portable",
            KernelSet::Tiled => "tiled",
        }
    }

    /// The set an adapter of this type gets: portable on CPU adapters
    /// (lavapipe, SwiftShader, WARP), tiled on everything else.
    pub fn for_adapter(device_type: wgpu::DeviceType) -> KernelSet {
        match device_type {
            wgpu::DeviceType::Cpu => KernelSet::Portable,
            wgpu::DeviceType::DiscreteGpu
            | wgpu::DeviceType::IntegratedGpu
            | wgpu::DeviceType::VirtualGpu
            | wgpu::DeviceType::Other => KernelSet::Tiled,
        }
    }

    /// The set for a new device: `env` (the value of `STA_TFM_KERNELS`, if
    /// set and not empty) wins over the adapter's type.
    ///
    /// # Errors
    /// When `env` names no set.
    pub fn choose(device_type: wgpu::DeviceType, env: Option<&str>) -> Result<KernelSet> {
        match env.map(str::trim).filter(|v| !v.is_empty()) {
            None => Ok(KernelSet::for_adapter(device_type)),
            Some(v) => v.parse(),
        }
    }
}

impl std::str::FromStr for KernelSet {
    type Err = Error;
    fn from_str(s: &str) -> Result<KernelSet> {
        KernelSet::ALL
            .into_iter()
            .find(|k| k.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| {
                Error::Gpu(format!(
                    "{KERNELS_ENV}={s:?}: expected one of portable, tiled"
                ))
            })
    }
}

impl std::fmt::Display for KernelSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

thread_local! {
    static OVERRIDE: Cell<Option<KernelSet>> = const { Cell::new(None) };
}

/// Run `f` with every dispatch recorded on this thread using `set`, whatever
/// the device's own choice (restored afterwards, also on a panic).
pub fn with_kernel_set<T>(set: KernelSet, f: impl FnOnce() -> T) -> T {
    struct Restore(Option<KernelSet>);
    impl Drop for Restore {
        fn drop(&mut self) {
            OVERRIDE.with(|o| o.set(self.0));
        }
    }
    let _restore = Restore(OVERRIDE.with(|o| o.replace(Some(set))));
    f()
}

/// The calling thread's override, if inside [`with_kernel_set`].
pub(super) fn thread_override() -> Option<KernelSet> {
    OVERRIDE.with(Cell::get)
}

#[cfg(test)]
mod tests {
    use super::*;
    use wgpu::DeviceType;

    #[test]
    fn cpu_adapters_get_portable_kernels_and_gpus_tiled_ones() {
        assert_eq!(KernelSet::for_adapter(DeviceType::Cpu), KernelSet::Portable);
        for t in [
            DeviceType::DiscreteGpu,
            DeviceType::IntegratedGpu,
            DeviceType::VirtualGpu,
            DeviceType::Other,
        ] {
            assert_eq!(KernelSet::for_adapter(t), KernelSet::Tiled, "{t:?}");
        }
    }

    #[test]
    fn the_environment_overrides_the_adapter_type() {
        let choose = KernelSet::choose;
        assert_eq!(
            choose(DeviceType::Cpu, Some("tiled")).unwrap(),
            KernelSet::Tiled
        );
        assert_eq!(
            choose(DeviceType::DiscreteGpu, Some(" Portable ")).unwrap(),
            KernelSet::Portable
        );
        assert_eq!(
            choose(DeviceType::DiscreteGpu, Some("")).unwrap(),
            KernelSet::Tiled
        );
        let e = choose(DeviceType::Cpu, Some("fast"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("STA_TFM_KERNELS") && e.contains("portable, tiled"),
            "{e}"
        );
    }

    #[test]
    fn the_thread_override_nests_and_is_restored() {
        assert_eq!(thread_override(), None);
        with_kernel_set(KernelSet::Tiled, || {
            assert_eq!(thread_override(), Some(KernelSet::Tiled));
            with_kernel_set(KernelSet::Portable, || {
                assert_eq!(thread_override(), Some(KernelSet::Portable));
            });
            assert_eq!(thread_override(), Some(KernelSet::Tiled));
        });
        assert_eq!(thread_override(), None);
    }
}
