//! The time scaling s(t) as a chain of pieces (image cruises, ramps, speed curves), and its
//! uniform sampling at any rate.

use rayon::prelude::*;

use crate::diff::Samples;

use super::plan::Motion;
use super::spline::PathSpline;
use super::{JointRateLimits, JointUtilisation, RetimeError, positive};

/// Samples per parallel work item.
const CHUNK: usize = 4096;
/// Largest program, in stored values (samples x (dofs + 3)), that sampling will allocate.
const MAX_VALUES: f64 = 4.0e9;

/// One piece of s(t): `motion` starts at time t0 and path parameter s0.
#[derive(Clone, Debug)]
pub(crate) struct Segment {
    pub t0: f64,
    pub s0: f64,
    pub motion: Motion,
}

/// The time scaling s(t) of a path, with the path itself and its process channel, so that it
/// can be sampled at any rate.
pub struct TimeScaling {
    pub(crate) spline: PathSpline,
    pub(crate) in_image: Vec<bool>,
    pub(crate) power: Vec<f64>,
    pub(crate) segments: Vec<Segment>,
    /// Requested image speed, frames/s: dynamic power scales power by speed over this.
    pub(crate) sigma_requested: f64,
    pub(crate) dynamic_power: bool,
    /// The program ends at rest, so samples past the end may hold the last configuration.
    pub(crate) rest_end: bool,
}

/// A joint program sampled uniformly at `rate`: sample k is at t[k] = k / rate.
#[derive(Clone, Debug)]
pub struct Program {
    pub rate: f64,
    pub dofs: usize,
    pub t: Vec<f64>,
    /// Path parameter (frame index, fractional) of each sample.
    pub s: Vec<f64>,
    /// Samples x dofs, sample-major, radians.
    pub q: Vec<f64>,
    /// Process value of the frame nearest s, zero in overscan (scaled by speed with dynamic power).
    pub power: Vec<f64>,
}

impl TimeScaling {
    /// Seconds from the first to the last frame.
    pub fn duration(&self) -> f64 {
        self.segments.last().map_or(0.0, |g| g.t0 + g.motion.duration())
    }

    /// The samples at t = k / rate: their count, checked, and any run of
    /// them computed on its own (a long program is streamed, never held).
    /// The last sample is the last one not after the end, or, when the
    /// program ends at rest, the first one not before.
    pub fn sampling(&self, rate: f64) -> Result<Sampling<'_>, RetimeError> {
        positive("rate", rate)?;
        let dofs = self.spline.dofs();
        let steps = self.duration() * rate;
        let last = if self.rest_end { (steps - 1e-9).ceil() } else { (steps + 1e-9).floor() }.max(0.0);
        if (last + 1.0) * (dofs + 3) as f64 > MAX_VALUES {
            return Err(RetimeError::TooLarge { samples: last + 1.0, dofs, rate });
        }
        Ok(Sampling { scaling: self, rate, samples: last as usize + 1 })
    }

    /// Samples s(t), q(s(t)) and the power at t = k / rate, from the time scaling itself (so a
    /// 1 kHz program is exact, not interpolated from a coarser one).
    pub fn sample(&self, rate: f64) -> Result<Program, RetimeError> {
        let sampling = self.sampling(rate)?;
        let (n, dofs) = (sampling.len(), sampling.dofs());
        let mut t = vec![0.0; n];
        let mut s = vec![0.0; n];
        let mut q = vec![0.0; n * dofs];
        let mut power = vec![0.0; n];
        t.par_chunks_mut(CHUNK)
            .zip(s.par_chunks_mut(CHUNK))
            .zip(q.par_chunks_mut(CHUNK * dofs))
            .zip(power.par_chunks_mut(CHUNK))
            .enumerate()
            .for_each(|(c, (((tc, sc), qc), pc))| {
                sampling.run(c * CHUNK, tc.len(), |i, sample| {
                    (tc[i], sc[i], pc[i]) = (sample.t, sample.s, sample.power);
                    qc[i * dofs..(i + 1) * dofs].copy_from_slice(sample.q);
                });
            });
        Ok(Program { rate, dofs, t, s, q, power })
    }

    /// Power of the frame nearest s (its cell is [f - 1/2, f + 1/2)), zero off the image.
    #[inline]
    fn power_at(&self, s: f64, speed: f64) -> f64 {
        let f = ((s + 0.5).floor() as usize).min(self.in_image.len() - 1);
        if !self.in_image[f] {
            return 0.0;
        }
        if self.dynamic_power { self.power[f] * (speed / self.sigma_requested).min(1.0) } else { self.power[f] }
    }
}

