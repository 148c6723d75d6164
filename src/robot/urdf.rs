//! URDF -> [`Chain`]. The only module that sees urdf-rs.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};

use super::{Chain, ChainJoint, ChainLink, JointKind, JointLimits, LinkCapsule, MAX_JOINTS, RobotError, Tool};

/// Loads the serial chain from `base` (default: the URDF's root link) to `tip`.
pub fn load_chain(path: &Path, base: Option<&str>, tip: &str) -> Result<Chain, RobotError> {
    let text = std::fs::read_to_string(path).map_err(|source| RobotError::Io { path: path.to_path_buf(), source })?;
    chain_from_str(&text, path, base, tip)
}

/// As [`load_chain`], from URDF text; `path` only names the source in errors.
pub fn chain_from_str(text: &str, path: &Path, base: Option<&str>, tip: &str) -> Result<Chain, RobotError> {
    let robot = urdf_rs::read_from_string(text)
        .map_err(|e| RobotError::Parse { path: path.to_path_buf(), message: e.to_string() })?;
    for (what, names) in [
        ("link", robot.links.iter().map(|l| l.name.as_str()).collect::<Vec<_>>()),
        ("joint", robot.joints.iter().map(|j| j.name.as_str()).collect()),
    ] {
        let mut seen = HashSet::new();
        if let Some(name) = names.into_iter().find(|n| !seen.insert(*n)) {
            return Err(RobotError::Duplicate { path: path.to_path_buf(), what, name: name.to_string() });
        }
    }
    let rates = rate_attributes(text);
    let links: HashSet<&str> = robot.links.iter().map(|l| l.name.as_str()).collect();
    let missing = |link: &str| RobotError::MissingLink {
        path: path.to_path_buf(),
        link: link.to_string(),
        available: sorted_names(&links),
    };

    let mut parent_joint: HashMap<&str, &urdf_rs::Joint> = HashMap::new();
    for joint in &robot.joints {
        for link in [&joint.parent.link, &joint.child.link] {
            if !links.contains(link.as_str()) {
                return Err(RobotError::DanglingJoint { joint: joint.name.clone(), link: link.clone() });
            }
        }
        if let Some(first) = parent_joint.insert(&joint.child.link, joint) {
            return Err(RobotError::Loop {
                link: joint.child.link.clone(),
                first: first.name.clone(),
                second: joint.name.clone(),
            });
        }
    }
    if !links.contains(tip) {
        return Err(missing(tip));
    }
    if let Some(base) = base
        && !links.contains(base)
    {
        return Err(missing(base));
    }

    // Walk up from the tip; a link seen twice means the parent relation cycles.
    let mut path_joints = Vec::new();
    let mut seen = HashSet::new();
    let mut link = tip;
    loop {
        if Some(link) == base {
            break;
        }
        if !seen.insert(link) {
            let joint = parent_joint[link];
            return Err(RobotError::Loop {
                link: link.to_string(),
                first: joint.name.clone(),
                second: path_joints.last().map(|j: &&urdf_rs::Joint| j.name.clone()).unwrap_or_default(),
            });
        }
        match parent_joint.get(link) {
            Some(joint) => {
                path_joints.push(*joint);
                link = &joint.parent.link;
            }
            None if base.is_none() => break,
            None => {
                return Err(RobotError::NoPath { base: base.unwrap_or_default().to_string(), tip: tip.to_string() });
            }
        }
    }
    path_joints.reverse();
    let base = base.unwrap_or(link).to_string();
    // A mimicking joint is not free: solving it as one would break its coupling.
    if let Some(joint) = path_joints.iter().find(|j| j.mimic.is_some() && j.joint_type != urdf_rs::JointType::Fixed) {
        let master = joint.mimic.as_ref().map(|m| m.joint.clone()).unwrap_or_default();
        return Err(RobotError::Mimic { joint: joint.name.clone(), master });
    }

    let links = link_frames(&robot, &base, &path_joints)?;
    let (capsules, mesh_collisions) = collision_capsules(&robot, &links)?;
    let mut joints = Vec::new();
    let mut pending = Isometry3::identity();
    for joint in path_joints {
        let origin = pending * origin_of(joint)?;
        let kind = match joint.joint_type {
            urdf_rs::JointType::Fixed => {
                pending = origin;
                continue;
            }
            urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => JointKind::Revolute,
            urdf_rs::JointType::Prismatic => JointKind::Prismatic,
            ref other => {
                return Err(RobotError::UnsupportedJoint {
                    joint: joint.name.clone(),
                    kind: format!("{other:?}").to_lowercase(),
                });
            }
        };
        joints.push(ChainJoint {
            name: joint.name.clone(),
            kind,
            origin,
            axis: axis_of(joint)?,
            limits: with_rates(limits_of(joint)?, rates.get(joint.name.as_str())),
        });
        pending = Isometry3::identity();
    }
    if joints.is_empty() {
        return Err(RobotError::NoMovingJoint { base, tip: tip.to_string() });
    }
    let locked: Vec<String> =
        joints.iter().filter(|j| j.limits.lower == j.limits.upper).map(|j| j.name.clone()).collect();
    if !locked.is_empty() {
        return Err(RobotError::Locked { joints: locked.join("', '") });
    }
    if joints.len() > MAX_JOINTS {
        return Err(RobotError::TooManyJoints { base, tip: tip.to_string(), found: joints.len() });
    }
    Ok(Chain {
        base,
        tip: tip.to_string(),
        joints,
        tip_offset: pending,
        tool: Tool::default(),
        mount: Isometry3::identity(),
        links,
        capsules,
        mesh_collisions,
    })
}

