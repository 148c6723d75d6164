//! Retiming: limits by finite differences of the output, constant image feed, duration against
//! the lower bound, feed reduction and dynamic power, resampling, bad inputs.

use engrave::retime::{JointRateLimits, Program, RetimeError, RetimeInput, RetimeReport, retime};
use rand::{Rng, SeedableRng, rngs::StdRng};

const DT: f64 = 1.0 / 120.0;
const DOFS: usize = 7;

/// A finite difference of order k over h is the mean of the k-th derivative weighted by a
/// B-spline kernel (non-negative, unit mass), so it never exceeds the continuous peak, which
/// planning holds at 98% of each limit. The 1% allowance covers rounding only.
const LIMIT_TOL: f64 = 1.01;

fn fr3() -> JointRateLimits {
    JointRateLimits {
        velocity: vec![2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26],
        acceleration: vec![10.0; DOFS],
        jerk: vec![5000.0; DOFS],
    }
}

struct Job {
    q: Vec<f64>,
    in_image: Vec<bool>,
    power: Vec<f64>,
    limits: JointRateLimits,
}

impl Job {
    fn input(&self, feed: f64, dynamic_power: bool) -> RetimeInput<'_> {
        RetimeInput {
            q: &self.q,
            dofs: DOFS,
            dt: DT,
            in_image: &self.in_image,
            power: &self.power,
            limits: &self.limits,
            feed,
            dynamic_power,
        }
    }

    fn frames(&self) -> usize {
        self.in_image.len()
    }
}

fn quintic(u: f64) -> f64 {
    u * u * u * (10.0 + u * (-15.0 + 6.0 * u))
}

/// A raster like the real one: rows of `width` image frames, 2 x `overscan` turnaround frames
/// between rows in which the raster coordinate x overshoots the row end and comes back (the
/// joints reverse), the row coordinate y steps smoothly, and `overscan` lead-in / lead-out frames.
fn serpentine(rows: usize, width: usize, overscan: usize, seed: u64) -> Job {
    let mut rng = StdRng::seed_from_u64(seed);
    let k0 = 1.0 / (width - 1) as f64;
    let period = (2 * overscan + 1) as f64;
    let (mut xs, mut ys, mut in_image) = (Vec::new(), Vec::new(), Vec::new());
    for u in 0..overscan {
        xs.push(-k0 * (overscan - u) as f64);
        ys.push(0.0);
        in_image.push(false);
    }
    for r in 0..rows {
        let y = r as f64 / (rows - 1).max(1) as f64;
        let dir = if r % 2 == 0 { 1.0 } else { -1.0 };
        let x_end = if r % 2 == 0 { 1.0 } else { 0.0 };
        for c in 0..width {
            let x = c as f64 * k0;
            xs.push(if dir > 0.0 { x } else { 1.0 - x });
            ys.push(y);
            in_image.push(true);
        }
        let turns = if r + 1 < rows { 2 * overscan } else { overscan };
        for u in 1..=turns {
            let u = u as f64;
            if r + 1 < rows {
                let y1 = (r + 1) as f64 / (rows - 1) as f64;
                xs.push(x_end + dir * k0 * period / std::f64::consts::PI * (std::f64::consts::PI * u / period).sin());
                ys.push(y + (y1 - y) * quintic(u / period));
            } else {
                xs.push(x_end + dir * k0 * u);
                ys.push(y);
            }
            in_image.push(false);
        }
    }
    let a = [1.28, -0.8, 0.64, 0.96, -1.44, 0.8, 1.76];
    let b = [0.3, 0.5, -0.4, 0.2, 0.1, -0.3, 0.2];
    let g = [0.1, -0.05, 0.1, 0.0, 0.15, -0.1, 0.05];
    let e = [0.1, 0.05, -0.1, 0.2, 0.0, 0.1, -0.05];
    let c: Vec<f64> = (0..DOFS).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut q = Vec::with_capacity(xs.len() * DOFS);
    for (&x, &y) in xs.iter().zip(&ys) {
        for j in 0..DOFS {
            q.push(c[j] + a[j] * x + b[j] * y + g[j] * x * x + e[j] * x * y);
        }
    }
    let power = in_image.iter().map(|&i| if i { rng.random_range(0.2..1.0) } else { 0.0 }).collect();
    Job { q, in_image, power, limits: fr3() }
}

