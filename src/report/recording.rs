//! rerun recordings of a run (cargo feature `rerun`): the workpiece mesh,
//! the toolpath coloured by jerk, the tool and the robot's links over time,
//! and the joint position / velocity / acceleration / jerk curves. Every
//! time-varying entity is sent as whole columns, never one call per frame.

use rerun::{Color, LineStrips3D, Mesh3D, Points3D, RecordingStreamBuilder, Scalars, TimeColumn};

use super::maps::{LogScale, Panel, inferno};
use crate::retime::Program;

/// Curve samples kept per joint and quantity (the program is decimated to this).
const CURVE_SAMPLES: usize = 200_000;
/// Robot poses per second of program time in the animation.
const POSE_RATE: f64 = 10.0;

/// One joint quantity as a function of the sample index.
type Curve<'a> = Box<dyn Fn(usize) -> f64 + 'a>;

pub struct Scene<'a> {
    /// Workpiece in the world frame (m) and its triangles.
    pub vertices: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
    /// Tool targets per frame (m) and the peak joint jerk at each frame (rad/s^3).
    pub path: Vec<[f32; 3]>,
    pub path_jerk: &'a [f64],
    pub joints: Vec<&'a str>,
    pub program: &'a Program,
    /// The robot's joint origins and tool point for one configuration.
    pub links: &'a (dyn Fn(&[f64]) -> Vec<[f32; 3]> + Sync),
}

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("rerun: {0}")]
    Rerun(String),
}

fn err(e: impl std::fmt::Display) -> RecordingError {
    RecordingError::Rerun(e.to_string())
}

/// The recording as .rrd bytes.
pub fn recording(scene: &Scene) -> Result<Vec<u8>, RecordingError> {
    let (rec, storage) = RecordingStreamBuilder::new("engrave").memory().map_err(err)?;
    rec.log_static(
        "workpiece",
        &Mesh3D::new(scene.vertices.iter().copied())
            .with_triangle_indices(scene.triangles.iter().copied())
            .with_albedo_factor(rerun::datatypes::Rgba32::from_rgb(180, 180, 190)),
    )
    .map_err(err)?;
    let panel = [Panel { name: "", values: scene.path_jerk }];
    let scale = LogScale::spanning(&panel);
    let colors = scene.path_jerk.iter().map(|&j| {
        let c = inferno(scale.unit(j)).0;
        Color::from_rgb(c[0], c[1], c[2])
    });
    rec.log_static("toolpath", &Points3D::new(scene.path.iter().copied()).with_colors(colors).with_radii([0.0004]))
        .map_err(err)?;

    let p = scene.program;
    let (n, len) = (p.dofs, p.t.len());
    // Joint curves: q, and rates by finite differences at the program rate.
    let stride = len.div_ceil(CURVE_SAMPLES).max(1);
    let keep: Vec<usize> = (1..len.saturating_sub(2)).step_by(stride).collect();
    let times = || TimeColumn::new_duration_secs("time", keep.iter().map(|&k| p.t[k]));
    let q = |k: usize, j: usize| p.q[k * n + j];
    let rate = p.rate;
    for (j, name) in scene.joints.iter().enumerate() {
        let curves: [(&str, Curve); 4] = [
            ("q", Box::new(move |k| q(k, j))),
            ("qd", Box::new(move |k| (q(k + 1, j) - q(k - 1, j)) * 0.5 * rate)),
            ("qdd", Box::new(move |k| (q(k + 1, j) - 2.0 * q(k, j) + q(k - 1, j)) * rate * rate)),
            ("qddd", Box::new(move |k| (q(k + 2, j) - 3.0 * q(k + 1, j) + 3.0 * q(k, j) - q(k - 1, j)) * rate.powi(3))),
        ];
        for (what, f) in curves {
            let values: Vec<f64> = keep.iter().map(|&k| f(k)).collect();
            let columns = Scalars::update_fields().with_scalars(values).columns_of_unit_batches().map_err(err)?;
            rec.send_columns(format!("joints/{what}/{name}"), [times()], columns).map_err(err)?;
        }
    }

    // The robot and the tool at POSE_RATE.
    let step = ((rate / POSE_RATE).round() as usize).max(1);
    let poses: Vec<usize> = (0..len).step_by(step).collect();
    let strips: Vec<Vec<[f32; 3]>> = poses.iter().map(|&k| (scene.links)(&p.q[k * n..(k + 1) * n])).collect();
    let tool: Vec<[f32; 3]> = strips.iter().map(|s| *s.last().expect("a strip ends at the tool")).collect();
    let pose_times = || TimeColumn::new_duration_secs("time", poses.iter().map(|&k| p.t[k]));
    let links = LineStrips3D::update_fields().with_strips(strips).columns_of_unit_batches().map_err(err)?;
    rec.send_columns("robot/links", [pose_times()], links).map_err(err)?;
    let tool = Points3D::update_fields().with_positions(tool).columns_of_unit_batches().map_err(err)?;
    rec.send_columns("robot/tool", [pose_times()], tool).map_err(err)?;
    let bytes = storage.drain_as_bytes().map_err(err)?;
    drop(rec);
    Ok(bytes)
}

/// One solve of a re-posing session.
pub struct PoseScene<'a> {
    /// The solve's number: its step on the timeline "solve".
    pub step: i64,
    /// The placed workpiece (m) and its triangles.
    pub vertices: Vec<[f32; 3]>,
    pub triangles: &'a [[u32; 3]],
    /// Tool targets (m), a subset of the frames, and the peak joint jerk at each (rad/s^3).
    pub path: Vec<[f32; 3]>,
    pub path_jerk: Vec<f64>,
    /// The robot's joint origins and tool point at a few frames.
    pub robots: Vec<Vec<[f32; 3]>>,
    /// Named numbers of the solve, plotted against the step.
    pub scalars: Vec<(&'static str, f64)>,
}

/// A re-posing session streamed to an .rrd file, one timeline step per
/// solve, so that the viewer scrubs through the poses.
pub struct PoseLog {
    rec: rerun::RecordingStream,
}

impl PoseLog {
    pub fn create(path: &std::path::Path) -> Result<Self, RecordingError> {
        Ok(Self { rec: RecordingStreamBuilder::new("engrave-repose").save(path).map_err(err)? })
    }

    pub fn log(&self, scene: &PoseScene) -> Result<(), RecordingError> {
        let rec = &self.rec;
        rec.set_time_sequence("solve", scene.step);
        let mesh = Mesh3D::new(scene.vertices.iter().copied())
            .with_triangle_indices(scene.triangles.iter().copied())
            .with_albedo_factor(rerun::datatypes::Rgba32::from_rgb(180, 180, 190));
        rec.log("workpiece", &mesh).map_err(err)?;
        let panel = [Panel { name: "", values: &scene.path_jerk }];
        let scale = LogScale::spanning(&panel);
        let colors = scene.path_jerk.iter().map(|&j| {
            let c = inferno(scale.unit(j)).0;
            Color::from_rgb(c[0], c[1], c[2])
        });
        let path = Points3D::new(scene.path.iter().copied()).with_colors(colors).with_radii([0.0004]);
        rec.log("toolpath", &path).map_err(err)?;
        rec.log("robot", &LineStrips3D::new(scene.robots.iter().cloned())).map_err(err)?;
        for (name, value) in &scene.scalars {
            rec.log(format!("solve/{name}"), &Scalars::single(*value)).map_err(err)?;
        }
        Ok(())
    }

    /// Writes what is buffered.
    pub fn finish(self) -> Result<(), RecordingError> {
        self.rec.flush_blocking().map_err(err)
    }
}
