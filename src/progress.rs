//! Progress reporting for long steps; the binary draws it, the library only
//! reports.

/// Receives progress of long steps. Implementations must be cheap: `advance`
/// is called from worker threads.
pub trait Progress: Sync {
    /// A new stage of `total` steps (0: of unknown length).
    fn start(&self, stage: &str, total: u64);
    fn advance(&self, done: u64);
    fn finish(&self);
}

/// Reports nothing.
pub struct Silent;

impl Progress for Silent {
    fn start(&self, _stage: &str, _total: u64) {}
    fn advance(&self, _done: u64) {}
    fn finish(&self) {}
}
