//! The only module that talks to wgpu's adapter, device, queue and poll.
//! Everything else records work through `Gpu::dispatch`, moves data with
//! `Gpu::upload` / `Gpu::read`, and never sees a wgpu handle.
//!
//! Execution model: every dispatch is recorded into one pending command
//! encoder; nothing is submitted until a readback (`read`) or an explicit
//! `flush`, so a whole forward + backward + optimizer step is one submission
//! with no readback between ops. Per-dispatch parameters live in a uniform
//! arena written with `queue.write_buffer` at distinct 256-byte slots, which
//! is correct because staged writes land before the submission that uses them.
//!
//! One file though near 620 lines: adapter choice, pipelines, buffers, uploads,
//! dispatch and readback are methods of the one `Gpu`, sharing its pending
//! encoder and pool under one lock order; the buffer pool is in buffer.rs.

mod buffer;
mod quiet;
pub mod shaders;
mod variants;

pub use buffer::GpuBuffer;
pub use quiet::{set_verbose, verbose};
pub use shaders::Shader;
pub use variants::{with_kernel_set, KernelSet, KERNELS_ENV};

use crate::error::{Error, Result};
use buffer::BufferPool;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// Workgroups per dimension allowed by WebGPU's default limit (and lavapipe).
pub const MAX_GROUPS_PER_DIM: u32 = 65535;
/// Bytes per uniform slot; >= every adapter's `min_uniform_buffer_offset_alignment`.
const UNIFORM_SLOT: u64 = 256;
/// Uniform slots per arena buffer.
const ARENA_SLOTS: u64 = 256;
/// Submit automatically after this many recorded dispatches (bounds encoder memory).
const AUTO_SUBMIT_DISPATCHES: u32 = 4096;

/// How the user asked for a device.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DeviceRequest {
    /// Best GPU adapter (discrete, then integrated, then CPU adapters like lavapipe).
    Auto,
    /// The first adapter whose name contains this text (case-insensitive).
    Named(String),
}

/// One line per adapter wgpu can see, for error messages and `selftest`.
pub fn list_adapters() -> Vec<String> {
    quiet::quietly(|| {
        let instance = new_instance();
        pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()))
    })
    .into_iter()
    .map(|a| {
        let i = a.get_info();
        format!("{} ({:?}, {:?})", i.name, i.device_type, i.backend)
    })
    .collect()
}

fn new_instance() -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    // GL adapters cannot run our compute shaders reliably; skip them.
    desc.backends = wgpu::Backends::VULKAN | wgpu::Backends::METAL | wgpu::Backends::DX12;
    wgpu::Instance::new(desc)
}

fn type_rank(t: wgpu::DeviceType) -> u32 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    }
}

struct Pending {
    encoder: Option<wgpu::CommandEncoder>,
    dispatches: u32,
    /// Uniform arena buffers; `arena_cursor` slots of the current batch are in use.
    arenas: Vec<wgpu::Buffer>,
    arena_cursor: u64,
}

/// Counters for benchmarks and tests.
#[derive(Clone, Copy, Debug, Default)]
pub struct GpuStats {
    pub submissions: u64,
    pub dispatches: u64,
    pub readbacks: u64,
    pub buffers_created: u64,
    pub buffers_reused: u64,
}

/// A wgpu device with its queue, pipeline cache, buffer pool and pending work.
pub struct Gpu {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    limits: wgpu::Limits,
    features: wgpu::Features,
    /// Compiled pipelines by shader file name.
    pipelines: Mutex<HashMap<&'static str, Arc<wgpu::ComputePipeline>>>,
    pool: Arc<Mutex<BufferPool>>,
    pending: Mutex<Pending>,
    first_error: Arc<Mutex<Option<String>>>,
    stats: Mutex<GpuStats>,
    /// Largest binding in bytes that launchers may use (the adapter's limit, or
    /// a smaller one set by tests to exercise the splitting paths).
    max_binding: Mutex<u64>,
    /// Mixed precision: matmuls use f16 arithmetic (matmul_f16.wgsl).
    mixed_precision: std::sync::atomic::AtomicBool,
    /// The kernel variants launchers pick (see [`KernelSet`]).
    kernels: KernelSet,
}

impl std::fmt::Debug for Gpu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Gpu({})", self.describe())
    }
}

