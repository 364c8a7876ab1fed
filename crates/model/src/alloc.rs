//! Allocator settings for training and inference.
//!
//! Each op of the CPU backend allocates its output afresh, and the channel stage's
//! tensors are tens of megabytes ([B·V·N, 3d] is 39 MB at B = 8, V = 64). glibc
//! serves every block over 32 MB with a new `mmap` and unmaps it on free, so each
//! such output faults in all of its pages again: a [51,200 × 64] · [64 × 192]
//! product took 0.035 s this way against 0.020 s from reused memory (measured on
//! the development machine). [`reuse_freed_memory`] keeps large blocks on the heap
//! and the heap from shrinking, so freed buffers are reused. (mimalloc as the
//! global allocator was tried and bought about 5 %, as it returns freed pages too.)

/// Keeps freed memory for reuse (glibc on Linux; a no-op elsewhere). Call it once,
/// at the start of `main`, before any threads allocate. The cost: the process
/// keeps its peak heap until it exits.
pub fn reuse_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator parameters; it is called before
    // other threads exist, and invalid values are rejected, not undefined.
    unsafe {
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
        libc::mallopt(libc::M_TOP_PAD, 256 << 20);
    }
}