/// Every link that moves rigidly with the chain: those on it, and those
/// hung from them by fixed joints (a tool, a camera), with their frames.
fn link_frames(robot: &urdf_rs::Robot, base: &str, path: &[&urdf_rs::Joint]) -> Result<Vec<ChainLink>, RobotError> {
    let mut links = vec![ChainLink { name: base.to_string(), frame: 0, offset: Isometry3::identity() }];
    let (mut frame, mut offset) = (0, Isometry3::identity());
    for joint in path {
        if joint.joint_type == urdf_rs::JointType::Fixed {
            offset *= origin_of(joint)?;
        } else {
            frame += 1;
            offset = Isometry3::identity();
        }
        links.push(ChainLink { name: joint.child.link.clone(), frame, offset });
    }
    loop {
        let known: HashMap<&str, (usize, Isometry3<f64>)> =
            links.iter().map(|l| (l.name.as_str(), (l.frame, l.offset))).collect();
        let mut added = Vec::new();
        for joint in robot.joints.iter().filter(|j| j.joint_type == urdf_rs::JointType::Fixed) {
            if let (Some(&(frame, offset)), false) =
                (known.get(joint.parent.link.as_str()), known.contains_key(joint.child.link.as_str()))
            {
                added.push(ChainLink { name: joint.child.link.clone(), frame, offset: offset * origin_of(joint)? });
            }
        }
        if added.is_empty() {
            return Ok(links);
        }
        links.extend(added);
    }
}

/// The links' `<collision>` primitives as capsules in each link's frame: a
/// cylinder or capsule as itself, a sphere as a point capsule, a box as the
/// capsule along its longest side that holds it. Meshes are counted, not used.
fn collision_capsules(robot: &urdf_rs::Robot, links: &[ChainLink]) -> Result<(Vec<LinkCapsule>, usize), RobotError> {
    let (mut capsules, mut meshes) = (Vec::new(), 0);
    for link in robot.links.iter().filter(|l| links.iter().any(|c| c.name == l.name)) {
        for collision in &link.collision {
            let [x, y, z] = collision.origin.xyz.0;
            let [roll, pitch, yaw] = collision.origin.rpy.0;
            let at =
                Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(roll, pitch, yaw));
            let (half, radius) = match collision.geometry {
                urdf_rs::Geometry::Cylinder { radius, length } | urdf_rs::Geometry::Capsule { radius, length } => {
                    (Vector3::new(0.0, 0.0, 0.5 * length), radius)
                }
                urdf_rs::Geometry::Sphere { radius } => (Vector3::zeros(), radius),
                urdf_rs::Geometry::Box { ref size } => {
                    let mut sides = size.0;
                    let long = (0..3).max_by(|&a, &b| sides[a].total_cmp(&sides[b])).unwrap_or(2);
                    let mut half = Vector3::zeros();
                    half[long] = 0.5 * sides[long];
                    sides[long] = 0.0;
                    (half, 0.5 * sides.iter().map(|s| s * s).sum::<f64>().sqrt())
                }
                urdf_rs::Geometry::Mesh { .. } => {
                    meshes += 1;
                    continue;
                }
            };
            let capsule = LinkCapsule {
                link: link.name.clone(),
                a: at * Point3::from(-half),
                b: at * Point3::from(half),
                radius,
            };
            if !(capsule.radius.is_finite()
                && capsule.radius >= 0.0
                && capsule.a.coords.iter().chain(capsule.b.coords.iter()).all(|v| v.is_finite()))
            {
                return Err(RobotError::BadCapsule { link: link.name.clone(), message: format!("{capsule:?}") });
            }
            capsules.push(capsule);
        }
    }
    Ok((capsules, meshes))
}