/// One sample of a program: time (s), path parameter (frames), joints (rad), process value.
pub struct Sample<'a> {
    pub t: f64,
    pub s: f64,
    pub q: &'a [f64],
    pub power: f64,
}

/// A time scaling's samples at one rate ([`TimeScaling::sampling`]).
pub struct Sampling<'a> {
    scaling: &'a TimeScaling,
    rate: f64,
    samples: usize,
}

impl Sampling<'_> {
    pub fn len(&self) -> usize {
        self.samples
    }

    pub fn dofs(&self) -> usize {
        self.scaling.spline.dofs()
    }

    /// Samples `first`, `first + 1`, ... (`count` of them, within the
    /// program), each handed to `each` with its index in the run.
    pub fn run(&self, first: usize, count: usize, mut each: impl FnMut(usize, Sample)) {
        let (scaling, rate) = (self.scaling, self.rate);
        let segs = &scaling.segments;
        let end = scaling.spline.end();
        let mut q = vec![0.0; self.dofs()];
        let mut seg = segs.partition_point(|g| g.t0 <= first as f64 / rate).saturating_sub(1);
        for i in 0..count.min(self.samples.saturating_sub(first)) {
            let time = (first + i) as f64 / rate;
            while seg + 1 < segs.len() && segs[seg + 1].t0 <= time {
                seg += 1;
            }
            let g = &segs[seg];
            let st = g.motion.at(time - g.t0);
            let at = (g.s0 + st.s).clamp(0.0, end);
            scaling.spline.position(at, &mut q);
            each(i, Sample { t: time, s: at, q: &q, power: scaling.power_at(at, st.sd) });
        }
    }
}

impl Program {
    /// Peak |qdot|, |qddot|, |qdddot| over limit per joint, by first, second and third
    /// differences of the samples.
    pub fn utilisation(&self, limits: &JointRateLimits) -> Vec<JointUtilisation> {
        let (n, dofs) = (self.t.len(), self.dofs);
        let q = Samples::new(&self.q, dofs);
        let r = self.rate;
        let peaks = (0..n.div_ceil(CHUNK))
            .into_par_iter()
            .map(|c| {
                let mut p = vec![[0.0f64; 3]; dofs];
                for k in c * CHUNK..((c + 1) * CHUNK).min(n) {
                    for (j, pj) in p.iter_mut().enumerate() {
                        if k + 1 < n {
                            pj[0] = pj[0].max((q.first(k, j) * r).abs());
                        }
                        if k + 2 < n {
                            pj[1] = pj[1].max((q.second(k, j) * r * r).abs());
                        }
                        if k + 3 < n {
                            pj[2] = pj[2].max((q.third(k, j) * r * r * r).abs());
                        }
                    }
                }
                p
            })
            .reduce(
                || vec![[0.0; 3]; dofs],
                |a, b| a.iter().zip(&b).map(|(x, y)| [x[0].max(y[0]), x[1].max(y[1]), x[2].max(y[2])]).collect(),
            );
        peaks
            .iter()
            .enumerate()
            .map(|(j, p)| JointUtilisation {
                joint: j,
                velocity: p[0] / limits.velocity[j],
                acceleration: p[1] / limits.acceleration[j],
                jerk: p[2] / limits.jerk[j],
            })
            .collect()
    }

    /// Lowest path speed (frames/s) between consecutive samples over unbroken image frames.
    pub(crate) fn min_image_speed(&self, in_image: &[bool]) -> Option<f64> {
        let frame = |s: f64| ((s + 0.5).floor() as usize).min(in_image.len() - 1);
        self.s
            .windows(2)
            .filter(|w| in_image[frame(w[0])..=frame(w[1])].iter().all(|&b| b))
            .map(|w| (w[1] - w[0]) * self.rate)
            .min_by(f64::total_cmp)
    }
}