/// Sum of sinusoids per joint over a random serpentine structure, with random limits.
fn random_job(seed: u64) -> Job {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut in_image = Vec::new();
    if rng.random_bool(0.5) {
        in_image.extend(std::iter::repeat_n(false, rng.random_range(16..40)));
    }
    let rows = rng.random_range(4..9);
    for r in 0..rows {
        in_image.extend(std::iter::repeat_n(true, rng.random_range(300..600)));
        if r + 1 < rows || rng.random_bool(0.5) {
            in_image.extend(std::iter::repeat_n(false, rng.random_range(16..40)));
        }
    }
    let frames = in_image.len();
    let mut q = vec![0.0; frames * DOFS];
    for j in 0..DOFS {
        let c = rng.random_range(-1.0..1.0);
        let waves: Vec<(f64, f64, f64)> = (0..3)
            .map(|_| {
                let period: f64 = rng.random_range(150.0..1500.0);
                // Peak joint speed of this wave at the nominal pace, rad/s.
                let speed: f64 = rng.random_range(0.05..0.8);
                let amp = speed * period / (2.0 * std::f64::consts::PI * 120.0);
                (amp, 2.0 * std::f64::consts::PI / period, rng.random_range(0.0..6.3))
            })
            .collect();
        for f in 0..frames {
            q[f * DOFS + j] = c + waves.iter().map(|&(a, w, p)| a * (w * f as f64 + p).sin()).sum::<f64>();
        }
    }
    let limits = JointRateLimits {
        velocity: (0..DOFS).map(|_| rng.random_range(1.5..3.0)).collect(),
        acceleration: (0..DOFS).map(|_| rng.random_range(4.0..12.0)).collect(),
        jerk: (0..DOFS).map(|_| 10f64.powf(rng.random_range(2.5..3.7))).collect(),
    };
    let power = in_image.iter().map(|&i| if i { rng.random_range(0.2..1.0) } else { 0.0 }).collect();
    Job { q, in_image, power, limits }
}

/// Peak |first|, |second|, |third| difference rates over limit, over all joints, for samples
/// `q` (frames x DOFS) at `rate`.
fn peak_use(q: &[f64], rate: f64, limits: &JointRateLimits) -> [f64; 3] {
    let n = q.len() / DOFS;
    let mut peak = [0.0f64; 3];
    for j in 0..DOFS {
        let x = |k: usize| q[k * DOFS + j];
        for k in 0..n {
            if k + 1 < n {
                peak[0] = peak[0].max(((x(k + 1) - x(k)) * rate).abs() / limits.velocity[j]);
            }
            if k + 2 < n {
                peak[1] =
                    peak[1].max(((x(k + 2) - 2.0 * x(k + 1) + x(k)) * rate * rate).abs() / limits.acceleration[j]);
            }
            if k + 3 < n {
                let d3 = x(k + 3) - 3.0 * x(k + 2) + 3.0 * x(k + 1) - x(k);
                peak[2] = peak[2].max((d3 * rate * rate * rate).abs() / limits.jerk[j]);
            }
        }
    }
    peak
}

fn assert_within_limits(p: &Program, limits: &JointRateLimits, what: &str) {
    let peak = peak_use(&p.q, p.rate, limits);
    assert!(peak.iter().all(|&u| u <= LIMIT_TOL), "{what} at {} Hz: peak use (v, a, j) = {peak:?}", p.rate);
}

fn frame_of(s: f64, frames: usize) -> usize {
    ((s + 0.5).floor() as usize).min(frames - 1)
}

/// Path speed (frames/s) between consecutive samples over unbroken image frames.
fn image_speeds<'a>(p: &'a Program, in_image: &'a [bool]) -> impl Iterator<Item = (usize, f64)> + 'a {
    p.s.windows(2).enumerate().filter_map(move |(k, w)| {
        let (f0, f1) = (frame_of(w[0], in_image.len()), frame_of(w[1], in_image.len()));
        in_image[f0..=f1].iter().all(|&b| b).then_some((k, (w[1] - w[0]) * p.rate))
    })
}

fn assert_constant_feed(p: &Program, job: &Job, report: &RetimeReport) {
    let sigma = report.feed / DT;
    let mut count = 0;
    for (k, v) in image_speeds(p, &job.in_image) {
        assert!((v / sigma - 1.0).abs() < 0.01, "image speed {v} frames/s at sample {k}, feed speed {sigma}");
        count += 1;
    }
    assert!(count > p.t.len() / 2, "only {count} of {} samples in the image", p.t.len());
}

