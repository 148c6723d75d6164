//! The verdict on a program: does it track the image within tolerance,
//! stay inside the joint limits, and run at the feed that was asked for.
//! Printed as the summary's first lines and kept in report.json.

use serde::Serialize;

use super::clearance::ClearanceVerdict;
use super::surface_speed::SurfaceSpeed;
use crate::config::ToleranceKeys;
use crate::retime::RetimeReport;
use crate::robot::Chain;
use crate::toolpath::FrameMap;

/// Tracking errors allowed at an image pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerance {
    pub position_m: f64,
    pub axis_rad: f64,
}

impl Tolerance {
    pub fn of(keys: &ToleranceKeys) -> Self {
        Self { position_m: keys.position_mm * 1e-3, axis_rad: keys.axis_deg.to_radians() }
    }
}

impl Default for Tolerance {
    fn default() -> Self {
        Self::of(&ToleranceKeys::default())
    }
}

/// A pixel of the raster and its frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pixel {
    pub frame: usize,
    pub row: u32,
    /// Negative or past the width in overscan.
    pub column: i64,
}

impl Pixel {
    pub(super) fn of(map: &FrameMap, frame: usize) -> Self {
        let (row, column) = map.cell(frame);
        Self { frame, row, column }
    }
}

/// The worst-tracked image pixel.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrackedPixel {
    #[serde(flatten)]
    pub pixel: Pixel,
    pub position_mm: f64,
    pub axis_deg: f64,
}

/// How many image pixels the program tracks outside tolerance.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Tracking {
    pub ok: bool,
    pub outside: usize,
    pub pixels: usize,
    pub position_mm: f64,
    pub axis_deg: f64,
    /// The pixel whose error is the largest multiple of its tolerance.
    pub worst: Option<TrackedPixel>,
}

impl Tracking {
    /// From per-frame errors (m, rad) over the image frames of `map`.
    pub fn of(position_m: &[f64], axis_rad: &[f64], map: &FrameMap, tolerance: Tolerance) -> Self {
        // The error as a multiple of its tolerance; a NaN error is the worst.
        let excess = |f: usize| {
            let (p, a) = (position_m[f] / tolerance.position_m, axis_rad[f] / tolerance.axis_rad);
            if p.is_nan() || a.is_nan() { f64::INFINITY } else { p.max(a) }
        };
        let mut outside = 0;
        let mut worst: Option<usize> = None;
        let mut pixels = 0;
        for f in (0..position_m.len()).filter(|&f| map.in_image(f)) {
            pixels += 1;
            if excess(f) > 1.0 {
                outside += 1;
            }
            if worst.is_none_or(|w| excess(f) > excess(w)) {
                worst = Some(f);
            }
        }
        Self {
            ok: outside == 0,
            outside,
            pixels,
            position_mm: tolerance.position_m * 1e3,
            axis_deg: tolerance.axis_rad.to_degrees(),
            worst: worst.map(|f| TrackedPixel {
                pixel: Pixel::of(map, f),
                position_mm: position_m[f] * 1e3,
                axis_deg: axis_rad[f].to_degrees(),
            }),
        }
    }

    pub fn line(&self) -> String {
        let worst = self.worst.map_or(String::new(), |w| {
            format!("row {}, column {}, {:.3} mm / {:.3} deg", w.pixel.row, w.pixel.column, w.position_mm, w.axis_deg)
        });
        if self.ok {
            format!("tracking: ok (worst: {worst}; tolerance {} mm / {} deg)", self.position_mm, self.axis_deg)
        } else {
            format!(
                "tracking: {} of {} image pixels outside tolerance {} mm / {} deg (worst: {worst}); \
                 `engrave search-pose` with the same job finds a part pose the arm can track",
                self.outside, self.pixels, self.position_mm, self.axis_deg
            )
        }
    }
}

/// The joint nearest its position limit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Closest {
    pub joint: String,
    /// rad (m for a prismatic joint); negative beyond the limit.
    pub margin: f64,
    #[serde(flatten)]
    pub pixel: Pixel,
}

/// Whether the joint path stays inside the joints' position limits.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JointLimits {
    pub ok: bool,
    /// Frames with a joint beyond its limit.
    pub frames_beyond: usize,
    /// `None` when no joint has a position limit.
    pub closest: Option<Closest>,
}

impl JointLimits {
    /// `q`: frames x joints of `chain`.
    pub fn of(q: &[f64], chain: &Chain, map: &FrameMap) -> Self {
        let n = chain.dofs();
        let mut frames_beyond = 0;
        let mut closest: Option<(f64, usize, usize)> = None;
        for (f, qf) in q.chunks_exact(n).enumerate() {
            let mut beyond = false;
            for (j, (&v, joint)) in qf.iter().zip(&chain.joints).enumerate() {
                let l = joint.limits;
                let margin = (v - l.lower).min(l.upper - v);
                // NaN counts as beyond; infinite margins (no limit) never come closest.
                beyond |= margin < 0.0 || margin.is_nan();
                if margin.is_finite() && closest.is_none_or(|(m, _, _)| margin < m) {
                    closest = Some((margin, f, j));
                }
            }
            frames_beyond += usize::from(beyond);
        }
        Self {
            ok: frames_beyond == 0,
            frames_beyond,
            closest: closest.map(|(margin, f, j)| Closest {
                joint: chain.joints[j].name.clone(),
                margin,
                pixel: Pixel::of(map, f),
            }),
        }
    }

