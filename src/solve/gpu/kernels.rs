//! The device kernels: one table of every kernel's name and module, which
//! the registry loads from and every launch names.

/// A module: one .cu file, compiled after the prelude and common.cuh.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Module {
    Lm,
    Segments,
    Pcg,
}

impl Module {
    /// Every module of a specialization, in the order the registry keeps them.
    pub const ALL: [Module; 3] = [Module::Lm, Module::Segments, Module::Pcg];

    pub fn file(self) -> &'static str {
        match self {
            Module::Lm => "kernels/lm.cu",
            Module::Segments => "kernels/segments.cu",
            Module::Pcg => "kernels/pcg.cu",
        }
    }

    pub fn source(self) -> &'static str {
        match self {
            Module::Lm => include_str!("../../../kernels/lm.cu"),
            Module::Segments => include_str!("../../../kernels/segments.cu"),
            Module::Pcg => include_str!("../../../kernels/pcg.cu"),
        }
    }

    /// Where this module is in [`Module::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}

/// A kernel (`extern "C" __global__` in its module).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Kernel {
    LmReset,
    FrameSystems,
    Evaluate,
    Accept,
    Backtrack,
    ConvergeCheck,
    ApplyStep,
    PerFrame,
    Approaches,
    FactorSegments,
    FactorChain,
    Combine,
    SolveSegments,
    SolveChain,
    CgRows,
    CgInvert,
    CgStart,
    CgScale,
    CgResidual,
    CgInit,
    CgMatvec,
    CgAlpha,
    CgUpdate,
    CgBeta,
    CgFused,
}

impl Kernel {
    /// Every kernel (loaded before a solve is captured as a graph).
    pub const ALL: [Kernel; 25] = [
        Kernel::LmReset,
        Kernel::FrameSystems,
        Kernel::Evaluate,
        Kernel::Accept,
        Kernel::Backtrack,
        Kernel::ConvergeCheck,
        Kernel::ApplyStep,
        Kernel::PerFrame,
        Kernel::Approaches,
        Kernel::FactorSegments,
        Kernel::FactorChain,
        Kernel::Combine,
        Kernel::SolveSegments,
        Kernel::SolveChain,
        Kernel::CgRows,
        Kernel::CgInvert,
        Kernel::CgStart,
        Kernel::CgScale,
        Kernel::CgResidual,
        Kernel::CgInit,
        Kernel::CgMatvec,
        Kernel::CgAlpha,
        Kernel::CgUpdate,
        Kernel::CgBeta,
        Kernel::CgFused,
    ];

    /// The table: the kernel's name in its module, and the module.
    fn entry(self) -> (&'static str, Module) {
        use Module::{Lm, Pcg, Segments};
        match self {
            Kernel::LmReset => ("lm_reset", Lm),
            Kernel::FrameSystems => ("frame_systems", Lm),
            Kernel::Evaluate => ("evaluate", Lm),
            Kernel::Accept => ("accept", Lm),
            Kernel::Backtrack => ("backtrack", Lm),
            Kernel::ConvergeCheck => ("converge_check", Lm),
            Kernel::ApplyStep => ("apply_step", Lm),
            Kernel::PerFrame => ("per_frame", Lm),
            Kernel::Approaches => ("approaches", Lm),
            Kernel::FactorSegments => ("factor_segments", Segments),
            Kernel::FactorChain => ("factor_chain", Segments),
            Kernel::Combine => ("combine", Segments),
            Kernel::SolveSegments => ("solve_segments", Segments),
            Kernel::SolveChain => ("solve_chain", Segments),
            Kernel::CgRows => ("cg_rows", Pcg),
            Kernel::CgInvert => ("cg_invert", Pcg),
            Kernel::CgStart => ("cg_start", Pcg),
            Kernel::CgScale => ("cg_scale", Pcg),
            Kernel::CgResidual => ("cg_residual", Pcg),
            Kernel::CgInit => ("cg_init", Pcg),
            Kernel::CgMatvec => ("cg_matvec", Pcg),
            Kernel::CgAlpha => ("cg_alpha", Pcg),
            Kernel::CgUpdate => ("cg_update", Pcg),
            Kernel::CgBeta => ("cg_beta", Pcg),
            Kernel::CgFused => ("cg_fused", Pcg),
        }
    }

    pub fn name(self) -> &'static str {
        self.entry().0
    }

    pub fn module(self) -> Module {
        self.entry().1
    }
}

/// Threads per block of the kernels that walk vectors.
pub(super) const VECTOR_THREADS: u32 = 256;

/// A 1-D grid of `n` threads, `per` to a block.
pub(super) fn grid(n: usize, per: usize) -> (u32, u32, u32) {
    (n.div_ceil(per).max(1) as u32, 1, 1)
}

/// Launches `kernel` (a [`Kernel`]) of specialization `spec` on the GPU's
/// stream with `grid` blocks of `block` threads and the given arguments.
macro_rules! launch {
    ($gpu:expr, $spec:expr, $kernel:expr, $grid:expr, $block:expr $(, $arg:expr)*) => {{
        let kernel: $crate::solve::gpu::kernels::Kernel = $kernel;
        let f = $gpu.registry.function($spec, kernel)?;
        let mut builder = $gpu.stream.launch_builder(&f);
        $( builder.arg($arg); )*
        let config = cudarc::driver::LaunchConfig {
            grid_dim: $grid,
            block_dim: ($block as u32, 1, 1),
            shared_mem_bytes: 0,
        };
        unsafe { builder.launch(config) }.map_err($crate::solve::gpu::GpuError::driver(kernel.name()))?;
    }};
}
pub(crate) use launch;

#[cfg(test)]
mod tests {
    use super::*;

    /// The table against the sources: every kernel is defined in its module
    /// under its name, and every kernel the modules define is in the table.
    #[test]
    fn the_table_names_every_kernel_of_every_module() {
        let mut defined = 0;
        for module in Module::ALL {
            assert_eq!(Module::ALL[module.index()], module);
            let source = module.source();
            let head = "extern \"C\" __global__ void ";
            for (at, _) in source.match_indices(head) {
                defined += 1;
                let mut rest = &source[at + head.len()..];
                if let Some(bounds) = rest.strip_prefix("__launch_bounds__(") {
                    rest = &bounds[bounds.find(')').unwrap() + 1..];
                }
                // Launch bounds the host defines (FACTOR_BOUNDS, SOLVE_BOUNDS).
                if let Some(macro_end) =
                    rest.find("_BOUNDS").filter(|&e| rest[..e].bytes().all(|c| c.is_ascii_uppercase() || c == b'_'))
                {
                    rest = &rest[macro_end + "_BOUNDS".len()..];
                }
                let name = rest.trim_start().split('(').next().unwrap();
                let kernel = Kernel::ALL.iter().find(|k| k.name() == name);
                assert_eq!(kernel.map(|k| k.module()), Some(module), "{name} of {}", module.file());
            }
        }
        assert_eq!(defined, Kernel::ALL.len(), "kernels defined in the modules vs the table");
    }
}
