//! What the device solve is asked to do: its linear backend, the LM and pcg
//! settings, spike's segment lengths and the band's precision.

use crate::solve::{LmSettings, PcgSettings, SolveError, check_setting};

/// Which linear backend runs on the device.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GpuBackend {
    /// Block Thomas, one team per trajectory.
    Direct,
    /// Parallel in time: segments, SPD reduced system solved recursively.
    Spike,
    /// Block-Jacobi preconditioned CG, device-side termination.
    Pcg,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpuSettings {
    pub backend: GpuBackend,
    pub lm: LmSettings,
    pub pcg: PcgSettings,
    /// spike: blocks per segment at the first level of the recursion.
    pub segment_length: usize,
    /// spike: blocks per segment at the deeper levels, which are few blocks
    /// and latency-bound (each level costs its segment length in serial steps).
    pub deep_segment_length: usize,
    /// Band and factors in f32 (for measuring what f64 buys).
    pub single: bool,
}

impl GpuSettings {
    pub fn new(backend: GpuBackend) -> Self {
        Self {
            backend,
            lm: LmSettings::default(),
            pcg: PcgSettings::default(),
            segment_length: 16,
            deep_segment_length: 4,
            single: false,
        }
    }

    /// An error naming the first setting of this backend out of its range.
    pub fn validate(&self) -> Result<(), SolveError> {
        self.lm.validate()?;
        match self.backend {
            GpuBackend::Direct => Ok(()),
            GpuBackend::Pcg => self.pcg.validate(),
            GpuBackend::Spike => {
                let why = "at least 2 (a segment holds an interior and a separator)";
                check_setting(self.segment_length >= 2, "gpu.segment_length", self.segment_length, why)?;
                check_setting(self.deep_segment_length >= 2, "gpu.deep_segment_length", self.deep_segment_length, why)
            }
        }
    }
}
