//! Pooled storage buffers. A `GpuBuffer` returns its wgpu buffer to the pool
//! when dropped; the next allocation of the same size reuses it. Reuse inside
//! one pending command encoder is safe because every command (uploads
//! included, see `Gpu::upload`) is recorded into that encoder in program
//! order, so the GPU sees the old reads before the new writes.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// Free buffers by byte size.
#[derive(Default, Debug)]
pub(crate) struct BufferPool {
    free: HashMap<u64, Vec<wgpu::Buffer>>,
    /// Buffers created since start (a pool miss).
    pub(crate) created: u64,
    /// Allocations served from the pool (a pool hit).
    pub(crate) reused: u64,
}

impl BufferPool {
    pub(crate) fn take(&mut self, size: u64) -> Option<wgpu::Buffer> {
        let b = self.free.get_mut(&size)?.pop()?;
        self.reused += 1;
        Some(b)
    }
    pub(crate) fn give(&mut self, size: u64, b: wgpu::Buffer) {
        self.free.entry(size).or_default().push(b);
    }
}

/// A device-resident f32 storage buffer of `len` elements.
pub struct GpuBuffer {
    pub(crate) buffer: Option<wgpu::Buffer>,
    /// Size in bytes of the underlying allocation (the pool key).
    pub(crate) alloc_bytes: u64,
    /// Number of f32 elements this buffer holds.
    pub(crate) len: usize,
    pub(crate) pool: Arc<Mutex<BufferPool>>,
}

impl GpuBuffer {
    pub(crate) fn raw(&self) -> &wgpu::Buffer {
        self.buffer.as_ref().expect("GpuBuffer used after drop")
    }
    /// Number of f32 elements.
    pub fn len(&self) -> usize {
        self.len
    }
    /// True when the buffer holds no elements.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl std::fmt::Debug for GpuBuffer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GpuBuffer({} f32)", self.len)
    }
}

impl Drop for GpuBuffer {
    fn drop(&mut self) {
        if let Some(b) = self.buffer.take() {
            if let Ok(mut p) = self.pool.lock() {
                p.give(self.alloc_bytes, b);
            }
        }
    }
}
