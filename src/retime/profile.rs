//! Path speed over one stretch: a ramp v0 -> vm, a plateau at vm, a ramp vm -> v1.
//!
//! Each ramp's path acceleration starts and ends at zero with zero slope (see `ramp`), so the
//! path acceleration and jerk are zero wherever a ramp starts or ends: stretches join
//! each other and the constant-speed image cruises with continuous speed, acceleration and
//! jerk, whatever their depths. Everything is closed form, so s(t) can be sampled at any rate.

/// Path parameter (relative to the stretch start) and its time derivatives.
#[derive(Clone, Copy, Debug)]
pub(crate) struct State {
    pub s: f64,
    pub sd: f64,
    pub sdd: f64,
    pub sddd: f64,
}

/// Speeds in frames/s, durations in seconds.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Profile {
    pub v0: f64,
    pub vm: f64,
    pub v1: f64,
    pub ta: f64,
    pub tp: f64,
    pub tb: f64,
    /// Fraction of each ramp over which its acceleration rises (and falls), in (0, 1/2].
    pub rise: f64,
}

impl Profile {
    /// Constant speed `v` over `length` frames.
    pub fn cruise(v: f64, length: f64) -> Self {
        Self { v0: v, vm: v, v1: v, ta: 0.0, tp: length / v, tb: 0.0, rise: 0.5 }
    }

    pub fn duration(&self) -> f64 {
        self.ta + self.tp + self.tb
    }

    /// The same shape `k` times as fast: path velocity, acceleration and jerk scale by k, k^2, k^3.
    pub fn scaled(&self, k: f64) -> Self {
        Self {
            v0: self.v0 * k,
            vm: self.vm * k,
            v1: self.v1 * k,
            ta: self.ta / k,
            tp: self.tp / k,
            tb: self.tb / k,
            rise: self.rise,
        }
    }

    /// State at time `t` after the stretch start, clamped to the stretch.
    #[inline]
    pub fn at(&self, t: f64) -> State {
        let t = t.clamp(0.0, self.duration());
        if t < self.ta {
            return ramp(self.v0, self.vm, self.ta, self.rise, t);
        }
        let sa = 0.5 * self.ta * (self.v0 + self.vm);
        let w = t - self.ta;
        if w < self.tp || self.tb <= 0.0 {
            return State { s: sa + self.vm * w, sd: self.vm, sdd: 0.0, sddd: 0.0 };
        }
        let mut st = ramp(self.vm, self.v1, self.tb, self.rise, w - self.tp);
        st.s += sa + self.vm * self.tp;
        st
    }
}

/// Time w into a ramp of duration d from speed va to vb. The path acceleration is a trapezoid
/// with smooth corners: it rises over the first `rise` fraction of the ramp along the cubic
/// smoothstep c(v) = 3v^2 - 2v^3, holds, and falls symmetrically, so it and the path jerk start
/// and end at zero. rise = 1/2 is a bell; small rises approach the bang-bang optimum.
#[inline]
fn ramp(va: f64, vb: f64, d: f64, rise: f64, w: f64) -> State {
    let w = w.clamp(0.0, d);
    let t = rise * d;
    let peak = (vb - va) / ((1.0 - rise) * d);
    // c and its first two integrals at v, in units of the rise time.
    let corner = |v: f64| {
        let v2 = v * v;
        (v2 * (3.0 - 2.0 * v), v * v2 * (1.0 - 0.5 * v), v2 * v2 * (0.25 - 0.1 * v), 6.0 * v * (1.0 - v))
    };
    if w <= t {
        let (c, c1, c2, dc) = corner(w / t);
        return State { s: va * w + peak * t * t * c2, sd: va + peak * t * c1, sdd: peak * c, sddd: peak * dc / t };
    }
    if w < d - t {
        let (sd1, s1) = (va + 0.5 * peak * t, va * t + 0.15 * peak * t * t);
        let x = w - t;
        return State { s: s1 + sd1 * x + 0.5 * peak * x * x, sd: sd1 + peak * x, sdd: peak, sddd: 0.0 };
    }
    // The fall mirrors the rise: the acceleration is symmetric about the middle of the ramp, so
    // the ramp covers its mean speed (va + vb) / 2 times d.
    let r = d - w;
    let (c, c1, c2, dc) = corner(r / t);
    State {
        s: 0.5 * d * (va + vb) - (vb * r - peak * t * t * c2),
        sd: vb - peak * t * c1,
        sdd: peak * c,
        sddd: -peak * dc / t,
    }
}
