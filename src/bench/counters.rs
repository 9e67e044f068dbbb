//! What an update does besides arithmetic, counted: the autodiff graph's
//! nodes and the heap allocations.
//!
//! burn-autodiff numbers every tensor it creates, tracked or not, from one
//! process-wide counter: the difference across an update is the number of
//! autodiff-level tensors (operation outputs, and inputs brought in) it
//! made, which is its number of forward operations. Allocations are counted
//! by [`CountingAllocator`] when the binary installs it as its global
//! allocator (the `delaylab` binary does; tests do not, and read `None`).

use std::alloc::{GlobalAlloc, Layout};
use std::sync::atomic::{AtomicU64, Ordering};

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

/// A global allocator that counts the allocations of the one it wraps (a
/// relaxed atomic increment each: a few nanoseconds against an update's
/// milliseconds).
pub struct CountingAllocator<A>(pub A);

// SAFETY: every call is forwarded unchanged to the wrapped allocator.
unsafe impl<A: GlobalAlloc> GlobalAlloc for CountingAllocator<A> {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller's contract is passed on as it is.
        unsafe { self.0.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: as above.
        unsafe { self.0.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { self.0.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: as above.
        unsafe { self.0.realloc(ptr, layout, new_size) }
    }
}

/// Allocations so far, when [`CountingAllocator`] is the global allocator
/// (`None` otherwise: nothing was counted).
pub fn allocations() -> Option<u64> {
    let n = ALLOCATIONS.load(Ordering::Relaxed);
    (n > 0).then_some(n)
}

/// burn-autodiff's tensor numbering so far (each call takes one number).
pub fn autodiff_nodes() -> u64 {
    burn::backend::autodiff::NodeId::new().value
}

/// The counters at one moment; [`Counts::since`] gives the difference.
#[derive(Clone, Copy, Debug)]
pub struct Counts {
    nodes: u64,
    allocations: Option<u64>,
}

impl Counts {
    pub fn now() -> Self {
        Self {
            allocations: allocations(),
            nodes: autodiff_nodes(),
        }
    }

    /// (autodiff nodes, allocations) since `earlier` (the reading's own
    /// node not counted).
    pub fn since(earlier: Self) -> (u64, Option<u64>) {
        let now = Self::now();
        let nodes = now.nodes.saturating_sub(earlier.nodes + 1);
        let allocations = now
            .allocations
            .zip(earlier.allocations)
            .map(|(a, b)| a.saturating_sub(b));
        (nodes, allocations)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, Tensor};

    #[test]
    fn an_operation_under_autodiff_takes_a_node() {
        // Other tests create tensors on other threads at the same time, so
        // only a lower bound holds.
        let device = Device::flex().autodiff();
        let x = Tensor::<2>::ones([2, 2], &device).require_grad();
        let before = Counts::now();
        let y = x.clone().exp().sum();
        let (nodes, _) = Counts::since(before);
        assert!(nodes >= 2, "{nodes}");
        drop(y);
    }
}
