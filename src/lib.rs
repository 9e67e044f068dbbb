//! delaylab: reinforcement learning from delayed observations with world
//! models.
//!
//! The library holds everything; the `delaylab` binary is a thin command
//! line over it.

pub mod agent;
pub mod bench;
pub mod checkpoint;
pub mod command;
pub mod delay;
pub mod env;
pub mod eval;
pub mod input;
pub mod model;
pub mod repl;
pub mod replay;
pub mod report;
pub mod scenario;
pub mod session;
pub mod strategy;
pub mod train;
pub mod tui;

/// Tells the C allocator to keep freed memory for reuse. Training allocates
/// and frees large tensors all the time; glibc's defaults hand big blocks
/// back to the kernel and fault them in again, which costs about a tenth of
/// an update (docs/performance.md). A no-op on other C libraries.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets allocator parameters; it is called before
    // any other thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
        libc::mallopt(libc::M_TOP_PAD, 256 << 20);
    }
}
