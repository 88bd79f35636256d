//! `Tensor`: a shape plus f32 storage on the CPU backend or on a GPU.
//! Cloning is cheap (storage is reference counted); ops never mutate their
//! inputs, except the optimizer step, which updates parameters in place.

use crate::error::{Error, Result};
use crate::gpu::{DeviceRequest, Gpu, GpuBuffer};
use std::sync::Arc;

/// Where tensors live and kernels run.
#[derive(Clone, Debug)]
pub enum Device {
    /// The plain-Rust CPU backend (the reference implementation of every kernel).
    Cpu,
    /// A wgpu device running the WGSL kernels.
    Gpu(Arc<Gpu>),
}

impl Device {
    /// Open a device from a user's choice: `cpu`, `gpu` / `auto` (best adapter),
    /// or any other text, matched against adapter names.
    ///
    /// # Errors
    /// When a GPU was asked for and none matches.
    pub fn from_choice(choice: &str) -> Result<Device> {
        match choice.trim().to_lowercase().as_str() {
            "cpu" => Ok(Device::Cpu),
            "gpu" | "auto" | "" => Ok(Device::Gpu(Arc::new(Gpu::new(&DeviceRequest::Auto)?))),
            name => Ok(Device::Gpu(Arc::new(Gpu::new(&DeviceRequest::Named(
                name.to_string(),
            ))?))),
        }
    }

    /// The default device for checking kernels: `STA_TFM_DEVICE` if set (same
    /// values as `from_choice`), else the best GPU adapter (CPU adapters such as
    /// lavapipe included), else the CPU backend. The second value is a notice for
    /// the user when the choice fell back to the CPU.
    pub fn default_device() -> (Device, Option<String>) {
        let choice = std::env::var("STA_TFM_DEVICE").unwrap_or_default();
        match Device::from_choice(&choice) {
            Ok(d) => (d, None),
            Err(e) if choice.is_empty() => {
                (Device::Cpu, Some(format!("{e}; using the CPU backend")))
            }
            Err(e) => (
                Device::Cpu,
                Some(format!(
                    "STA_TFM_DEVICE={choice}: {e}; using the CPU backend"
                )),
            ),
        }
    }

    /// The default device for real work (training, inference): as
    /// [`Device::default_device`], except that when the best adapter runs on the
    /// host CPU (lavapipe, SwiftShader, WARP) the CPU backend is used instead,
    /// since its tuned GEMM is an order of magnitude faster there.
    pub fn default_compute_device() -> (Device, Option<String>) {
        let explicit = std::env::var("STA_TFM_DEVICE").is_ok_and(|c| !c.is_empty());
        let (d, notice) = Device::default_device();
        match &d {
            Device::Gpu(g) if !explicit && g.is_cpu_adapter() => (
                Device::Cpu,
                Some(format!("the only GPU adapter is a CPU driver ({}); using the faster CPU backend (pass --device gpu to use the adapter)", g.describe())),
            ),
            _ => (d, notice),
        }
    }

    /// A human-readable name ("cpu" or the adapter description).
    pub fn name(&self) -> String {
        match self {
            Device::Cpu => format!("cpu ({} threads)", rayon::current_num_threads()),
            Device::Gpu(g) => g.describe(),
        }
    }

    /// The GPU, if this is one.
    pub fn gpu(&self) -> Option<&Arc<Gpu>> {
        match self {
            Device::Gpu(g) => Some(g),
            Device::Cpu => None,
        }
    }

    /// Wait until all submitted work is done (no-op on the CPU).
    ///
    /// # Errors
    /// When the GPU reported an error.
    pub fn sync(&self) -> Result<()> {
        match self {
            Device::Cpu => Ok(()),
            Device::Gpu(g) => g.sync(),
        }
    }

    /// True when both are the CPU or the same GPU.
    pub fn same(&self, other: &Device) -> bool {
        match (self, other) {
            (Device::Cpu, Device::Cpu) => true,
            (Device::Gpu(a), Device::Gpu(b)) => Arc::ptr_eq(a, b),
            _ => false,
        }
    }
}

/// A CPU tensor's values; the buffer goes back to [`crate::cpu::pool`] when dropped.
#[derive(Debug)]
pub struct CpuData(Vec<f32>);

impl CpuData {
    fn new(v: Vec<f32>) -> CpuData {
        CpuData(v)
    }
    fn as_mut_slice(&mut self) -> &mut [f32] {
        &mut self.0
    }
}

impl std::ops::Deref for CpuData {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        &self.0
    }
}

impl std::ops::DerefMut for CpuData {
    fn deref_mut(&mut self) -> &mut [f32] {
        &mut self.0
    }
}

impl Clone for CpuData {
    fn clone(&self) -> CpuData {
        let mut v = crate::cpu::pool::take(self.0.len());
        v.copy_from_slice(&self.0);
        CpuData(v)
    }
}

impl Drop for CpuData {
    fn drop(&mut self) {
        crate::cpu::pool::give(std::mem::take(&mut self.0));
    }
}

/// Tensor storage.
#[derive(Clone, Debug)]
pub enum Storage {
    Cpu(Arc<CpuData>),
    Gpu { gpu: Arc<Gpu>, buf: Arc<GpuBuffer> },
}

/// A dense row-major f32 tensor.
#[derive(Clone, Debug)]
pub struct Tensor {
    shape: Vec<usize>,
    storage: Storage,
}

