//! Quality metrics of a joint trajectory: tracking, smoothness (finite
//! differences at dt), joint-limit margin, velocity-limit use.

use rayon::prelude::*;

use crate::diff::Samples;
use crate::robot::Chain;

/// Mean and max of a quantity.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Stat {
    pub mean: f64,
    pub max: f64,
}

impl Stat {
    fn of(values: impl Iterator<Item = f64>) -> Self {
        let (mut sum, mut max, mut n) = (0.0, 0.0f64, 0usize);
        for v in values {
            sum += v;
            max = max.max(v);
            n += 1;
        }
        Self { mean: if n > 0 { sum / n as f64 } else { 0.0 }, max }
    }
}

/// Metrics over one set of frames.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Metrics {
    pub frames: usize,
    pub pos_err_mm: Stat,
    pub axis_err_deg: Stat,
    /// Peak |qdd| over frames and joints, rad/s^2.
    pub qdd_peak: f64,
    pub qddd_mean: f64,
    pub qddd_max: f64,
    /// The joint (index) of `qddd_max`.
    pub qddd_max_joint: usize,
    /// Closest approach to a joint limit, rad (negative: beyond it).
    pub limit_margin_rad: f64,
    /// The joint (index) of `limit_margin_rad`.
    pub limit_margin_joint: usize,
    /// max |qdot| / velocity limit.
    pub vel_limit_use: f64,
}

/// Metrics over image frames and over all frames.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct TrajectoryMetrics {
    pub image: Metrics,
    pub all: Metrics,
}

/// Per-frame joint derivatives by finite differences at dt: acceleration
/// (central), jerk (third difference over f-1..f+2).
pub struct Derivatives {
    pub qdd: Vec<f64>,
    pub qddd: Vec<f64>,
}

impl Derivatives {
    /// Max |derivative| over joints at every frame.
    pub fn of(q: &[f64], n: usize, dt: f64) -> Self {
        let s = Samples::new(q, n);
        let t = s.len();
        let (mut qdd, mut qddd) = (vec![0.0; t], vec![0.0; t]);
        qdd.par_iter_mut().zip(qddd.par_iter_mut()).enumerate().for_each(|(f, (qdd, qddd))| {
            for j in 0..n {
                if f >= 1 && f + 1 < t {
                    *qdd = f64::max(*qdd, (s.second(f - 1, j) / (dt * dt)).abs());
                }
                if f >= 1 && f + 2 < t {
                    *qddd = f64::max(*qddd, (s.third(f - 1, j) / (dt * dt * dt)).abs());
                }
            }
        });
        Self { qdd, qddd }
    }
}

/// Computes metrics of one trajectory `q` (T*n) with per-frame tracking
/// errors (m, rad) and an image mask.
pub fn trajectory_metrics(
    q: &[f64],
    chain: &Chain,
    dt: f64,
    pos_err_m: &[f64],
    axis_err_rad: &[f64],
    in_image: &[bool],
) -> TrajectoryMetrics {
    let n = chain.dofs();
    let d = Derivatives::of(q, n, dt);
    let t = q.len() / n;
    let margin = |f: usize, j: usize| {
        let l = chain.joints[j].limits;
        let v = q[f * n + j];
        (v - l.lower).min(l.upper - v)
    };
    let margin_at = |f: usize| (0..n).map(|j| margin(f, j)).fold(f64::INFINITY, f64::min);
    let margin_joint = |f: usize| (0..n).min_by(|&a, &b| margin(f, a).total_cmp(&margin(f, b))).unwrap_or(0);
    let samples = Samples::new(q, n);
    let jerk = |f: usize, j: usize| samples.third(f - 1, j).abs();
    let jerk_joint = |f: usize| {
        let inside = f >= 1 && f + 2 < t;
        inside.then(|| (0..n).max_by(|&a, &b| jerk(f, a).total_cmp(&jerk(f, b)))).flatten().unwrap_or(0)
    };
    let vel_use_at = |f: usize| {
        if f + 1 >= t {
            return 0.0;
        }
        (0..n).map(|j| (samples.first(f, j) / dt).abs() / chain.joints[j].limits.velocity).fold(0.0, f64::max)
    };
    let over = |select: &dyn Fn(usize) -> bool| {
        let frames: Vec<usize> = (0..t).filter(|&f| select(f)).collect();
        let qddd = Stat::of(frames.iter().map(|&f| d.qddd[f]));
        let jerk_frame = frames.iter().copied().max_by(|&a, &b| d.qddd[a].total_cmp(&d.qddd[b]));
        let margin_frame = frames.iter().copied().min_by(|&a, &b| margin_at(a).total_cmp(&margin_at(b)));
        Metrics {
            frames: frames.len(),
            pos_err_mm: Stat::of(frames.iter().map(|&f| pos_err_m[f] * 1e3)),
            axis_err_deg: Stat::of(frames.iter().map(|&f| axis_err_rad[f].to_degrees())),
            qdd_peak: frames.iter().map(|&f| d.qdd[f]).fold(0.0, f64::max),
            qddd_mean: qddd.mean,
            qddd_max: qddd.max,
            qddd_max_joint: jerk_frame.map_or(0, jerk_joint),
            limit_margin_rad: margin_frame.map_or(f64::INFINITY, margin_at),
            limit_margin_joint: margin_frame.map_or(0, margin_joint),
            vel_limit_use: frames.iter().map(|&f| vel_use_at(f)).fold(0.0, f64::max),
        }
    };
    let (image, all) = rayon::join(|| over(&|f| in_image[f]), || over(&|_| true));
    TrajectoryMetrics { image, all }
}