    pub fn line(&self) -> String {
        let closest = self.closest.as_ref().map_or("no joint has a position limit".to_string(), |c| {
            let (what, size) = if c.margin >= 0.0 { ("closest", c.margin) } else { ("worst", -c.margin) };
            format!(
                "{what}: {} {} {:.4} rad at row {}, column {}",
                c.joint,
                if c.margin >= 0.0 { "inside by" } else { "beyond by" },
                size,
                c.pixel.row,
                c.pixel.column
            )
        });
        if self.ok {
            format!("joint limits: ok ({closest})")
        } else {
            format!("joint limits: {} frames beyond a limit ({closest})", self.frames_beyond)
        }
    }
}

/// The retimed program's feed against the one asked for.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Program {
    pub feed_mm_s: f64,
    pub feed_requested_mm_s: f64,
    /// 1 - feed / requested.
    pub feed_reduction: f64,
    /// The joint limit that set the feed, or "requested feed".
    pub limiting: String,
    /// The name of that limit's joint.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub limiting_joint: Option<String>,
    /// The working point's measured speed over the surface while the process is on.
    pub surface_speed_mm_s: Option<SurfaceSpeed>,
}

impl Program {
    pub fn of(
        retime: &RetimeReport,
        nominal_feed_mm_s: f64,
        chain: &Chain,
        surface_speed_mm_s: Option<SurfaceSpeed>,
    ) -> Self {
        Self {
            feed_mm_s: nominal_feed_mm_s * retime.feed,
            feed_requested_mm_s: nominal_feed_mm_s * retime.feed_requested,
            feed_reduction: retime.feed_reduction,
            limiting: retime.limiting.clone(),
            limiting_joint: retime.limiting_joint.and_then(|j| chain.joints.get(j)).map(|j| j.name.clone()),
            surface_speed_mm_s,
        }
    }

    pub fn line(&self) -> String {
        let measured = self.surface_speed_mm_s.as_ref().map_or(String::new(), |v| {
            format!("; over the surface {:.1}-{:.1} mm/s (p1-p99, spread {:.1}%)", v.p1, v.p99, 100.0 * v.spread())
        });
        format!("{}{measured}", self.feed_line())
    }

    fn feed_line(&self) -> String {
        if self.feed_reduction > 0.0 {
            format!(
                "program: inside the rate limits at {:.1} mm/s, the feed lowered {:.1}% from {:.1} mm/s by {}{}",
                self.feed_mm_s,
                100.0 * self.feed_reduction,
                self.feed_requested_mm_s,
                self.limiting,
                self.limiting_joint.as_ref().map_or(String::new(), |name| format!(" ({name})"))
            )
        } else {
            format!("program: inside the rate limits at the requested {:.1} mm/s", self.feed_mm_s)
        }
    }
}

/// Everything a user checks before sending a program to the arm.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Verdict {
    /// Tracking and joint limits both ok (a lowered feed is reported, not failed).
    pub ok: bool,
    pub tracking: Tracking,
    pub joint_limits: JointLimits,
    /// `run` only: the retimed program.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub program: Option<Program>,
    /// Where the job checks it (report.json has it at the top level).
    #[serde(skip)]
    pub clearance: Option<ClearanceVerdict>,
}

impl Verdict {
    pub fn new(tracking: Tracking, joint_limits: JointLimits, clearance: Option<ClearanceVerdict>) -> Self {
        let ok = tracking.ok && joint_limits.ok && clearance.as_ref().is_none_or(|c| c.ok);
        Self { ok, tracking, joint_limits, program: None, clearance }
    }

    /// The summary lines, tracking first.
    pub fn lines(&self) -> Vec<String> {
        let mut lines = vec![self.tracking.line(), self.joint_limits.line()];
        lines.extend(self.clearance.as_ref().map(ClearanceVerdict::line));
        lines.extend(self.program.as_ref().map(Program::line));
        lines
    }

    /// What fails a `--strict` job, in one sentence; `None` when it passes.
    pub fn failure(&self) -> Option<String> {
        let mut parts = Vec::new();
        if !self.tracking.ok {
            parts.push(format!("{} of {} image pixels outside tolerance", self.tracking.outside, self.tracking.pixels));
        }
        if !self.joint_limits.ok {
            parts.push(format!("{} frames beyond a joint limit", self.joint_limits.frames_beyond));
        }
        if let Some(c) = self.clearance.as_ref().filter(|c| !c.ok) {
            parts.push(format!("{} frames in collision", c.frames_colliding));
        }
        (!parts.is_empty()).then(|| parts.join(" and "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::toolpath::FrameMap;

    #[test]
    fn tracking_counts_image_pixels_beyond_either_tolerance_and_names_the_worst() {
        let map = FrameMap { width: 3, height: 2, overscan: 1 };
        let frames = map.frames();
        let mut position = vec![1e-5; frames];
        let mut axis = vec![1e-4; frames];
        let tolerance = Tolerance { position_m: 1e-4, axis_rad: 1e-2 };
        let ok = Tracking::of(&position, &axis, &map, tolerance);
        assert!(ok.ok && ok.outside == 0 && ok.pixels == 6, "{ok:?}");
        // Overscan frames are not judged.
        position[map.frame(0, 0) - 1] = 1.0;
        position[map.frame(1, 2)] = 3e-4;
        axis[map.frame(0, 1)] = 0.5;
        let bad = Tracking::of(&position, &axis, &map, tolerance);
        assert_eq!((bad.ok, bad.outside), (false, 2));
        let worst = bad.worst.unwrap();
        assert_eq!((worst.pixel.row, worst.pixel.column), (0, 1));
        assert!(bad.line().starts_with("tracking: 2 of 6 image pixels outside tolerance 0.1 mm / "), "{}", bad.line());
        assert!(bad.line().contains("search-pose"));
        axis[map.frame(1, 1)] = f64::NAN;
        assert_eq!(Tracking::of(&position, &axis, &map, tolerance).outside, 3);
    }
}
