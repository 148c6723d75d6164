//! A job as commented TOML, the way `engrave run --write-job` writes it.

use std::path::{Path, PathBuf};

use toml::{Table, Value};

use super::JobFile;

struct Key {
    name: &'static str,
    doc: &'static str,
    /// For a key that may be left out: an example, written commented out.
    example: Option<&'static str>,
}

const fn key(name: &'static str, doc: &'static str) -> Key {
    Key { name, doc, example: None }
}

const fn optional(name: &'static str, doc: &'static str, example: &'static str) -> Key {
    Key { name, doc, example: Some(example) }
}

/// Every table and key, in file order, with what it means.
const TABLES: &[(&str, &str, &[Key])] = &[
    (
        "robot",
        "The arm: a URDF and the chain from the base to the tool",
        &[
            key("urdf", "Robot model (URDF)"),
            optional("base", "Base link of the chain (left out: the URDF's root link)", "\"fr3_link0\""),
            key(
                "base_pose",
                "The base link's pose in the world (cell) frame: x, y, z in metres, roll, pitch, yaw in radians, rotation Rz(yaw) Ry(pitch) Rx(roll)",
            ),
        ],
    ),
    (
        "tool",
        "The tool on the chain's tip link",
        &[
            key("link", "Tip link of the chain, which carries the tool"),
            key(
                "offset",
                "Tool centre point (TCP) in the tip link's frame: x, y, z in metres, roll, pitch, yaw in radians",
            ),
            key("axis", "Tool axis in the TCP frame, pointing at the work: [x, y, z]"),
            key(
                "standoff",
                "Metres from the TCP to the surface along the axis (a laser's focal distance): the TCP is held this far above each target",
            ),
        ],
    ),
    (
        "part",
        "The workpiece",
        &[
            key("mesh", "Mesh: OBJ (vertex normals used when present) or STL"),
            key("units", "The mesh file's length unit: \"m\", \"mm\" or \"in\""),
            key(
                "up",
                "The mesh axis that points up, away from the surface to engrave: \"+z\", \"-z\", \"+y\", \"-y\", \"+x\" or \"-x\"",
            ),
            key(
                "origin",
                "The part frame's origin, before the pose: \"mesh\" (the file's own), \"center\" (of the bounding box) or \"bottom-center\" (of its lower face)",
            ),
            key(
                "pose",
                "Pose in the world (cell) frame: x, y, z in metres, roll, pitch, yaw in radians, rotation Rz(yaw) Ry(pitch) Rx(roll)",
            ),
            key(
                "surface",
                "Targets from \"smooth\" (a C2 surface fitted to the mesh's vertices) or \"mesh\" (its triangles, for comparison)",
            ),
            key(
                "fit_tolerance_mm",
                "The smooth surface may deviate this far from a mesh vertex, mm; beyond it the plan stops",
            ),
        ],
    ),
    (
        "image",
        "The picture, placed on the part and projected onto it along its up axis",
        &[
            key("file", "Image to engrave: PNG, JPEG or BMP; dark pixels get more power"),
            optional(
                "raster",
                "Resample to WIDTHxHEIGHT pixels, one frame per pixel (left out: the image's own size)",
                "\"288x228\"",
            ),
            key(
                "power",
                "Process value range [MIN, MAX], 0 <= MIN <= MAX <= 1: white pixels get MIN, black pixels MAX",
            ),
            key("invert", "Give light pixels more power instead of dark ones"),
            optional(
                "size",
                "[WIDTH, HEIGHT] on the part in mm, one of them may be \"auto\" to keep the raster's aspect ratio (left out: the part's whole footprint)",
                "[150, \"auto\"]",
            ),
            optional(
                "center",
                "[x, y] of the image centre in the part frame, mm (left out: the footprint centre)",
                "[0.0, 0.0]",
            ),
            key("rotation", "Turn of the image about the projection axis, degrees, counter-clockwise seen from above"),
            key(
                "off_part",
                "\"error\": every pixel must lie on the part; \"white\": pixels of power 0 may miss it (a hole, an outline), their frames follow the smooth surface's continuation",
            ),
        ],
    ),
    (
        "path",
        "The serpentine toolpath",
        &[
            key("overscan", "Turnaround frames beyond each row end, on both sides, with power 0"),
            key("rate", "Frame rate in Hz (one frame per pixel); also the programs' sample rate"),
        ],
    ),
    (
        "process",
        "Feed and power",
        &[
            optional(
                "feed_mm_s",
                "Tool speed inside the image in mm/s, held constant there; lowered for the whole job where the arm cannot hold it (left out: one pixel per frame)",
                "50.0",
            ),
            key(
                "dynamic_power",
                "Keep the feed where possible and scale the process value with speed where it must drop",
            ),
        ],
    ),
    (
        "weights",
        "Objective weights, as in report.json: residual = weight x error, 0 turns a smoothness term off",
        &[
            key("position", "Tool position inside the image, 1/m"),
            key("axis", "Tool axis inside the image, 1/(unit-vector difference)"),
            key("overscan_position", "Tool position in overscan frames, 1/m (loose: they only need continuity)"),
            key("overscan_axis", "Tool axis in overscan frames"),
            key("limit", "Joint-limit penalty, 1/rad, starting limit_margin inside each limit"),
            key("limit_margin", "Where the joint-limit penalty starts: rad inside each limit"),
            key("rest", "Attraction to the rest pose, 1/rad"),
            key("velocity", "Smoothness of joint velocity, s/rad"),
            key("acceleration", "Smoothness of joint acceleration, s^2/rad"),
            key("jerk", "Smoothness of joint jerk, s^3/rad"),
            key("velocity_limit", "Penalty on joint speed beyond velocity_limit_fraction of each joint's limit, s/rad"),
            key(
                "velocity_limit_fraction",
                "Where the speed penalty starts: fraction of each joint's velocity limit at the job's feed (process.feed_mm_s), 0 < value <= 1",
            ),
            key("collision", "Collision clearance hinge (see [collision]), 1/m"),
            key("dof_scale", "Per-joint factors on the smoothness weights ([]: all 1)"),
        ],
    ),
    (
        "limits",
        "The rate limits of the retimed program: per joint instead of the URDF's, then fractions of them",
        &[
            optional(
                "velocity",
                "Joint velocity limits, rad/s: one per joint, or one for all (left out: the URDF's)",
                "[2.62]",
            ),
            optional(
                "acceleration",
                "Joint acceleration limits, rad/s^2: one per joint, or one for all (left out: the URDF's)",
                "[10.0]",
            ),
            optional(
                "jerk",
                "Joint jerk limits, rad/s^3: one per joint, or one for all (left out: the URDF's)",
                "[5000.0]",
            ),
            key("velocity_scale", "Of the velocity limits"),
            key("acceleration_scale", "Of the acceleration limits"),
            key("jerk_scale", "Of the jerk limits"),
        ],
    ),
    (
        "tolerance",
        "What a program must reach at every image pixel to pass its verdict",
        &[
            key("position_mm", "Tool position error, mm"),
            key("axis_deg", "Tool axis error, degrees"),
            key("strict", "Fail the job (exit 4) when the program is outside tolerance, instead of marking it"),
        ],
    ),
    (
        "solver",
        "The whole-trajectory solve",
        &[
            optional(
                "backend",
                "direct, spike, pcg, perframe (the per-frame baseline) or dense (tiny problems); left out: spike on the GPU, direct on the CPU",
                "\"direct\"",
            ),
            key("device", "cpu, gpu or auto (the GPU when one can be opened)"),
            key("iterations", "Levenberg-Marquardt iterations, at least 1"),
            key(
                "tolerance",
                "Stop once every accepted step lowers the cost by less than this fraction, at most `iterations` (0: every iteration, the benchmark protocol)",
            ),
            key(
                "backtrack",
                "Try a rejected step at 1/2, 1/4 and 1/8 of its length before the damping grows (false: the reference paper's LM, as `bench` without --tol)",
            ),
            key(
                "damping",
                "Levenberg-Marquardt damping before the first step, relative to diag(H), 1e-12 to 1e12 (`bench` without --tol: the reference paper's 1e-4)",
            ),
            key("segment_length", "spike on the GPU: superblocks per first-level segment, at most (at least 2)"),
            key(
                "deep_segment_length",
                "spike on the GPU: superblocks per segment at the deeper, latency-bound levels (at least 2)",
            ),
            key("cg_steps", "pcg: CG steps per Levenberg-Marquardt iteration, at most (at least 1)"),
            key("cg_tolerance", "pcg: stop CG once |r| <= this fraction of |rhs| (0 < value < 1)"),
            optional(
                "partitions",
                "spike on the CPU: partitions (left out: 4 per thread, interiors of at least 8 superblocks)",
                "8",
            ),
            key("precision", "GPU: arithmetic of the band and its factors, \"f64\" or \"f32\" (a measurement option)"),
            optional("threads", "Worker threads (left out: one per core)", "2"),
        ],
    ),
    (
        "output",
        "What is written where",
        &[
            key("dir", "Output directory (created if missing; files are replaced atomically)"),
            key("compare", "Also solve the per-frame IK baseline and draw compare_excitation.png and reversal.png"),
            key(
                "csv_1khz",
                "Also write the 1 kHz stream as program_1khz.csv (program_1khz.npy is always written; the CSV is about twice its size)",
            ),
            key(
                "csv_tables",
                "Also write joints.csv and targets.csv, the per-frame solution and targets as text (joints.npy and targets.npy are always written)",
            ),
            optional("rerun", "Write a rerun recording here (needs a build with --features rerun)", "\"job.rrd\""),
        ],
    ),
    (
        "collision",
        "Collision clearance: the arm's capsules against the part, the [[fixture]]s, the floor and the arm itself",
        &[
            key("mode", "\"auto\" (on when the robot has capsules), \"on\" or \"off\""),
            key("padding", "Added to every capsule radius, m"),
            key("margin_self", "Clearance below which the arm against itself costs, m"),
            key("margin_world", "Clearance below which the arm against the part, fixtures and floor costs, m"),
            key("tool_margin", "The same for capsules on the tool link against the part they work at, m"),
            optional(
                "floor_z",
                "Height of the floor the robot stands on, m (its base and first link are not checked)",
                "0.0",
            ),
            key(
                "ignore",
                "Link pairs never checked, besides neighbours and the SRDF's: [[\"link_a\", \"link_b\"], ...]",
            ),
            key(
                "capsule",
                "Capsules that add to or replace (per link) the URDF's: [{ link = \"tool\", a = [x, y, z], b = [x, y, z], radius = r }] in the link's frame, m",
            ),
            optional(
                "srdf",
                "SRDF whose disable_collisions pairs are skipped (left out: the URDF's name with .srdf, if it exists)",
                "\"arm.srdf\"",
            ),
            key("grid_mm", "Node spacing of the distance field of the part and mesh fixtures, mm"),
            key(
                "field_cache",
                "Keep the distance fields on disk and read them back for the same mesh and grid (folder: $ENGRAVE_FIELD_CACHE, else ~/.cache/engrave/fields)",
            ),
        ],
    ),
];