/// The samples lie on the path at their s: within the gap between the cubic through the frames
/// and the chord, at most 3/8 of the largest second difference.
fn assert_on_path(p: &Program, job: &Job) {
    let frames = job.frames();
    for j in 0..DOFS {
        let x = |f: usize| job.q[f * DOFS + j];
        let d2 = (1..frames - 1).map(|f| (x(f - 1) - 2.0 * x(f) + x(f + 1)).abs()).fold(0.0, f64::max);
        for (k, &s) in p.s.iter().enumerate() {
            let i = (s.floor() as usize).min(frames - 2);
            let chord = x(i) + (s - i as f64) * (x(i + 1) - x(i));
            let err = (p.q[k * DOFS + j] - chord).abs();
            assert!(err <= 0.375 * d2 + 1e-9, "joint {j} sample {k} at s = {s}: {err} off the chord");
        }
    }
}

fn assert_power(p: &Program, job: &Job) {
    for (k, &s) in p.s.iter().enumerate() {
        let f = frame_of(s, job.frames());
        let want = if job.in_image[f] { job.power[f] } else { 0.0 };
        assert_eq!(p.power[k], want, "power at sample {k} (frame {f})");
    }
}

fn assert_near_bound(report: &RetimeReport, what: &str) {
    let ratio = report.duration_s / report.lower_bound_s;
    assert!(
        (1.0..=1.1).contains(&ratio),
        "{what}: duration {} s vs lower bound {} s",
        report.duration_s,
        report.lower_bound_s
    );
}

#[test]
fn serpentine_turnarounds_are_slowed_within_limits() {
    let job = serpentine(6, 200, 16, 1);
    // Taken one frame per dt, the reversals break the acceleration limit: retiming must act.
    let nominal = peak_use(&job.q, 1.0 / DT, &job.limits);
    assert!(nominal[1] > 1.2, "nominal pace should break the acceleration limit: {nominal:?}");

    let (scaling, p, report) = retime(&job.input(1.0, false), 120.0).unwrap();
    assert_eq!(report.feed, 1.0, "{report:?}");
    assert!(report.feed_constant);
    assert_within_limits(&p, &job.limits, "serpentine");
    assert_constant_feed(&p, &job, &report);
    assert_on_path(&p, &job);
    assert_power(&p, &job);
    assert_near_bound(&report, "serpentine");
    assert!(report.utilisation.iter().any(|u| u.acceleration > 0.9), "turnarounds should use the acceleration limit");

    // Starts and ends at rest at the first and last frames.
    let fast = scaling.sample(1000.0).unwrap();
    assert_within_limits(&fast, &job.limits, "serpentine");
    let n = fast.t.len();
    for j in 0..DOFS {
        assert!((fast.q[j] - job.q[j]).abs() < 1e-12);
        assert!((fast.q[(n - 1) * DOFS + j] - job.q[(job.frames() - 1) * DOFS + j]).abs() < 1e-12);
        let v0 = (fast.q[DOFS + j] - fast.q[j]) * 1000.0;
        let v1 = (fast.q[(n - 1) * DOFS + j] - fast.q[(n - 2) * DOFS + j]) * 1000.0;
        assert!(v0.abs() < 1e-3 && v1.abs() < 1e-3, "joint {j} start / end speed {v0}, {v1}");
    }
}

#[test]
fn random_paths_keep_limits_feed_and_bound() {
    for seed in 0..12 {
        let job = random_job(100 + seed);
        let feed = StdRng::seed_from_u64(seed).random_range(0.8..1.6);
        let (_, p, report) = retime(&job.input(feed, false), 120.0).unwrap();
        let what = format!("seed {seed}");
        assert!(report.feed <= feed && report.feed > 0.0, "{what}: {report:?}");
        assert_within_limits(&p, &job.limits, &what);
        assert_constant_feed(&p, &job, &report);
        assert_on_path(&p, &job);
        assert_power(&p, &job);
        assert_near_bound(&report, &what);
    }
}

#[test]
fn jerk_limits_bind_and_hold() {
    let mut job = serpentine(6, 200, 16, 6);
    job.limits.jerk = vec![150.0; DOFS];
    let nominal = peak_use(&job.q, 1.0 / DT, &job.limits);
    assert!(nominal[2] > 1.2, "nominal pace should break the jerk limit: {nominal:?}");
    let (scaling, p, report) = retime(&job.input(1.0, false), 120.0).unwrap();
    assert_within_limits(&p, &job.limits, "jerk");
    assert_within_limits(&scaling.sample(1000.0).unwrap(), &job.limits, "jerk");
    assert!(report.utilisation.iter().any(|u| u.jerk > 0.9), "jerk should bind: {:?}", report.utilisation);
    assert_constant_feed(&p, &job, &report);
    assert_near_bound(&report, "jerk");
}

