//! Path speed over one stretch: a ramp v0 -> vm, a plateau at vm, a ramp vm -> v1.
//!
//! The ramps are quintic smoothsteps, whose first and second derivatives vanish at both ends,
//! so the path acceleration and jerk are zero wherever a ramp starts or ends: stretches join
//! each other and the constant-speed image cruises with continuous speed, acceleration and
//! jerk, whatever their depths. Everything is closed form, so s(t) can be sampled at any rate.

/// Path parameter (relative to the stretch start) and its time derivatives.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct State {
    pub s: f64,
    pub sd: f64,
    pub sdd: f64,
    pub sddd: f64,
}

/// Speeds in frames/s, durations in seconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Profile {
    pub v0: f64,
    pub vm: f64,
    pub v1: f64,
    pub ta: f64,
    pub tp: f64,
    pub tb: f64,
}

impl Profile {
    /// Constant speed `v` over `length` frames.
    pub fn cruise(v: f64, length: f64) -> Self {
        Self { v0: v, vm: v, v1: v, ta: 0.0, tp: length / v, tb: 0.0 }
    }

    pub fn duration(&self) -> f64 {
        self.ta + self.tp + self.tb
    }

    /// Frames covered (each smoothstep ramp covers its mean speed times its duration).
    pub fn length(&self) -> f64 {
        0.5 * self.ta * (self.v0 + self.vm) + self.tp * self.vm + 0.5 * self.tb * (self.vm + self.v1)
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
        }
    }

    /// State at time `t` after the stretch start, clamped to the stretch.
    #[inline]
    pub fn at(&self, t: f64) -> State {
        let t = t.clamp(0.0, self.duration());
        if t < self.ta {
            return ramp(self.v0, self.vm, self.ta, t);
        }
        let sa = 0.5 * self.ta * (self.v0 + self.vm);
        let w = t - self.ta;
        if w < self.tp || self.tb <= 0.0 {
            return State { s: sa + self.vm * w, sd: self.vm, sdd: 0.0, sddd: 0.0 };
        }
        let mut st = ramp(self.vm, self.v1, self.tb, w - self.tp);
        st.s += sa + self.vm * self.tp;
        st
    }
}

/// Speed va + (vb - va) S(w / d), S(u) = 10u^3 - 15u^4 + 6u^5, at time w into a ramp of duration d.
#[inline]
fn ramp(va: f64, vb: f64, d: f64, w: f64) -> State {
    let u = (w / d).clamp(0.0, 1.0);
    let w = u * d;
    let dv = vb - va;
    let u2 = u * u;
    let u3 = u2 * u;
    let smooth = u3 * (10.0 + u * (-15.0 + 6.0 * u));
    let slope = 30.0 * u2 * (1.0 - u) * (1.0 - u);
    let curve = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u);
    // Integral of S from 0 to u.
    let area = u3 * u * (2.5 + u * (-3.0 + u));
    State { s: va * w + dv * d * area, sd: va + dv * smooth, sdd: dv * slope / d, sddd: dv * curve / (d * d) }
}