/// Acceleration and jerk limits per joint as the file writes them, also
/// where it does not declare URDF 1.2 (whose attributes they are; urdf-rs,
/// like urdfdom, drops them from older files): the same text read as 1.2.
fn rate_attributes(text: &str) -> HashMap<String, (f64, f64)> {
    let Some(start) =
        text.find("<robot").filter(|&at| text[at + 6..].starts_with(|c: char| c.is_whitespace() || c == '>'))
    else {
        return HashMap::new();
    };
    let Some(end) = text[start..].find('>').map(|e| start + e) else { return HashMap::new() };
    let tag = &text[start..end];
    let declared = ["version=\"", "version='"].iter().find_map(|key| {
        let at = tag.find(key)? + key.len();
        let quote = key.chars().last()?;
        tag[at..].find(quote).map(|len| (start + at, start + at + len))
    });
    let as_12 = match declared {
        Some((from, to)) if text[from..to].trim() == "1.2" => return HashMap::new(),
        Some((from, to)) => format!("{}1.2{}", &text[..from], &text[to..]),
        None => format!("{} version=\"1.2\"{}", &text[..start + 6], &text[start + 6..]),
    };
    // Stricter 1.2 checks may refuse an older file: then it has no such limits to give.
    let Ok(robot) = urdf_rs::read_from_string(&as_12) else { return HashMap::new() };
    robot.joints.into_iter().map(|j| (j.name, (j.limit.acceleration, j.limit.jerk))).collect()
}

/// `limits` with the file's acceleration and jerk limits where it gives them.
fn with_rates(mut limits: JointLimits, rates: Option<&(f64, f64)>) -> JointLimits {
    if let Some(&(acceleration, jerk)) = rates {
        if acceleration.is_finite() && acceleration > 0.0 {
            limits.acceleration = acceleration;
        }
        if jerk.is_finite() && jerk > 0.0 {
            limits.jerk = jerk;
        }
    }
    limits
}

fn sorted_names(links: &HashSet<&str>) -> String {
    let mut names: Vec<&str> = links.iter().copied().collect();
    names.sort_unstable();
    names.join(", ")
}

fn bad(joint: &urdf_rs::Joint, what: &'static str, value: f64, expected: &'static str) -> RobotError {
    RobotError::BadJointValue { joint: joint.name.clone(), what, value, expected }
}

/// URDF origin: translation `xyz`, then rotation `rpy` = Rz(yaw) Ry(pitch) Rx(roll).
fn origin_of(joint: &urdf_rs::Joint) -> Result<Isometry3<f64>, RobotError> {
    let [x, y, z] = joint.origin.xyz.0;
    let [roll, pitch, yaw] = joint.origin.rpy.0;
    for (what, v) in [
        ("origin x", x),
        ("origin y", y),
        ("origin z", z),
        ("origin roll", roll),
        ("origin pitch", pitch),
        ("origin yaw", yaw),
    ] {
        if !v.is_finite() {
            return Err(bad(joint, what, v, "expected a finite number"));
        }
    }
    Ok(Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(roll, pitch, yaw)))
}

fn axis_of(joint: &urdf_rs::Joint) -> Result<Unit<Vector3<f64>>, RobotError> {
    let axis = Vector3::from(joint.axis.xyz.0);
    let norm = axis.norm();
    if !norm.is_finite() || norm < 1e-12 {
        return Err(bad(joint, "axis length", norm, "expected a nonzero finite axis"));
    }
    Ok(Unit::new_normalize(axis))
}

fn limits_of(joint: &urdf_rs::Joint) -> Result<JointLimits, RobotError> {
    let l = &joint.limit;
    let (lower, upper) = if joint.joint_type == urdf_rs::JointType::Continuous {
        (f64::NEG_INFINITY, f64::INFINITY)
    } else {
        // urdf-rs reads a missing <limit> as all zeros.
        if l.lower == 0.0 && l.upper == 0.0 && l.velocity == 0.0 {
            let kind = if joint.joint_type == urdf_rs::JointType::Prismatic { "prismatic" } else { "revolute" };
            return Err(RobotError::NoLimit(joint.name.clone(), kind));
        }
        if !l.lower.is_finite() {
            return Err(bad(joint, "lower limit", l.lower, "expected a finite number"));
        }
        if !(l.upper.is_finite() && l.upper >= l.lower) {
            return Err(bad(joint, "upper limit", l.upper, "expected a finite number not below the lower limit"));
        }
        (l.lower, l.upper)
    };
    // URDF before 1.2 has no way to say "no velocity limit" for a continuous joint.
    let velocity = if joint.joint_type == urdf_rs::JointType::Continuous && l.velocity == 0.0 {
        f64::INFINITY
    } else {
        l.velocity
    };
    for (what, v) in [("velocity limit", velocity), ("acceleration limit", l.acceleration), ("jerk limit", l.jerk)] {
        if v.is_nan() || v <= 0.0 {
            return Err(bad(joint, what, v, "expected a positive number"));
        }
    }
    Ok(JointLimits { lower, upper, velocity, acceleration: l.acceleration, jerk: l.jerk })
}
