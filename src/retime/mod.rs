//! Jerk-limited time scaling ("retiming") of a solved joint path.
//!
//! The frames become a continuous path q(s), a natural cubic spline per joint with s the frame
//! index. A time scaling s(t) keeps the path speed at a constant sigma over every image run
//! (burn darkness depends on speed) and spends the slow-downs, or speed-ups (up to 8 sigma)
//! where the joints allow them, in the overscan runs. A turnaround gets a speed curve in s: the
//! time-optimal one under the velocity and acceleration limits, smoothed to C2, with a limit
//! scale searched until the check with jerk passes. A lead-in from rest or a lead-out to rest
//! gets time-domain ramps with jerk-limited trapezoidal path acceleration, searched over plateau
//! speed, ramp length and ramp shape. Every candidate is checked at 98% of every joint limit on
//! a fine grid, with qdot = q' sdot, qddot = q'' sdot^2 + q' sddot and
//! qdddot = q''' sdot^3 + 3 q'' sdot sddot + q' sdddot; every join between pieces has continuous
//! sdot, sddot and sdddot.
//!
//! If an image run cannot hold the requested sigma, or a turnaround cannot (it must enter and
//! leave at sigma), sigma drops for the whole job; the report says by how much and what set it.
//! With dynamic power the requested sigma is kept and only the image spans that need it slow
//! down, with the power scaled by speed over the requested sigma there.
//!
//! Ends: a program that starts (ends) with overscan starts (ends) at rest, ramping inside that
//! run. One that starts (ends) inside the image starts (ends) at the image speed: the joints are
//! then moving at the first (last) sample, and bringing the arm to speed is left to the caller
//! (add overscan to the path to have it planned here).
//!
//! Frame f's cell is s in [f - 1/2, f + 1/2): the image cruise covers its frames' cells, so
//! every sample whose nearest frame is an image frame is at the image speed.

mod arc;
mod bound;
mod curve;
mod limits;
mod plan;
mod profile;
mod program;
mod spline;
mod tridiagonal;

use rayon::prelude::*;

use plan::{Binding, Limits, Motion, Path};
use profile::Profile;
use program::Segment;
use spline::PathSpline;

pub use arc::ArcLength;
pub use limits::{LimitSettings, LimitsError};
pub use program::{Program, Sample, Sampling, TimeScaling};

/// Per-joint limits: rad/s, rad/s^2, rad/s^3.
#[derive(Clone, Debug)]
pub struct JointRateLimits {
    pub velocity: Vec<f64>,
    pub acceleration: Vec<f64>,
    pub jerk: Vec<f64>,
}

/// A solved joint path and what retiming needs to know about it.
#[derive(Clone, Copy, Debug)]
pub struct RetimeInput<'a> {
    /// Frames x dofs, frame-major, radians.
    pub q: &'a [f64],
    pub dofs: usize,
    /// Nominal frame period, seconds.
    pub dt: f64,
    /// Per frame: an image pixel (true) or an overscan / turnaround frame (false).
    pub in_image: &'a [bool],
    /// Per frame process value in [0, 1].
    pub power: &'a [f64],
    pub limits: &'a JointRateLimits,
    /// Requested path speed relative to nominal (1.0: one frame per dt).
    pub feed: f64,
    /// Keep the requested feed where feasible and scale power by speed where it drops.
    pub dynamic_power: bool,
}

