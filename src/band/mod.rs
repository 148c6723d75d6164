//! Block-tridiagonal storage: the one canonical shape every linear backend
//! works on. A bandwidth-k block band over frames is reblocked into
//! superblocks of k frames (m = k n), which makes it block tridiagonal.

pub mod kernels;

/// B independent SPD block-tridiagonal systems, each with `blocks`
/// superblocks of size `m`. Blocks are m x m, column-major: `diag[i]` is
/// D_i (both triangles stored), `lower[i]` is L_i = A(i+1, i) (the last one
/// of each trajectory is unused and zero).
#[derive(Debug, Clone)]
pub struct BlockTridiagonal {
    pub batch: usize,
    pub blocks: usize,
    /// Unknowns per frame (DoF); a superblock holds m / dofs frames.
    pub dofs: usize,
    pub m: usize,
    pub diag: Vec<f64>,
    pub lower: Vec<f64>,
}

impl BlockTridiagonal {
    pub fn zeros(batch: usize, blocks: usize, dofs: usize, frames_per_block: usize) -> Self {
        let m = dofs * frames_per_block;
        let len = batch * blocks * m * m;
        Self { batch, blocks, dofs, m, diag: vec![0.0; len], lower: vec![0.0; len] }
    }

    /// Unknowns per trajectory.
    pub fn dim(&self) -> usize {
        self.blocks * self.m
    }

    pub fn block_len(&self) -> usize {
        self.m * self.m
    }

    /// Range of block `i` of trajectory `b` in `diag` / `lower`.
    pub fn block_range(&self, b: usize, i: usize) -> std::ops::Range<usize> {
        let start = (b * self.blocks + i) * self.block_len();
        start..start + self.block_len()
    }

    /// Trajectory `b` as a dense symmetric matrix, row-major (tests, oracle).
    pub fn to_dense(&self, b: usize) -> Vec<f64> {
        let (m, dim) = (self.m, self.dim());
        let mut dense = vec![0.0; dim * dim];
        for i in 0..self.blocks {
            let d = &self.diag[self.block_range(b, i)];
            let l = &self.lower[self.block_range(b, i)];
            for c in 0..m {
                for r in 0..m {
                    dense[(i * m + r) * dim + i * m + c] = d[c * m + r];
                    if i + 1 < self.blocks {
                        let v = l[c * m + r];
                        dense[((i + 1) * m + r) * dim + i * m + c] = v;
                        dense[(i * m + c) * dim + (i + 1) * m + r] = v;
                    }
                }
            }
        }
        dense
    }
}
