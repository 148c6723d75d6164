//! pcg: block-Jacobi preconditioned conjugate gradients. The preconditioner
//! is the Cholesky factor of every superblock's (m x m) damped diagonal
//! block: it holds the couplings between a superblock's frames, and takes
//! half the CG steps of per-frame (n x n) blocks on the sample's windows.
//! The iteration is warm-started from the previous solution of each
//! trajectory, scaled to its best multiple, and stops per trajectory at a
//! relative residual tolerance or a step cap.

use rayon::prelude::*;

use super::{LinearSolver, SolveError, Solved, check_setting};
use crate::band::{BlockTridiagonal, kernels};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PcgSettings {
    /// Stop when |r| <= tolerance |rhs|.
    pub tolerance: f64,
    pub max_iterations: usize,
}

impl Default for PcgSettings {
    fn default() -> Self {
        Self { tolerance: 1e-6, max_iterations: 100 }
    }
}

impl PcgSettings {
    /// An error naming the first setting out of its range (the step cap
    /// also fits the device's 32-bit count).
    pub fn validate(&self) -> Result<(), SolveError> {
        let tol = self.tolerance;
        check_setting(tol > 0.0 && tol < 1.0, "pcg.tolerance", tol, "a fraction of |rhs|, 0 < value < 1")?;
        let steps = self.max_iterations;
        check_setting((1..=i32::MAX as usize).contains(&steps), "pcg.max_iterations", steps, "1 <= value < 2^31")
    }
}

pub struct Pcg {
    pub settings: PcgSettings,
    preconditioner: Vec<f64>,
    previous: Vec<f64>,
    r: Vec<f64>,
    z: Vec<f64>,
    p: Vec<f64>,
    ap: Vec<f64>,
}

impl Pcg {
    pub fn new(settings: PcgSettings) -> Self {
        Self {
            settings,
            preconditioner: Vec::new(),
            previous: Vec::new(),
            r: Vec::new(),
            z: Vec::new(),
            p: Vec::new(),
            ap: Vec::new(),
        }
    }
}

/// y = (A + lambda diag(A)) x for one trajectory. The damping is added as
/// lambda d x after the undamped product, not through
/// [`kernels::damp_diagonal`]: (1 + lambda) d x would round differently.
fn damped_matvec(a: &BlockTridiagonal, b: usize, lambda: f64, x: &[f64], y: &mut [f64]) {
    let m = a.m;
    y.par_chunks_mut(m).with_min_len(1024).enumerate().for_each(|(i, yi)| {
        yi.fill(0.0);
        let d = &a.diag[a.block_range(b, i)];
        kernels::gemv_add(m, d, &x[i * m..(i + 1) * m], yi);
        for j in 0..m {
            yi[j] += lambda * d[j * m + j] * x[i * m + j];
        }
        if i + 1 < a.blocks {
            kernels::gemv_t_add(m, &a.lower[a.block_range(b, i)], &x[(i + 1) * m..(i + 2) * m], yi);
        }
        if i > 0 {
            kernels::gemv_add(m, &a.lower[a.block_range(b, i - 1)], &x[(i - 1) * m..i * m], yi);
        }
    });
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.par_chunks(4096).zip(b.par_chunks(4096)).map(|(x, y)| x.iter().zip(y).map(|(p, q)| p * q).sum::<f64>()).sum()
}

impl Pcg {
    fn factor_preconditioner(&mut self, a: &BlockTridiagonal, b: usize, lambda: f64) -> Result<(), SolveError> {
        let m = a.m;
        self.preconditioner.resize(a.blocks * m * m, 0.0);
        self.preconditioner.par_chunks_mut(m * m).with_min_len(256).enumerate().try_for_each(|(i, pc)| {
            pc.copy_from_slice(&a.diag[a.block_range(b, i)]);
            kernels::damp_diagonal(m, pc, lambda);
            kernels::cholesky(m, pc).map_err(|p| SolveError::pivot(a, b, i, p.row, p.value))
        })
    }

    fn precondition(&self, m: usize, r: &[f64], z: &mut [f64]) {
        z.par_chunks_mut(m).zip(r.par_chunks(m)).zip(self.preconditioner.par_chunks(m * m)).with_min_len(256).for_each(
            |((zb, rb), pc)| {
                zb.copy_from_slice(rb);
                kernels::solve_lower(m, pc, zb);
                kernels::solve_lower_t(m, pc, zb);
            },
        );
    }
}

impl LinearSolver for Pcg {
    fn name(&self) -> &'static str {
        "pcg"
    }

    fn solve(&mut self, a: &mut BlockTridiagonal, lambda: &[f64], rhs: &[f64], x: &mut [f64]) -> Solved {
        self.settings.validate()?;
        let dim = a.dim();
        if self.previous.len() != rhs.len() {
            self.previous = vec![0.0; rhs.len()];
        }
        for v in [&mut self.r, &mut self.z, &mut self.p, &mut self.ap] {
            v.resize(dim, 0.0);
        }
        for b in 0..a.batch {
            self.factor_preconditioner(a, b, lambda[b])?;
            let (rb, xb) = (&rhs[b * dim..(b + 1) * dim], &mut x[b * dim..(b + 1) * dim]);
            xb.copy_from_slice(&self.previous[b * dim..(b + 1) * dim]);
            let mut ax = std::mem::take(&mut self.ap);
            damped_matvec(a, b, lambda[b], xb, &mut ax);
            // The best multiple of the last solution (in A's norm): never a
            // worse start than zero, which the unscaled one can be.
            let (xax, xb_dot) = (dot(xb, &ax), dot(xb, rb));
            let scale = if xax > 0.0 { xb_dot / xax } else { 0.0 };
            xb.par_iter_mut().for_each(|x| *x *= scale);
            self.r.par_iter_mut().zip(rb).zip(&ax).for_each(|((r, &bb), &q)| *r = bb - scale * q);
            self.ap = ax;
            let target = self.settings.tolerance * dot(rb, rb).sqrt();
            let mut z = std::mem::take(&mut self.z);
            self.precondition(a.m, &self.r, &mut z);
            self.p.copy_from_slice(&z);
            let mut rz = dot(&self.r, &z);
            let mut iterations = 0;
            while dot(&self.r, &self.r).sqrt() > target && iterations < self.settings.max_iterations {
                damped_matvec(a, b, lambda[b], &self.p, &mut self.ap);
                let pap = dot(&self.p, &self.ap);
                if pap.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                    break;
                }
                let alpha = rz / pap;
                xb.par_iter_mut().zip(&self.p).for_each(|(x, &p)| *x += alpha * p);
                self.r.par_iter_mut().zip(&self.ap).for_each(|(r, &q)| *r -= alpha * q);
                self.precondition(a.m, &self.r, &mut z);
                let rz_next = dot(&self.r, &z);
                let beta = rz_next / rz;
                rz = rz_next;
                self.p.par_iter_mut().zip(&z).for_each(|(p, &zz)| *p = zz + beta * *p);
                iterations += 1;
            }
            self.z = z;
            self.previous[b * dim..(b + 1) * dim].copy_from_slice(xb);
        }
        Ok(())
    }
}
