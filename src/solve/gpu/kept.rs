//! A device solve kept between solves of problems of one shape (the
//! re-solves of `repose`): its buffers, kernels' graphs and page-locked
//! read-back stay, and the next solve only uploads its targets and start.

use std::any::Any;
use std::sync::Mutex;

use super::{DeviceSolve, GpuSettings};

/// Holds at most one device solve, of any joint count, for whoever owns it.
#[derive(Default)]
pub struct KeptSolve {
    slot: Mutex<Option<Box<dyn Any + Send>>>,
}

/// A device solve that may move to another thread while nobody uses it.
struct Parked<const N: usize>(DeviceSolve<'static, N>);

// SAFETY: the driver's objects a DeviceSolve holds (graphs, allocations,
// page-locked memory) belong to the process's context, not to a thread;
// CUDA asks only that a graph is not used from two threads at once, and a
// parked solve is owned by the slot's mutex until it is taken out whole.
// Every use binds the context to the calling thread (cudarc's calls, and
// DeviceSolve's drop).
unsafe impl<const N: usize> Send for Parked<N> {}

impl KeptSolve {
    /// The kept solve, taken out, where it has `N` joints and was set up
    /// with `settings`; a kept solve of another kind is dropped.
    pub(crate) fn take<const N: usize>(&self, settings: &GpuSettings) -> Option<DeviceSolve<'static, N>> {
        let kept = self.slot.lock().unwrap_or_else(|poisoned| poisoned.into_inner()).take()?;
        let Parked(solve) = *kept.downcast::<Parked<N>>().ok()?;
        solve.has_settings(settings).then_some(solve)
    }

    pub(crate) fn put<const N: usize>(&self, solve: DeviceSolve<'static, N>) {
        *self.slot.lock().unwrap_or_else(|poisoned| poisoned.into_inner()) = Some(Box::new(Parked(solve)));
    }
}
