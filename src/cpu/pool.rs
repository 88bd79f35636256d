//! A pool of CPU tensor buffers, keyed by length. The CPU backend allocates
//! one buffer per op; a large fresh allocation comes from the OS as untouched
//! pages that the kernel must map and zero on first write (38% of a forward
//! pass before this pool, under glibc, and 20-35% under mimalloc). Tensors
//! hand their buffer back here when dropped, and the next op of the same size
//! (the next window, the next training step) reuses it while it is still
//! mapped and warm in cache.
//!
//! Buffers below [`MIN_POOLED`] floats bypass the pool (the allocator serves
//! those from its own caches), and at most [`CAP_BYTES`] are kept. A length
//! keeps at most as many buffers as it has been asked for: buffers no op
//! asks for (a weights file's tensors, dropped after each load) are freed,
//! not hoarded until the cap (the fuzz suite's repeated loads grew it by
//! 120 KiB per load).

use std::collections::HashMap;
use std::sync::Mutex;

/// Smallest buffer (in f32 values, 64 KiB) worth pooling.
pub const MIN_POOLED: usize = 16 * 1024;
/// Most bytes the pool keeps; buffers given back beyond that are freed.
pub const CAP_BYTES: usize = 4 << 30;

struct Pool {
    free: HashMap<usize, Vec<Vec<f32>>>,
    /// take() calls per length: at most this many buffers of a length are kept.
    asked: HashMap<usize, usize>,
    bytes: usize,
}

static POOL: Mutex<Option<Pool>> = Mutex::new(None);

fn with<T>(f: impl FnOnce(&mut Pool) -> T) -> T {
    let mut g = POOL.lock().unwrap_or_else(|e| e.into_inner());
    let p = g.get_or_insert_with(|| Pool {
        free: HashMap::new(),
        asked: HashMap::new(),
        bytes: 0,
    });
    f(p)
}

/// A buffer of `n` values whose contents are unspecified (left from an
/// earlier use, or zero): for outputs that the caller overwrites entirely.
pub fn take(n: usize) -> Vec<f32> {
    if n >= MIN_POOLED {
        let got = with(|p| {
            *p.asked.entry(n).or_insert(0) += 1;
            let v = p.free.get_mut(&n)?.pop()?;
            p.bytes -= n * 4;
            Some(v)
        });
        if let Some(v) = got {
            return v;
        }
    }
    vec![0.0; n]
}

/// A buffer of `n` zeros.
pub fn take_zeroed(n: usize) -> Vec<f32> {
    if n >= MIN_POOLED {
        let mut v = take(n);
        v.fill(0.0);
        v
    } else {
        vec![0.0; n]
    }
}

/// Return a buffer for reuse (freed instead when small or the pool is full).
pub fn give(v: Vec<f32>) {
    let n = v.len();
    if n < MIN_POOLED || v.capacity() != n {
        return;
    }
    with(|p| {
        let asked = p.asked.get(&n).copied().unwrap_or(0);
        let free = p.free.entry(n).or_default();
        if p.bytes + n * 4 <= CAP_BYTES && free.len() < asked {
            p.bytes += n * 4;
            free.push(v);
        }
    });
}

/// Free every pooled buffer and forget how often each length was asked for;
/// returns the bytes freed. For the end of a phase whose sizes will not come
/// again (the backbone cache's build: up to [`CAP_BYTES`] of buffers shaped for
/// the backbone, which the training steps after it never ask for).
pub fn release() -> usize {
    with(|p| {
        let freed = p.bytes;
        p.free.clear();
        p.asked.clear();
        p.bytes = 0;
        freed
    })
}

/// Bytes held by the pool now.
pub fn held_bytes() -> usize {
    with(|p| p.bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pool is one per process: these tests hold this while they look at it,
    /// so one test's release() cannot empty it under another's assertions.
    static SERIAL: Mutex<()> = Mutex::new(());
    fn serial() -> std::sync::MutexGuard<'static, ()> {
        SERIAL.lock().unwrap_or_else(|e| e.into_inner())
    }

    #[test]
    fn reuses_a_returned_buffer_of_the_same_length() {
        let _serial = serial();
        let n = MIN_POOLED + 12_345; // a length no other test uses
        let mut a = take(n);
        a[7] = 3.0;
        let ptr = a.as_ptr();
        give(a);
        let b = take(n);
        assert_eq!(b.as_ptr(), ptr, "the pooled buffer is handed out again");
        assert_eq!(b[7], 3.0, "take() leaves contents as they were");
        give(b);
        let z = take_zeroed(n);
        assert!(z.iter().all(|&v| v == 0.0));
        assert_eq!(take(5).len(), 5);
    }

    #[test]
    fn keeps_no_more_buffers_of_a_length_than_were_asked_for() {
        let _serial = serial();
        let n = MIN_POOLED + 54_321; // a length no other test uses
        let kept = |p: &Pool| p.free.get(&n).map_or(0, Vec::len);
        // Never asked for (a loaded tensor): freed on return.
        give(vec![1.0; n]);
        assert_eq!(with(|p| kept(p)), 0);
        // Asked for twice: two kept, a third freed.
        let (a, b) = (take(n), take(n));
        give(a);
        give(b);
        give(vec![2.0; n]);
        assert_eq!(with(|p| kept(p)), 2);
    }

    #[test]
    fn release_frees_what_is_held_and_forgets_the_lengths() {
        let _serial = serial();
        let n = MIN_POOLED + 33_333; // a length no other test uses
        let a = take(n);
        give(a);
        assert!(held_bytes() >= n * 4);
        assert!(release() >= n * 4);
        // Forgotten: a buffer of that length handed back now is not kept.
        give(vec![0.0; n]);
        assert_eq!(with(|p| p.free.get(&n).map_or(0, Vec::len)), 0);
    }
}