/// How `[[fixture]]` blocks are introduced.
const FIXTURES: &str = "\n# The cell's objects, in the world frame: type = \"box\" (size = [x, y, z] m, pose),\n# \"plane\" (solid below normal . p = offset m) or \"mesh\" (file, units, pose)\n";

const HEADER: &str = "\
# engrave job: `engrave run THIS.toml` runs it, `--set KEY=VALUE` overrides a key
# (e.g. --set part.pose.z=0.27) and flags given on the command line win over the file.
# Lengths are metres, angles radians. Relative paths are relative to this file's
# directory. A key left out keeps the value of the built-in sample job.
";

impl JobFile {
    /// The job as TOML with a comment on every key. Paths inside `dir`
    /// are written relative to it, others absolute, so that a file written
    /// to `dir` means the same job wherever it is run from.
    pub fn to_toml(&self, dir: &Path) -> String {
        let mut job = self.clone();
        for path in [&mut job.robot.urdf, &mut job.part.mesh, &mut job.image.file, &mut job.output.dir] {
            *path = relative(path, dir);
        }
        if let Some(path) = &mut job.output.rerun {
            *path = relative(path, dir);
        }
        if let Some(path) = &mut job.collision.srdf {
            *path = relative(path, dir);
        }
        for path in job.fixture.iter_mut().filter_map(|f| f.file.as_mut()) {
            *path = relative(path, dir);
        }
        // Every field is a number, string, boolean, array or table, which TOML holds.
        let table = Table::try_from(&job).expect("a job is representable in TOML");
        let mut out = String::from(HEADER);
        for (name, doc, keys) in TABLES {
            let values = table.get(*name).and_then(Value::as_table);
            out += &format!("\n# {doc}\n[{name}]\n");
            for key in *keys {
                out += &format!("# {}\n", key.doc);
                match values.and_then(|v| v.get(key.name)) {
                    Some(value) => {
                        out += &degrees(value);
                        out += &format!("{} = {value}\n", key.name);
                    }
                    None => out += &format!("# {} = {}\n", key.name, key.example.unwrap_or_default()),
                }
            }
        }
        out += FIXTURES;
        for fixture in table.get("fixture").and_then(Value::as_array).into_iter().flatten() {
            out += "[[fixture]]\n";
            for (name, value) in fixture.as_table().into_iter().flatten() {
                out += &format!("{name} = {value}\n");
            }
        }
        out
    }
}

