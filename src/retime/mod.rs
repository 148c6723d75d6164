//! Jerk-limited time scaling ("retiming") of a solved joint path.
//!
//! The frames become a continuous path q(s), a natural cubic spline per joint with s the frame
//! index. A time scaling s(t) keeps the path speed at a constant sigma over every image run
//! (burn darkness depends on speed) and spends the slow-downs (or speed-ups) in the overscan
//! runs, where each turnaround gets a smooth profile (ramp, plateau, ramp, with jerk-limited
//! trapezoidal path acceleration in the ramps) whose plateau speed and ramp shape are searched for the shortest time that keeps
//! every joint within its velocity, acceleration and jerk limits. The joint derivatives are
//! qdot = q' sdot, qddot = q'' sdot^2 + q' sddot, qdddot = q''' sdot^3 + 3 q'' sdot sddot + q' sdddot.
//!
//! If an image run cannot hold the requested sigma, sigma drops for the whole job (the report
//! says by how much and what set it); with dynamic power the requested sigma is kept and only
//! the image spans that need it slow down, with the power scaled by speed over sigma there.
//!
//! Ends: a program that starts (ends) with overscan starts (ends) at rest, ramping inside that
//! run. One that starts (ends) inside the image starts (ends) at the image speed: the joints are
//! then moving at the first (last) sample, and bringing the arm to speed is left to the caller
//! (add overscan to the path to have it planned here).
//!
//! Frame f's cell is s in [f - 1/2, f + 1/2): the image cruise covers its frames' cells, so
//! every sample whose nearest frame is an image frame is at the image speed.

mod bound;
mod plan;
mod profile;
mod program;
mod spline;

use rayon::prelude::*;

use plan::{Binding, Limits, Path};
use profile::Profile;
use program::Segment;
use spline::PathSpline;

pub use program::{Program, TimeScaling};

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

/// Time-scales the path and samples it at `rate` Hz.
pub fn retime(input: &RetimeInput, rate: f64) -> Result<(TimeScaling, Program, RetimeReport), RetimeError> {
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
    if !input.dynamic_power {
        let (i, cap) = caps.iter().enumerate().fold((0, f64::INFINITY), |m, (i, &c)| if c < m.1 { (i, c) } else { m });
        if cap < sigma {
            let b = path.segment_binding(i);
            sigma = b.sigma;
            limiting = describe(&b, &format!("in the image at frame {}", b.s.round()));
        }
    }

    // Lowering sigma keeps every shape that passed passing (its rates scale by sigma, sigma^2,
    // sigma^3), so one retry at the short stretch's best sigma normally succeeds.
    let mut stretches = None;
    for _ in 0..8 {
        match plan::plan(&path, &overscan, &caps, sigma, input.dynamic_power) {
            Ok(s) => {
                stretches = Some(s);
                break;
            }
            Err(short) => {
                let b = short.binding;
                if !(b.sigma > 1e-9 * sigma_requested && b.sigma < sigma) {
                    return Err(RetimeError::Infeasible(describe(&b, &format!("at frame {}", b.s.round()))));
                }
                sigma = b.sigma;
                let (f0, f1) = (short.p0.round(), short.p1.round());
                limiting = describe(&b, &format!("in the stretch over frames {f0}..{f1} (at frame {})", b.s.round()));
            }
        }
    }
    let stretches =
        stretches.ok_or_else(|| RetimeError::Infeasible(format!("no plan after lowering the feed: {limiting}")))?;
    let slowed = stretches.iter().filter(|(st, _)| !st.overscan_only).count();
    if input.dynamic_power && slowed > 0 {
        limiting = format!("{limiting}; slowed in {slowed} image stretch(es) with power scaled");
    }

    // Chain image cruises and stretch profiles into s(t).
    let mut segments = Vec::with_capacity(2 * stretches.len() + 1);
    let (mut t, mut s) = (0.0, 0.0);
    let mut push = |profile: Profile, s0: f64, t: &mut f64| {
        segments.push(Segment { t0: *t, s0, profile });
        *t += profile.duration();
    };
    for (st, shape) in &stretches {
        if st.p0 > s {
            push(Profile::cruise(sigma, st.p0 - s), s, &mut t);
        }
        push(shape.scaled(sigma), st.p0, &mut t);
        s = st.p1;
    }
    if s < end {
        push(Profile::cruise(sigma, end - s), s, &mut t);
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
        rate,
        samples: program.t.len(),
    };
    Ok((scaling, program, report))
}
