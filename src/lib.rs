//! delaylab: reinforcement learning from delayed observations with world
//! models.
//!
//! The library holds everything; the `delaylab` binary is a thin command
//! line over it.

pub mod acting;
pub mod agent;
pub mod bench;
pub mod checkpoint;
pub mod command;
pub mod delay;
pub mod env;
pub mod episode;
pub mod eval;
pub mod input;
pub mod learner;
pub mod model;
pub mod names;
pub mod repl;
pub mod replay;
pub mod report;
pub mod scenario;
pub mod session;
pub mod strategy;
pub mod train;
pub mod tui;

/// Tells the allocators to keep freed memory for reuse. Training allocates
/// and frees large tensors all the time; by default both mimalloc (the
/// binary's allocator) and glibc's (MuJoCo's, and the tests') hand freed
/// blocks back to the kernel, which then faults them in again, zeroed: about
/// a tenth of an update (docs/performance.md). Call it first thing in `main`.
pub fn keep_freed_memory() {
    // mimalloc.h's `mi_option_purge_delay`: milliseconds before freed memory
    // is returned to the OS, -1 for never. libmimalloc-sys names no constant
    // for it.
    const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;
    // SAFETY: sets one of mimalloc's options, which it reads on its next
    // purge; no memory is touched.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) };
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets allocator parameters; it is called before
    // any other thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TOP_PAD, 256 << 20);
    }
}