/// Table names and their keys, in file order (tests check them against the schema).
#[cfg(test)]
pub(super) fn documented_keys() -> impl Iterator<Item = (&'static str, impl Iterator<Item = &'static str>)> {
    TABLES.iter().map(|(name, _, keys)| (*name, keys.iter().map(|k| k.name)))
}

/// The array of tables written after them.
#[cfg(test)]
pub(super) const ARRAYS: [&str; 1] = ["fixture"];

/// A pose's angles in degrees, as a comment line (easier to read than
/// radians); nothing for a value that is not a pose.
fn degrees(value: &Value) -> String {
    let angle = |name: &str| value.get(name).and_then(Value::as_float).map(f64::to_degrees);
    match (angle("roll"), angle("pitch"), angle("yaw")) {
        (Some(roll), Some(pitch), Some(yaw)) => {
            format!("# (in degrees: roll {roll:.3}, pitch {pitch:.3}, yaw {yaw:.3})\n")
        }
        _ => String::new(),
    }
}

/// `path` relative to `dir` when it lies inside it, else absolute.
fn relative(path: &Path, dir: &Path) -> PathBuf {
    let absolute = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let (path, dir) = (absolute(path), absolute(dir));
    match path.strip_prefix(&dir) {
        Ok(inside) if inside.as_os_str().is_empty() => ".".into(),
        Ok(inside) => inside.to_path_buf(),
        Err(_) => path,
    }
}