impl Tensor {
    /// A tensor from host data.
    ///
    /// # Errors
    /// When `data.len()` differs from the product of `shape`.
    pub fn from_vec(device: &Device, shape: &[usize], data: Vec<f32>) -> Result<Tensor> {
        let n: usize = shape.iter().product();
        if n != data.len() {
            return Err(Error::shape(
                "tensor",
                format!("shape {shape:?} needs {n} values, got {}", data.len()),
            ));
        }
        Ok(match device {
            Device::Cpu => Tensor {
                shape: shape.to_vec(),
                storage: Storage::Cpu(Arc::new(CpuData::new(data))),
            },
            Device::Gpu(g) => Tensor::from_gpu(g, shape, g.upload(&data)),
        })
    }

    /// A tensor of zeros.
    pub fn zeros(device: &Device, shape: &[usize]) -> Tensor {
        let n: usize = shape.iter().product();
        match device {
            Device::Cpu => Tensor {
                shape: shape.to_vec(),
                storage: Storage::Cpu(Arc::new(CpuData::new(crate::cpu::pool::take_zeroed(n)))),
            },
            Device::Gpu(g) => Tensor::from_gpu(g, shape, g.zeros(n)),
        }
    }

    /// A tensor filled with `v`.
    pub fn full(device: &Device, shape: &[usize], v: f32) -> Tensor {
        let n: usize = shape.iter().product();
        Tensor::from_vec(device, shape, vec![v; n]).expect("shape and data agree")
    }

    pub(crate) fn from_cpu(shape: &[usize], data: Vec<f32>) -> Tensor {
        debug_assert_eq!(shape.iter().product::<usize>(), data.len());
        Tensor {
            shape: shape.to_vec(),
            storage: Storage::Cpu(Arc::new(CpuData::new(data))),
        }
    }

    pub(crate) fn from_gpu(gpu: &Arc<Gpu>, shape: &[usize], buf: GpuBuffer) -> Tensor {
        debug_assert_eq!(shape.iter().product::<usize>(), buf.len());
        Tensor {
            shape: shape.to_vec(),
            storage: Storage::Gpu {
                gpu: gpu.clone(),
                buf: Arc::new(buf),
            },
        }
    }

    /// The shape.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }

    /// Size of the last axis (1 for a scalar).
    pub fn last_dim(&self) -> usize {
        self.shape.last().copied().unwrap_or(1)
    }

    /// The device the tensor lives on.
    pub fn device(&self) -> Device {
        match &self.storage {
            Storage::Cpu(_) => Device::Cpu,
            Storage::Gpu { gpu, .. } => Device::Gpu(gpu.clone()),
        }
    }

    /// The storage.
    pub fn storage(&self) -> &Storage {
        &self.storage
    }

    /// Host copy of the data (waits for the GPU).
    ///
    /// # Errors
    /// When the GPU readback fails.
    pub fn to_vec(&self) -> Result<Vec<f32>> {
        match &self.storage {
            Storage::Cpu(d) => Ok(d.to_vec()),
            Storage::Gpu { gpu, buf } => gpu.read(buf, 0, buf.len()),
        }
    }

    /// Copy to another device.
    ///
    /// # Errors
    /// When the GPU readback fails.
    pub fn to_device(&self, device: &Device) -> Result<Tensor> {
        if self.device().same(device) {
            return Ok(self.clone());
        }
        Tensor::from_vec(device, &self.shape, self.to_vec()?)
    }

    /// Same data, new shape.
    ///
    /// # Errors
    /// When the element counts differ.
    pub fn reshape(&self, shape: &[usize]) -> Result<Tensor> {
        let n: usize = shape.iter().product();
        if n != self.numel() {
            return Err(Error::shape(
                "reshape",
                format!("{:?} -> {shape:?} changes the element count", self.shape),
            ));
        }
        Ok(Tensor {
            shape: shape.to_vec(),
            storage: self.storage.clone(),
        })
    }

    /// The CPU data. Panics for GPU tensors (an engine bug: ops dispatch on the device first).
    pub(crate) fn cpu(&self) -> &[f32] {
        match &self.storage {
            Storage::Cpu(d) => d,
            Storage::Gpu { .. } => panic!("cpu data of a GPU tensor"),
        }
    }

    /// Mutable CPU data (copies if shared). Panics for GPU tensors.
    pub(crate) fn cpu_mut(&mut self) -> &mut [f32] {
        match &mut self.storage {
            Storage::Cpu(d) => Arc::make_mut(d).as_mut_slice(),
            Storage::Gpu { .. } => panic!("cpu data of a GPU tensor"),
        }
    }

    /// The GPU buffer. Panics for CPU tensors.
    pub(crate) fn buf(&self) -> &GpuBuffer {
        match &self.storage {
            Storage::Gpu { buf, .. } => buf,
            Storage::Cpu(_) => panic!("gpu buffer of a CPU tensor"),
        }
    }
}

/// Either the GPU shared by all `tensors`, or `None` when they are all on the CPU.
/// Panics when they are mixed (an engine bug).
pub(crate) fn common_gpu(op: &str, tensors: &[&Tensor]) -> Option<Arc<Gpu>> {
    let mut gpu: Option<Arc<Gpu>> = None;
    let mut cpu = false;
    for t in tensors {
        match &t.storage {
            Storage::Cpu(_) => cpu = true,
            Storage::Gpu { gpu: g, .. } => {
                if let Some(prev) = &gpu {
                    assert!(Arc::ptr_eq(prev, g), "{op}: tensors on different GPUs");
                }
                gpu = Some(g.clone());
            }
        }
    }
    assert!(!(cpu && gpu.is_some()), "{op}: CPU and GPU tensors mixed");
    gpu
}
