//! Device allocations with a running total (the report's device bytes).

use cudarc::driver::{CudaSlice, DevicePtr, DeviceRepr, ValidAsZeroBits};

use super::{Gpu, GpuError};

/// Allocations with a running total (the report's device bytes).
pub(super) struct Arena<'g> {
    pub(super) gpu: &'g Gpu,
    pub(super) bytes: usize,
}

impl<'g> Arena<'g> {
    pub(super) fn zeros<T: DeviceRepr + ValidAsZeroBits>(&mut self, len: usize) -> Result<CudaSlice<T>, GpuError> {
        let len = len.max(1);
        self.bytes += len * std::mem::size_of::<T>();
        self.gpu.stream.alloc_zeros::<T>(len).map_err(GpuError::driver("device allocation"))
    }

    pub(super) fn upload<T: DeviceRepr>(&mut self, data: &[T]) -> Result<CudaSlice<T>, GpuError> {
        self.bytes += std::mem::size_of_val(data);
        self.gpu.stream.clone_htod(data).map_err(GpuError::driver("upload"))
    }
}

pub(super) fn ptr<T>(gpu: &Gpu, s: &CudaSlice<T>) -> u64 {
    s.device_ptr(&gpu.stream).0
}
