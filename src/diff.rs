//! Finite differences of joint samples (sample-major, `dofs` joints per
//! sample): the one place their stencils are written, for the metrics, the
//! excitation maps, the programs' limit use and the reversal plot. Callers
//! scale by their own sample period.

/// Joint samples, sample-major.
#[derive(Clone, Copy)]
pub struct Samples<'a> {
    q: &'a [f64],
    dofs: usize,
}

impl<'a> Samples<'a> {
    pub fn new(q: &'a [f64], dofs: usize) -> Self {
        Self { q, dofs }
    }

    pub fn len(&self) -> usize {
        self.q.len() / self.dofs
    }

    pub fn is_empty(&self) -> bool {
        self.q.len() < self.dofs
    }

    #[inline]
    fn at(&self, k: usize, j: usize) -> f64 {
        self.q[k * self.dofs + j]
    }

    /// Joint `j`'s forward first difference from sample `k`: q[k+1] - q[k].
    #[inline]
    pub fn first(&self, k: usize, j: usize) -> f64 {
        self.at(k + 1, j) - self.at(k, j)
    }

    /// Forward second difference from `k`: q[k+2] - 2 q[k+1] + q[k].
    #[inline]
    pub fn second(&self, k: usize, j: usize) -> f64 {
        self.at(k + 2, j) - 2.0 * self.at(k + 1, j) + self.at(k, j)
    }

    /// Forward third difference from `k`: q[k+3] - 3 q[k+2] + 3 q[k+1] - q[k].
    #[inline]
    pub fn third(&self, k: usize, j: usize) -> f64 {
        self.at(k + 3, j) - 3.0 * self.at(k + 2, j) + 3.0 * self.at(k + 1, j) - self.at(k, j)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cubic's third difference is 6 c h^3 everywhere, its second 6 c h^2 (t + h).
    #[test]
    fn differences_of_a_cubic_are_exact() {
        let (c, h) = (0.5, 0.25);
        let q: Vec<f64> = (0..8).flat_map(|k| [c * (k as f64 * h).powi(3), 1.0]).collect();
        let s = Samples::new(&q, 2);
        assert_eq!(s.len(), 8);
        for k in 0..5 {
            let t = k as f64 * h;
            assert!((s.third(k, 0) - 6.0 * c * h.powi(3)).abs() < 1e-12);
            assert!((s.second(k, 0) - 6.0 * c * h * h * (t + h)).abs() < 1e-12);
            assert!((s.first(k, 0) - c * ((t + h).powi(3) - t.powi(3))).abs() < 1e-12);
            assert_eq!([s.first(k, 1), s.second(k, 1), s.third(k, 1)], [0.0; 3]);
        }
    }
}
