"""The source NVRTC compiles for one kernel module, as the registry builds it
(Spec::prelude in src/solve/gpu/registry.rs, kernels/common.cuh, the module),
for the scripts that compile kernels outside engrave."""
from pathlib import Path

root = Path(__file__).resolve().parent.parent
MODULES = ("lm", "segments", "pcg")


def prelude(ndof, kfr, stencils, single):
    team = 2
    while team < ndof * kfr + 1:
        team *= 2
    tpb = 64 if team <= 16 else 32
    real = "float" if single else "double"
    return (f"#define NDOF {ndof}\n#define KFR {kfr}\n#define TEAM {team}\n#define TPB {tpb}\n#define CG_THREADS 512\n#define CG_ROWS 2\n"
            f"#define REAL {real}\n#define NSTENCIL {stencils}\n")


def module_source(module, ndof=7, kfr=2, stencils=2, single=False):
    """Module `module` for a specialization; by default the sample's (7 joints, 2 frames per block, 2 stencils, f64)."""
    common = (root / "kernels/common.cuh").read_text()
    return prelude(ndof, kfr, stencils, single) + common + (root / f"kernels/{module}.cu").read_text()