#[test]
fn too_fast_a_feed_is_lowered_for_the_whole_job() {
    let job = serpentine(4, 200, 16, 2);
    let (_, p, report) = retime(&job.input(2.5, false), 120.0).unwrap();
    assert!(report.feed < 2.5 && report.feed_reduction > 0.0, "{report:?}");
    assert!((report.feed_reduction - (1.0 - report.feed / 2.5)).abs() < 1e-12);
    assert!(report.limiting.contains("joint"), "{}", report.limiting);
    assert!(report.feed_constant);
    assert_within_limits(&p, &job.limits, "lowered feed");
    assert_constant_feed(&p, &job, &report);
    assert_near_bound(&report, "lowered feed");
}

/// A serpentine with a fast wiggle of joint 1 in the middle of row 2.
fn wiggly() -> (Job, usize) {
    let mut job = serpentine(6, 200, 16, 3);
    let centre = 16 + 2 * (200 + 32) + 100;
    for f in 0..job.frames() {
        let z = (f as f64 - centre as f64) / 6.0;
        job.q[f * DOFS + 1] += 0.25 * (-z * z).exp();
    }
    (job, centre)
}

#[test]
fn dynamic_power_slows_only_where_needed_and_scales_power() {
    let (job, centre) = wiggly();
    let (_, constant_p, constant) = retime(&job.input(1.0, false), 120.0).unwrap();
    assert!(constant.feed < 0.9, "the wiggle should lower a constant feed: {constant:?}");
    assert_within_limits(&constant_p, &job.limits, "constant");
    assert_near_bound(&constant, "constant");

    let (scaling, p, report) = retime(&job.input(1.0, true), 120.0).unwrap();
    assert_eq!(report.feed, 1.0, "{report:?}");
    assert!(!report.feed_constant && report.feed_min < 0.9, "{report:?}");
    assert!(report.duration_s < constant.duration_s, "{} vs {}", report.duration_s, constant.duration_s);
    assert_within_limits(&p, &job.limits, "dynamic");
    assert_near_bound(&report, "dynamic");
    let fast = scaling.sample(1000.0).unwrap();
    assert_within_limits(&fast, &job.limits, "dynamic");

    // Power is the frame's power times local speed over the requested speed: full away from the
    // wiggle, reduced around it.
    let sigma = 1.0 / DT;
    let mut reduced = 0;
    for k in 1..fast.t.len() - 1 {
        let f = frame_of(fast.s[k], job.frames());
        if !job.in_image[f] {
            assert_eq!(fast.power[k], 0.0);
            continue;
        }
        let speed = (fast.s[k + 1] - fast.s[k - 1]) * fast.rate / 2.0;
        let scale = speed / sigma;
        // The central difference at the last image sample reaches into the turnaround, which may
        // already be speeding up: hence the small allowance.
        assert!(scale <= 1.0 + 1e-4, "speed {scale} x the requested feed in the image at sample {k}");
        assert!((fast.power[k] - job.power[f] * scale).abs() < 1e-3, "power at sample {k}, frame {f}, scale {scale}");
        if scale < 0.95 {
            reduced += 1;
            assert!(f.abs_diff(centre) < 100, "slowed at frame {f}, far from the wiggle at {centre}");
        }
    }
    assert!(reduced > 0, "no sample slowed");
}

#[test]
fn resampling_agrees_with_the_program_at_common_times() {
    let job = serpentine(3, 200, 16, 4);
    let (scaling, p, _) = retime(&job.input(1.0, false), 120.0).unwrap();
    let fast = scaling.sample(1000.0).unwrap();
    assert!((fast.t.len() as f64 - 1.0 - scaling.duration() * 1000.0).abs() < 1.0);
    // t = m / 40 s is sample 3m at 120 Hz and 25m at 1 kHz.
    let mut compared = 0;
    for m in 0.. {
        let (a, b) = (3 * m, 25 * m);
        if a >= p.t.len() || b >= fast.t.len() {
            break;
        }
        assert!((p.t[a] - fast.t[b]).abs() < 1e-12);
        assert!((p.s[a] - fast.s[b]).abs() < 1e-9, "s at t = {}", p.t[a]);
        for j in 0..DOFS {
            assert!((p.q[a * DOFS + j] - fast.q[b * DOFS + j]).abs() < 1e-10);
        }
        assert_eq!(p.power[a], fast.power[b]);
        compared += 1;
    }
    assert!(compared > 100);
}

