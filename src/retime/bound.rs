//! A simple lower bound on the duration of any time scaling that keeps the image at sigma.
//!
//! The image takes its length over sigma. An overscan run takes at least, for every joint, the
//! time to cover its path length there with speed at most v and speed changing at most at a.
//! The joint stops wherever q'(s) changes sign (qdot = q' sdot), so the run splits into
//! monotone pieces with zero speed at the inner ends; at the run ends the speed is at most
//! |q'| sigma (zero at the program start and end). Piece lengths are measured between grid
//! points on either side of each reversal, which never exceeds the true length, so the sum of
//! the pieces' shortest times stays a lower bound. Runs and image spans are disjoint in time.

use rayon::prelude::*;

use super::spline::{Derivatives, PathSpline};

/// Grid points per frame for finding joint reversals.
const PER_FRAME: f64 = 8.0;

/// Seconds; `image_length` in frames, `overscan` the runs' [p0, p1] (an end at a path end is
/// at rest), limits unscaled.
pub(crate) fn lower_bound(
    spline: &PathSpline,
    image_length: f64,
    overscan: &[(f64, f64)],
    sigma: f64,
    velocity: &[f64],
    acceleration: &[f64],
) -> f64 {
    let end = spline.end();
    let turns: f64 = overscan
        .par_iter()
        .map(|&(p0, p1)| {
            let (rest0, rest1) = (p0 <= 0.0, p1 >= end);
            run_bound(spline, p0, p1, rest0, rest1, sigma, velocity, acceleration)
        })
        .sum();
    image_length / sigma + turns
}

#[allow(clippy::too_many_arguments)]
fn run_bound(
    spline: &PathSpline,
    p0: f64,
    p1: f64,
    rest0: bool,
    rest1: bool,
    sigma: f64,
    velocity: &[f64],
    acceleration: &[f64],
) -> f64 {
    let dofs = spline.dofs();
    let n = (((p1 - p0) * PER_FRAME).ceil() as usize).max(1);
    let mut ws = Derivatives::new(dofs);
    let mut q = vec![0.0; dofs];
    spline.position(p0, &mut q);
    spline.derivatives(p0, &mut ws);
    let mut start = q.clone();
    let mut speed: Vec<f64> = ws.d1.iter().map(|d| if rest0 { 0.0 } else { d.abs() * sigma }).collect();
    let mut slope = ws.d1.clone();
    let mut time = vec![0.0; dofs];
    for k in 1..=n {
        let s = p0 + (p1 - p0) * k as f64 / n as f64;
        spline.position(s, &mut q);
        spline.derivatives(s, &mut ws);
        for j in 0..dofs {
            let last = k == n;
            if last || ws.d1[j] * slope[j] < 0.0 {
                let exit = match (last, rest1) {
                    (false, _) | (true, true) => 0.0,
                    (true, false) => ws.d1[j].abs() * sigma,
                };
                time[j] += shortest((q[j] - start[j]).abs(), speed[j], exit, velocity[j], acceleration[j]);
                start[j] = q[j];
                speed[j] = 0.0;
            }
            if ws.d1[j] != 0.0 {
                slope[j] = ws.d1[j];
            }
        }
    }
    time.into_iter().fold(0.0, f64::max)
}

/// Shortest time to cover `length` with speed starting at most u0, ending at most u1, never
/// above v, changing at most at rate a: the area under min(u0 + a t, u1 + a (T - t), v) grows
/// with T, so bisect T on it.
fn shortest(length: f64, u0: f64, u1: f64, v: f64, a: f64) -> f64 {
    if length <= 0.0 {
        return 0.0;
    }
    let (u0, u1) = (u0.min(v), u1.min(v));
    let area = |t: f64| {
        let g = |x: f64| (u0 + a * x).min(u1 + a * (t - x)).min(v);
        let mut knots = [0.0, t, 0.5 * (u1 - u0 + a * t) / a, (v - u0) / a, t - (v - u1) / a];
        for k in &mut knots {
            *k = k.clamp(0.0, t);
        }
        knots.sort_by(f64::total_cmp);
        // g is linear between its kinks, so the trapezoid rule is exact.
        knots.windows(2).map(|w| 0.5 * (g(w[0]) + g(w[1])) * (w[1] - w[0])).sum::<f64>()
    };
    // The area never exceeds v T.
    let mut lo = length / v;
    if area(lo) >= length {
        return lo;
    }
    let mut hi = 2.0 * lo;
    while area(hi) < length {
        (lo, hi) = (hi, 2.0 * hi);
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if area(mid) >= length {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    lo
}
