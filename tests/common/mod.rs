//! Helpers shared by the test targets.

use engrave::band::BlockTridiagonal;
use rand::{Rng, rngs::StdRng};

/// A random SPD system; `triangular` couplings mimic the reblocked
/// joint-space stencils (upper triangular L), otherwise L is dense.
pub fn random_system(
    rng: &mut StdRng,
    batch: usize,
    blocks: usize,
    dofs: usize,
    k: usize,
    triangular: bool,
) -> BlockTridiagonal {
    let mut a = BlockTridiagonal::zeros(batch, blocks, dofs, k);
    let m = a.m;
    for b in 0..batch {
        for i in 0..blocks {
            let g: Vec<f64> = (0..m * m).map(|_| rng.random_range(-1.0..1.0)).collect();
            let range = a.block_range(b, i);
            let d = &mut a.diag[range.clone()];
            for c in 0..m {
                for r in 0..m {
                    d[c * m + r] = (0..m).map(|p| g[p * m + r] * g[p * m + c]).sum::<f64>();
                }
                d[c * m + c] += 2.0 * m as f64;
            }
            if i + 1 < blocks {
                let l = &mut a.lower[range];
                for c in 0..m {
                    for r in 0..m {
                        if !triangular || r <= c {
                            l[c * m + r] = rng.random_range(-1.0..1.0);
                        }
                    }
                }
            }
        }
    }
    a
}