#[test]
fn image_at_the_path_ends_starts_and_ends_at_the_feed() {
    let mut job = random_job(7);
    let first = job.in_image.iter().position(|&b| b).unwrap();
    let last = job.in_image.iter().rposition(|&b| b).unwrap();
    job.in_image.truncate(last + 1);
    job.in_image.drain(..first);
    job.power.truncate(last + 1);
    job.power.drain(..first);
    job.q.truncate((last + 1) * DOFS);
    job.q.drain(..first * DOFS);
    let (_, p, report) = retime(&job.input(1.0, false), 120.0).unwrap();
    assert_within_limits(&p, &job.limits, "image ends");
    assert_constant_feed(&p, &job, &report);
    assert_eq!(p.s[0], 0.0);
    assert!((p.s[1] - report.feed / DT / 120.0).abs() < 1e-9, "starts at the feed");
}

#[test]
fn bad_inputs_are_errors() {
    let job = serpentine(2, 50, 16, 5);
    let rate = 120.0;
    let mut q = job.q.clone();
    q[10 * DOFS + 3] = f64::NAN;
    let e = retime(&RetimeInput { q: &q, ..job.input(1.0, false) }, rate).err();
    assert!(matches!(e, Some(RetimeError::NonFinite { frame: 10, joint: 3, .. })), "{e:?}");

    let e = retime(&RetimeInput { q: &job.q[..job.q.len() - 1], ..job.input(1.0, false) }, rate).err();
    assert!(matches!(e, Some(RetimeError::Length { what: "q", .. })), "{e:?}");
    let e = retime(&RetimeInput { power: &job.power[1..], ..job.input(1.0, false) }, rate).err();
    assert!(matches!(e, Some(RetimeError::Length { what: "power", .. })), "{e:?}");

    let mut limits = fr3();
    limits.acceleration[2] = 0.0;
    let e = retime(&RetimeInput { limits: &limits, ..job.input(1.0, false) }, rate).err();
    assert!(matches!(&e, Some(RetimeError::NotPositive { what, .. }) if what == "limits.acceleration[2]"), "{e:?}");
    limits.acceleration.pop();
    let e = retime(&RetimeInput { limits: &limits, ..job.input(1.0, false) }, rate).err();
    assert!(matches!(e, Some(RetimeError::Length { what: "limits.acceleration", .. })), "{e:?}");

    for (feed, rate) in [(0.0, 120.0), (f64::NAN, 120.0), (1.0, 0.0), (1.0, -5.0)] {
        let e = retime(&job.input(feed, false), rate).err();
        assert!(matches!(e, Some(RetimeError::NotPositive { .. })), "feed {feed}, rate {rate}: {e:?}");
    }
    let e = retime(&RetimeInput { q: &job.q[..DOFS], in_image: &[true], power: &[0.5], ..job.input(1.0, false) }, rate)
        .err();
    assert!(matches!(e, Some(RetimeError::TooShort { frames: 1 })), "{e:?}");

    let mut power = job.power.clone();
    power[20] = 1.5;
    let e = retime(&RetimeInput { power: &power, ..job.input(1.0, false) }, rate).err();
    assert!(matches!(e, Some(RetimeError::Power { frame: 20, .. })), "{e:?}");

    let (scaling, _, _) = retime(&job.input(1.0, false), rate).unwrap();
    assert!(matches!(scaling.sample(f64::INFINITY), Err(RetimeError::NotPositive { .. })));
}

/// The solved sample itself (a small raster, CPU solve), with the FR3 limits from the URDF.
#[test]
fn the_solved_sample_keeps_limits_feed_and_bound() {
    use engrave::pipeline::{Plan, PlanSettings, SolveSettings, solve_plan};
    use engrave::progress::Silent;
    use engrave::solve::Backend;
    let settings = PlanSettings { raster: Some("96x76".parse().unwrap()), overscan: 8, ..PlanSettings::sample() };
    let plan = Plan::new(settings, &Silent).unwrap();
    let solve = SolveSettings {
        backend: Backend::Direct,
        lm: engrave::solve::LmSettings { iterations: 16, ..Default::default() },
        ..SolveSettings::default()
    };
    let solution = solve_plan(&plan, &solve, &Silent).unwrap();
    let limits = engrave::pipeline::limits(&plan);
    let in_image = plan.toolpath.map.image_mask();
    let job = Job { q: solution.q.clone(), in_image, power: plan.toolpath.power.clone(), limits };
    let input = RetimeInput {
        q: &job.q,
        dofs: DOFS,
        dt: plan.settings.dt,
        in_image: &job.in_image,
        power: &job.power,
        limits: &job.limits,
        feed: 0.25,
        dynamic_power: false,
    };
    let (scaling, program, report) = retime(&input, 120.0).unwrap();
    assert_within_limits(&program, &job.limits, "sample");
    assert_within_limits(&scaling.sample(1000.0).unwrap(), &job.limits, "sample");
    assert_constant_feed(&program, &job, &report);
    assert_near_bound(&report, "sample");
}