/// A buffer range bound to one shader binding.
#[derive(Clone, Copy, Debug)]
pub struct Binding<'a> {
    pub buf: &'a GpuBuffer,
    /// Offset in f32 elements.
    pub offset: usize,
    /// Length in f32 elements (0 means "to the end").
    pub len: usize,
}

impl<'a> Binding<'a> {
    /// The whole buffer.
    pub fn all(buf: &'a GpuBuffer) -> Self {
        Binding {
            buf,
            offset: 0,
            len: buf.len,
        }
    }
    /// `len` elements starting at `offset`.
    pub fn range(buf: &'a GpuBuffer, offset: usize, len: usize) -> Self {
        Binding { buf, offset, len }
    }
}

impl Gpu {
    /// Open a device.
    ///
    /// # Errors
    /// When no adapter matches or the device cannot be created; the message
    /// lists the adapters that were found.
    pub fn new(request: &DeviceRequest) -> Result<Gpu> {
        quiet::quietly(|| Self::open(request))
    }

    fn open(request: &DeviceRequest) -> Result<Gpu> {
        let instance = new_instance();
        let mut adapters = pollster::block_on(instance.enumerate_adapters(
            wgpu::Backends::VULKAN | wgpu::Backends::METAL | wgpu::Backends::DX12,
        ));
        adapters.sort_by_key(|a| type_rank(a.get_info().device_type));
        let names: Vec<String> = adapters
            .iter()
            .map(|a| {
                let i = a.get_info();
                format!("{} ({:?})", i.name, i.device_type)
            })
            .collect();
        let adapter = match request {
            DeviceRequest::Auto => adapters.into_iter().next(),
            DeviceRequest::Named(n) => {
                let n = n.to_lowercase();
                adapters
                    .into_iter()
                    .find(|a| a.get_info().name.to_lowercase().contains(&n))
            }
        };
        let adapter = adapter.ok_or_else(|| {
            Error::Gpu(format!(
                "no GPU adapter matches {:?}; adapters found: [{}] (install a Vulkan driver, e.g. Debian's mesa-vulkan-drivers, or use --device cpu)",
                request,
                names.join(", ")
            ))
        })?;
        let info = adapter.get_info();
        let kernels =
            KernelSet::choose(info.device_type, std::env::var(KERNELS_ENV).ok().as_deref())?;
        let limits = adapter.limits();
        let features =
            adapter.features() & (wgpu::Features::SHADER_F16 | wgpu::Features::TIMESTAMP_QUERY);
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("sta-tfm"),
            required_features: features,
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| Error::Gpu(format!("creating a device on {}: {e}", info.name)))?;
        let first_error: Arc<Mutex<Option<String>>> = Arc::default();
        let sink = first_error.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            let mut s = sink.lock().unwrap();
            if s.is_none() {
                *s = Some(e.to_string());
            }
        }));
        let max_binding = limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size);
        Ok(Gpu {
            device,
            queue,
            info,
            limits,
            features,
            pipelines: Mutex::default(),
            pool: Arc::default(),
            pending: Mutex::new(Pending {
                encoder: None,
                dispatches: 0,
                arenas: Vec::new(),
                arena_cursor: 0,
            }),
            first_error,
            stats: Mutex::default(),
            max_binding: Mutex::new(max_binding),
            mixed_precision: std::sync::atomic::AtomicBool::new(false),
            kernels,
        })
    }

    /// "adapter name (device type, backend, driver)".
    pub fn describe(&self) -> String {
        format!(
            "{} ({:?}, {:?}{}{})",
            self.info.name,
            self.info.device_type,
            self.info.backend,
            if self.info.driver.is_empty() {
                ""
            } else {
                ", "
            },
            if self.info.driver_info.is_empty() {
                self.info.driver.clone()
            } else {
                format!("{} {}", self.info.driver, self.info.driver_info)
            }
        )
    }

    /// The kernel variants dispatches on this thread use: the thread's
    /// [`with_kernel_set`] override, else the device's choice (its adapter
    /// type, or `STA_TFM_KERNELS`).
    pub fn kernel_set(&self) -> KernelSet {
        variants::thread_override().unwrap_or(self.kernels)
    }

    /// The shader files compiled on this device so far, sorted (which
    /// variants the launchers actually dispatched).
    pub fn compiled_shaders(&self) -> Vec<&'static str> {
        let mut v: Vec<&'static str> = self.pipelines.lock().unwrap().keys().copied().collect();
        v.sort_unstable();
        v
    }

    /// True for adapters that run on the host CPU (lavapipe, SwiftShader, WARP).
    pub fn is_cpu_adapter(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// Switch mixed precision (f16 products, f32 accumulation and storage in
    /// every matmul, forward and backward) on or off for this device.
    ///
    /// # Errors
    /// When switching on and the adapter lacks `SHADER_F16`.
    pub fn set_mixed_precision(&self, on: bool) -> crate::error::Result<()> {
        if on && !self.has_f16() {
            return Err(crate::error::Error::Invalid(format!("{}: mixed precision needs the SHADER_F16 feature, which this adapter lacks; use --precision f32", self.info.name)));
        }
        self.mixed_precision
            .store(on, std::sync::atomic::Ordering::Relaxed);
        Ok(())
    }

    /// True while mixed precision is on.
    pub fn mixed_precision(&self) -> bool {
        self.mixed_precision
            .load(std::sync::atomic::Ordering::Relaxed)
    }

    /// True when `SHADER_F16` was enabled on this device.
    pub fn has_f16(&self) -> bool {
        self.features.contains(wgpu::Features::SHADER_F16)
    }

    /// The device limits in force (the adapter's own limits).
    pub fn limits(&self) -> &wgpu::Limits {
        &self.limits
    }

    /// Largest single binding, in bytes, that launchers may use.
    pub fn max_binding_bytes(&self) -> u64 {
        *self.max_binding.lock().unwrap()
    }

    /// Lower the binding-size cap (never above the adapter's), so tests can
    /// exercise the code that splits large tensors over several dispatches.
    pub fn set_max_binding_bytes(&self, bytes: u64) {
        let hw = self
            .limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size);
        *self.max_binding.lock().unwrap() = bytes.min(hw).max(1024);
    }

    /// Offset alignment for storage bindings, in f32 elements.
    pub fn offset_align_elems(&self) -> usize {
        (self.limits.min_storage_buffer_offset_alignment as usize / 4).max(1)
    }

    /// Counters since the device was opened.
    pub fn stats(&self) -> GpuStats {
        let mut s = *self.stats.lock().unwrap();
        let p = self.pool.lock().unwrap();
        s.buffers_created = p.created;
        s.buffers_reused = p.reused;
        s
    }

    /// An uninitialised buffer of `len` f32 (contents are whatever the pool held).
    pub fn alloc(&self, len: usize) -> GpuBuffer {
        // Round to 16 bytes so vec4 views and copies stay legal; never zero-sized.
        let bytes = ((len.max(1) * 4) as u64).div_ceil(16) * 16;
        let reused = self.pool.lock().unwrap().take(bytes);
        let buffer = reused.unwrap_or_else(|| {
            self.pool.lock().unwrap().created += 1;
            self.device.create_buffer(&wgpu::BufferDescriptor {
                label: None,
                size: bytes,
                usage: wgpu::BufferUsages::STORAGE
                    | wgpu::BufferUsages::COPY_SRC
                    | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        });
        GpuBuffer {
            buffer: Some(buffer),
            alloc_bytes: bytes,
            len,
            pool: self.pool.clone(),
        }
    }

    /// A buffer of `len` zeros (cleared in the pending encoder).
    pub fn zeros(&self, len: usize) -> GpuBuffer {
        let b = self.alloc(len);
        self.with_encoder(|e| e.clear_buffer(b.raw(), 0, None));
        b
    }

    /// Copy host data into a new buffer. The copy is recorded into the pending
    /// encoder (not `queue.write_buffer`), so it is ordered with the kernels.
    pub fn upload(&self, data: &[f32]) -> GpuBuffer {
        let b = self.alloc(data.len());
        if !data.is_empty() {
            let mut bytes: Vec<u8> = bytemuck::cast_slice(data).to_vec();
            bytes.resize(b.alloc_bytes as usize, 0);
            let staging = wgpu::util::DeviceExt::create_buffer_init(
                &self.device,
                &wgpu::util::BufferInitDescriptor {
                    label: None,
                    contents: &bytes,
                    usage: wgpu::BufferUsages::COPY_SRC,
                },
            );
            self.with_encoder(|e| e.copy_buffer_to_buffer(&staging, 0, b.raw(), 0, b.alloc_bytes));
        }
        b
    }

    /// Copy `src[src_off..src_off+len]` into `dst[dst_off..]` (f32 elements,
    /// offsets and length multiples of 1; wgpu needs 4-byte alignment only).
    pub fn copy(
        &self,
        src: &GpuBuffer,
        src_off: usize,
        dst: &GpuBuffer,
        dst_off: usize,
        len: usize,
    ) {
        if len == 0 {
            return;
        }
        self.with_encoder(|e| {
            e.copy_buffer_to_buffer(
                src.raw(),
                (src_off * 4) as u64,
                dst.raw(),
                (dst_off * 4) as u64,
                (len * 4) as u64,
            )
        });
    }

    fn with_encoder<R>(&self, f: impl FnOnce(&mut wgpu::CommandEncoder) -> R) -> R {
        let mut p = self.pending.lock().unwrap();
        let enc = p.encoder.get_or_insert_with(|| {
            self.device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None })
        });
        f(enc)
    }

    fn pipeline(&self, shader: &'static Shader) -> Arc<wgpu::ComputePipeline> {
        if let Some(p) = self.pipelines.lock().unwrap().get(shader.file) {
            return p.clone();
        }
        let module = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(shader.file),
                source: wgpu::ShaderSource::Wgsl(shader.source()),
            });
        let p = Arc::new(
            self.device
                .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(shader.file),
                    layout: None,
                    module: &module,
                    entry_point: Some("main"),
                    compilation_options: Default::default(),
                    cache: None,
                }),
        );
        self.pipelines
            .lock()
            .unwrap()
            .insert(shader.file, p.clone());
        p
    }

    /// Record one dispatch of `kernel`. `bindings` take binding slots 0..n in
    /// order; `params` (a `#[repr(C)]` Pod struct, at most 256 bytes) is bound
    /// as the uniform at slot n. `groups` is the total number of workgroups,
    /// folded here into x/y so no dimension passes 65535; shaders rebuild the
    /// linear index as `wid.x + wid.y * nwg.x` and bounds-check it.
    pub fn dispatch<P: bytemuck::Pod>(
        &self,
        kernel: impl Into<&'static Shader>,
        bindings: &[Binding],
        params: &P,
        groups: u32,
    ) {
        if groups == 0 {
            return;
        }
        let shader = kernel.into();
        let pipeline = self.pipeline(shader);
        let bytes = bytemuck::bytes_of(params);
        assert!(
            bytes.len() as u64 <= UNIFORM_SLOT,
            "{}: params exceed one uniform slot",
            shader.file
        );
        let mut p = self.pending.lock().unwrap();
        // Uniform slot.
        let slot = p.arena_cursor;
        p.arena_cursor += 1;
        let arena_idx = (slot / ARENA_SLOTS) as usize;
        while p.arenas.len() <= arena_idx {
            let b = self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("uniform arena"),
                size: UNIFORM_SLOT * ARENA_SLOTS,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            p.arenas.push(b);
        }
        let uoff = (slot % ARENA_SLOTS) * UNIFORM_SLOT;
        let mut padded = [0u8; UNIFORM_SLOT as usize];
        padded[..bytes.len()].copy_from_slice(bytes);
        self.queue.write_buffer(&p.arenas[arena_idx], uoff, &padded);

        let layout = pipeline.get_bind_group_layout(0);
        let mut entries: Vec<wgpu::BindGroupEntry> = bindings
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let len = if b.len == 0 {
                    b.buf.len - b.offset
                } else {
                    b.len
                };
                debug_assert!(
                    b.offset + len <= b.buf.len,
                    "{}: binding {i} out of range",
                    shader.file
                );
                // Whole 16-byte units (inside the allocation, which alloc
                // rounds to 16 bytes): a window may also be bound as vec4
                // (the tiled matmul's operands), whose minimum binding is 16
                // bytes. No shader reads arrayLength, so the few extra
                // elements change nothing.
                let size = ((len.max(1) * 4) as u64).div_ceil(16) * 16;
                wgpu::BindGroupEntry {
                    binding: i as u32,
                    resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: b.buf.raw(),
                        offset: (b.offset * 4) as u64,
                        size: Some(
                            std::num::NonZeroU64::new(
                                size.min(b.buf.alloc_bytes - (b.offset * 4) as u64),
                            )
                            .unwrap(),
                        ),
                    }),
                }
            })
            .collect();
        entries.push(wgpu::BindGroupEntry {
            binding: bindings.len() as u32,
            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer: &p.arenas[arena_idx],
                offset: uoff,
                size: Some(std::num::NonZeroU64::new(UNIFORM_SLOT).unwrap()),
            }),
        });
        let bg = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &layout,
            entries: &entries,
        });
        let (gx, gy) = fold_groups(groups);
        let enc = p.encoder.get_or_insert_with(|| {
            self.device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None })
        });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: None,
                timestamp_writes: None,
            });
            pass.set_pipeline(&pipeline);
            pass.set_bind_group(0, &bg, &[]);
            pass.dispatch_workgroups(gx, gy, 1);
        }
        p.dispatches += 1;
        self.stats.lock().unwrap().dispatches += 1;
        if p.dispatches >= AUTO_SUBMIT_DISPATCHES || p.arena_cursor >= ARENA_SLOTS * 64 {
            self.submit_locked(&mut p);
        }
    }

    fn submit_locked(&self, p: &mut Pending) -> Option<wgpu::SubmissionIndex> {
        let enc = p.encoder.take()?;
        p.dispatches = 0;
        p.arena_cursor = 0;
        self.stats.lock().unwrap().submissions += 1;
        Some(self.queue.submit([enc.finish()]))
    }

    /// Submit all pending work (does not wait).
    pub fn flush(&self) {
        let mut p = self.pending.lock().unwrap();
        self.submit_locked(&mut p);
    }

    /// Submit pending work and wait for the device to finish it.
    ///
    /// # Errors
    /// When the device reported a validation or out-of-memory error.
    pub fn sync(&self) -> Result<()> {
        self.flush();
        if let Err(e) = self.device.poll(wgpu::PollType::Wait {
            submission_index: None,
            timeout: None,
        }) {
            self.check_error()?;
            return Err(Error::Gpu(format!("waiting for the device: {e}")));
        }
        self.check_error()
    }

    /// The first error the device reported, if any.
    pub fn check_error(&self) -> Result<()> {
        match self.first_error.lock().unwrap().clone() {
            Some(e) => Err(Error::Gpu(e)),
            None => Ok(()),
        }
    }

    /// Read `len` f32 starting at element `offset` back to the host. Submits
    /// all pending work first; this is the only place the host waits.
    ///
    /// # Errors
    /// When mapping fails or the device reported an error.
    pub fn read(&self, buf: &GpuBuffer, offset: usize, len: usize) -> Result<Vec<f32>> {
        if len == 0 {
            return Ok(Vec::new());
        }
        let bytes = ((len * 4) as u64).div_ceil(4) * 4;
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        self.with_encoder(|e| {
            e.copy_buffer_to_buffer(buf.raw(), (offset * 4) as u64, &staging, 0, bytes)
        });
        let idx = {
            let mut p = self.pending.lock().unwrap();
            self.submit_locked(&mut p)
        };
        self.stats.lock().unwrap().readbacks += 1;
        let (tx, rx) = std::sync::mpsc::channel();
        staging.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        if let Err(e) = self.device.poll(wgpu::PollType::Wait {
            submission_index: idx,
            timeout: None,
        }) {
            self.check_error()?;
            return Err(Error::Gpu(format!("waiting for readback: {e}")));
        }
        rx.recv()
            .map_err(|_| Error::Gpu("readback callback never ran".into()))?
            .map_err(|e| Error::Gpu(format!("mapping readback buffer: {e}")))?;
        self.check_error()?;
        let view = staging
            .get_mapped_range(..)
            .map_err(|e| Error::Gpu(format!("{e:?}")))?;
        let out: Vec<f32> = bytemuck::cast_slice(&view[..len * 4]).to_vec();
        drop(view);
        staging.unmap();
        Ok(out)
    }
}

/// Fold a 1-D count of workgroups into (x, y) with x, y <= 65535.
pub fn fold_groups(groups: u32) -> (u32, u32) {
    if groups <= MAX_GROUPS_PER_DIM {
        (groups, 1)
    } else {
        (MAX_GROUPS_PER_DIM, groups.div_ceil(MAX_GROUPS_PER_DIM))
    }
}

/// Workgroups needed for `items` invocations at `wg` invocations per group.
pub fn groups_for(items: usize, wg: usize) -> u32 {
    u32::try_from(items.div_ceil(wg)).expect("dispatch larger than 2^32 workgroups")
}