/// Peak finite-difference rate over limit, on the output samples.
#[derive(Clone, Debug, serde::Serialize)]
pub struct JointUtilisation {
    pub joint: usize,
    pub velocity: f64,
    pub acceleration: f64,
    pub jerk: f64,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct RetimeReport {
    pub duration_s: f64,
    pub feed_requested: f64,
    /// Image feed achieved (relative to nominal); with dynamic power, where it is not reduced.
    pub feed: f64,
    /// 1 - feed / feed_requested.
    pub feed_reduction: f64,
    pub dynamic_power: bool,
    /// Whether the feed is the same over the whole image (false only with dynamic power).
    pub feed_constant: bool,
    /// Lowest feed over the image, measured between consecutive output samples.
    pub feed_min: f64,
    /// Image at the achieved feed plus each overscan run's shortest joint traverse.
    pub lower_bound_s: f64,
    pub utilisation: Vec<JointUtilisation>,
    /// Which joint limit where set the feed, or "requested feed".
    pub limiting: String,
    /// The joint (index) of that limit, if a joint's.
    pub limiting_joint: Option<usize>,
    pub rate: f64,
    pub samples: usize,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RetimeError {
    #[error("the path has {frames} frames; retiming needs at least 2")]
    TooShort { frames: usize },
    #[error("{what} has length {got}, expected {expected}")]
    Length { what: &'static str, got: usize, expected: usize },
    #[error("q at frame {frame}, joint {joint} is {value}")]
    NonFinite { frame: usize, joint: usize, value: f64 },
    #[error("power at frame {frame} is {value}, outside [0, 1]")]
    Power { frame: usize, value: f64 },
    #[error("{what} must be positive and finite, got {value}")]
    NotPositive { what: String, value: f64 },
    #[error("{samples} samples of {dofs} joints at {rate} Hz is too large a program")]
    TooLarge { samples: f64, dofs: usize, rate: f64 },
    #[error("no feasible time scaling: {0}")]
    Infeasible(String),
}

pub(crate) fn positive(what: &str, value: f64) -> Result<(), RetimeError> {
    if value > 0.0 && value.is_finite() {
        Ok(())
    } else {
        Err(RetimeError::NotPositive { what: what.to_string(), value })
    }
}

fn validate(input: &RetimeInput, rate: f64) -> Result<usize, RetimeError> {
    let dofs = input.dofs;
    positive("dofs", dofs as f64)?;
    let lim = input.limits;
    for (what, values) in
        [("limits.velocity", &lim.velocity), ("limits.acceleration", &lim.acceleration), ("limits.jerk", &lim.jerk)]
    {
        if values.len() != dofs {
            return Err(RetimeError::Length { what, got: values.len(), expected: dofs });
        }
        for (j, &v) in values.iter().enumerate() {
            positive(&format!("{what}[{j}]"), v)?;
        }
    }
    positive("dt", input.dt)?;
    positive("feed", input.feed)?;
    positive("rate", rate)?;
    let frames = input.in_image.len();
    if frames < 2 {
        return Err(RetimeError::TooShort { frames });
    }
    if input.q.len() != frames * dofs {
        return Err(RetimeError::Length { what: "q", got: input.q.len(), expected: frames * dofs });
    }
    if input.power.len() != frames {
        return Err(RetimeError::Length { what: "power", got: input.power.len(), expected: frames });
    }
    if let Some(k) = input.q.iter().position(|x| !x.is_finite()) {
        return Err(RetimeError::NonFinite { frame: k / dofs, joint: k % dofs, value: input.q[k] });
    }
    if let Some(f) = input.power.iter().position(|p| !(0.0..=1.0).contains(p)) {
        return Err(RetimeError::Power { frame: f, value: input.power[f] });
    }
    Ok(frames)
}

/// Runs of equal `in_image`: (first frame, last frame, image).
fn runs(in_image: &[bool]) -> Vec<(usize, usize, bool)> {
    let mut out = Vec::new();
    let mut first = 0;
    for f in 1..=in_image.len() {
        if f == in_image.len() || in_image[f] != in_image[first] {
            out.push((first, f - 1, in_image[first]));
            first = f;
        }
    }
    out
}

fn describe(b: &Binding, place: &str) -> String {
    format!("joint {} {} {place}", b.joint, b.kind.name())
}

/// Replans with the limits lowered by what the samples overshoot, at most this often.
const REPLANS: usize = 3;

/// Time-scales the path and samples it at `rate` Hz. The plan bounds the
/// rates on a spline through the frames; where the sampled program still
/// overshoots a limit (a sharp path between knots), it is planned again
/// against limits lowered by the overshoot, and judged against the true ones.
pub fn retime(input: &RetimeInput, rate: f64) -> Result<(TimeScaling, Program, RetimeReport), RetimeError> {
    let mut planned = input.limits.clone();
    for attempt in 0..=REPLANS {
        let (scaling, program, mut report) = retime_once(&RetimeInput { limits: &planned, ..*input }, rate)?;
        report.utilisation = program.utilisation(input.limits);
        let over = |u: &JointUtilisation| u.velocity.max(u.acceleration).max(u.jerk);
        if attempt == REPLANS || report.utilisation.iter().all(|u| over(u) <= 1.0 + 1e-9) {
            return Ok((scaling, program, report));
        }
        // A little below the overshoot, so that the next plan lands inside.
        for u in &report.utilisation {
            let j = u.joint;
            planned.velocity[j] /= u.velocity.max(1.0) * 1.002;
            planned.acceleration[j] /= u.acceleration.max(1.0) * 1.002;
            planned.jerk[j] /= u.jerk.max(1.0) * 1.002;
        }
    }
    unreachable!("the last attempt returns")
}

fn retime_once(input: &RetimeInput, rate: f64) -> Result<(TimeScaling, Program, RetimeReport), RetimeError> {
    let frames = validate(input, rate)?;
    let lim = input.limits;
    let spline = PathSpline::new(input.q, input.dofs);
    let limits = Limits::new(&lim.velocity, &lim.acceleration, &lim.jerk);
    let path = Path { spline: &spline, limits: &limits, in_image: input.in_image };
    let end = spline.end();

    // Each run covers its frames' cells, clipped to the path.
    let cover = |first: usize, last: usize| ((first as f64 - 0.5).max(0.0), (last as f64 + 0.5).min(end));
    let all_runs = runs(input.in_image);
    let overscan: Vec<(f64, f64)> =
        all_runs.iter().filter(|r| !r.2).map(|&(first, last, _)| cover(first, last)).collect();
    let image_length: f64 = all_runs
        .iter()
        .filter(|r| r.2)
        .map(|&(first, last, _)| {
            let (p0, p1) = cover(first, last);
            p1 - p0
        })
        .sum();

    // Largest constant speed each image segment allows (a segment touching an image cell).
    let img = input.in_image;
    let caps: Vec<f64> = (0..frames - 1)
        .into_par_iter()
        .map(|i| if img[i] || img[i + 1] { path.segment_binding(i).sigma } else { f64::INFINITY })
        .collect();

    let sigma_requested = input.feed / input.dt;
    let mut sigma = sigma_requested;
    let mut limiting = "requested feed".to_string();
    let mut limiting_joint = None;
    if !input.dynamic_power {
        let (i, cap) = caps.iter().enumerate().fold((0, f64::INFINITY), |m, (i, &c)| if c < m.1 { (i, c) } else { m });
        if cap < sigma {
            let b = path.segment_binding(i);
            sigma = b.sigma;
            limiting = describe(&b, &format!("in the image at frame {}", b.s.round()));
            limiting_joint = Some(b.joint);
        }
    }

    let planned = plan::plan(&path, &overscan, &caps, sigma, input.dynamic_power);
    if let Some(short) = &planned.short {
        let b = &short.binding;
        if b.sigma.is_nan() || b.sigma <= 1e-9 * sigma_requested {
            return Err(RetimeError::Infeasible(describe(b, &format!("at frame {}", b.s.round()))));
        }
        let (f0, f1) = (short.p0.round(), short.p1.round());
        limiting = describe(b, &format!("in the stretch over frames {f0}..{f1} (at frame {})", b.s.round()));
        limiting_joint = Some(b.joint);
    }
    let sigma = planned.sigma;
    let stretches = planned.stretches;
    let slowed = stretches.iter().filter(|(st, _)| !st.overscan_only).count();
    if input.dynamic_power && slowed > 0 {
        limiting = format!("{limiting}; slowed in {slowed} image stretch(es), power scaled there");
    }

    // Chain image cruises and stretch motions into s(t).
    let mut segments = Vec::with_capacity(2 * stretches.len() + 1);
    let mut t = 0.0;
    let mut push = |motion: Motion, s0: f64| {
        let duration = motion.duration();
        segments.push(Segment { t0: t, s0, motion });
        t += duration;
    };
    let mut s = 0.0;
    for (st, motion) in &stretches {
        if st.p0 > s {
            push(Motion::Ramps(Profile::cruise(sigma, st.p0 - s)), s);
        }
        push(motion.scaled(sigma), st.p0);
        s = st.p1;
    }
    if s < end {
        push(Motion::Ramps(Profile::cruise(sigma, end - s)), s);
    }

    let lower_bound_s = bound::lower_bound(&spline, image_length, &overscan, sigma, &lim.velocity, &lim.acceleration);
    let scaling = TimeScaling {
        spline,
        in_image: input.in_image.to_vec(),
        power: input.power.to_vec(),
        segments,
        sigma_requested,
        dynamic_power: input.dynamic_power,
        rest_end: !input.in_image[frames - 1],
    };
    let program = scaling.sample(rate)?;
    let feed = sigma * input.dt;
    let report = RetimeReport {
        duration_s: scaling.duration(),
        feed_requested: input.feed,
        feed,
        feed_reduction: 1.0 - feed / input.feed,
        dynamic_power: input.dynamic_power,
        feed_constant: slowed == 0,
        feed_min: program.min_image_speed(input.in_image).map_or(feed, |v| v * input.dt),
        lower_bound_s,
        utilisation: program.utilisation(lim),
        limiting,
        limiting_joint,
        rate,
        samples: program.t.len(),
    };
    Ok((scaling, program, report))
}
