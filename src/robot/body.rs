//! The arm's volume as capsules fixed to its moving frames, and which pairs
//! of them may touch (self-collision).

use std::path::Path;

use nalgebra::Point3;

use super::{Chain, JointKind, LinkCapsule, RobotError};

/// A capsule fixed in one moving frame of the chain (see [`super::BodyFrames`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Capsule {
    pub link: String,
    pub frame: usize,
    /// Segment ends in that frame, metres.
    pub a: Point3<f64>,
    pub b: Point3<f64>,
    /// Radius with the safety padding, metres.
    pub radius: f64,
    /// On the tool link: the head, which works at the part.
    pub tool: bool,
}

/// The capsules of a chain.
#[derive(Debug, Clone, PartialEq)]
pub struct Body {
    pub capsules: Vec<Capsule>,
    /// Per moving joint, how far a capsule point moves per unit of that
    /// joint at most, in any configuration (metres per radian, 1 for a
    /// prismatic joint; infinite behind an unlimited prismatic joint): the
    /// capsules move at most sum_j levers[j] |dq_j|.
    pub levers: Vec<f64>,
}

impl Body {
    /// The URDF's capsules, where `given` (in link frames) replaces those of
    /// every link it names, each radius grown by `padding`.
    pub fn new(chain: &Chain, given: &[LinkCapsule], padding: f64) -> Result<Self, RobotError> {
        let replaced = |link: &str| given.iter().any(|g| g.link == link);
        let chosen = chain.capsules.iter().filter(|c| !replaced(&c.link)).chain(given.iter());
        let mut capsules = Vec::new();
        for c in chosen {
            let Some(link) = chain.links.iter().find(|l| l.name == c.link) else {
                let available: Vec<&str> = chain.links.iter().map(|l| l.name.as_str()).collect();
                return Err(RobotError::CapsuleLink { link: c.link.clone(), available: available.join(", ") });
            };
            capsules.push(Capsule {
                link: c.link.clone(),
                frame: link.frame,
                a: link.offset * c.a,
                b: link.offset * c.b,
                radius: c.radius + padding,
                tool: c.link == chain.tip,
            });
        }
        let levers = levers(chain, &capsules);
        Ok(Self { capsules, levers })
    }

    /// Capsule pairs that can touch: on frames at least two apart (a joint
    /// between neighbours keeps them together), and not `disabled` by name.
    pub fn self_pairs(&self, disabled: &[(String, String)]) -> Vec<(usize, usize)> {
        let off = |a: &str, b: &str| disabled.iter().any(|(x, y)| (x == a && y == b) || (x == b && y == a));
        let mut pairs = Vec::new();
        for (i, a) in self.capsules.iter().enumerate() {
            for (j, b) in self.capsules.iter().enumerate().skip(i + 1) {
                if a.frame.abs_diff(b.frame) >= 2 && !off(&a.link, &b.link) {
                    pairs.push((i, j));
                }
            }
        }
        pairs
    }
}

/// A revolute joint turns a point at most as far as the point is from the
/// joint's origin, which the joints between bound whatever their angles.
fn levers(chain: &Chain, capsules: &[Capsule]) -> Vec<f64> {
    let joints = &chain.joints;
    // Frame f hangs at joint f - 1's origin, moved along its axis if prismatic.
    let stroke = |k: usize| match joints[k].kind {
        JointKind::Revolute => 0.0,
        JointKind::Prismatic => joints[k].limits.lower.abs().max(joints[k].limits.upper.abs()),
    };
    (0..joints.len())
        .map(|i| {
            if joints[i].kind == JointKind::Prismatic {
                return 1.0;
            }
            capsules
                .iter()
                .filter(|c| c.frame > i)
                .map(|c| {
                    let between: f64 =
                        (i + 1..c.frame).map(|k| joints[k].origin.translation.vector.norm() + stroke(k)).sum();
                    between + c.a.coords.norm().max(c.b.coords.norm())
                })
                .fold(0.0, f64::max)
        })
        .collect()
}

/// The `<disable_collisions link1 link2>` pairs of an SRDF (MoveIt's
/// semantic robot description); everything else in it is ignored.
pub fn disabled_pairs(path: &Path) -> Result<Vec<(String, String)>, RobotError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| RobotError::Srdf { path: path.to_path_buf(), message: e.to_string() })?;
    let mut pairs = Vec::new();
    // Comments may speak of the tag.
    let mut text = text.as_str();
    let mut kept = String::new();
    while let Some(start) = text.find("<!--") {
        kept.push_str(&text[..start]);
        text = text[start..].find("-->").map_or("", |end| &text[start + end + 3..]);
    }
    kept.push_str(text);
    for tag in kept.split("<disable_collisions").skip(1).filter(|t| t.starts_with(char::is_whitespace)) {
        let tag = &tag[..tag.find('>').unwrap_or(tag.len())];
        let attribute = |name: &str| {
            let at = tag.find(&format!("{name}=\""))? + name.len() + 2;
            tag[at..].find('"').map(|len| tag[at..at + len].to_string())
        };
        match (attribute("link1"), attribute("link2")) {
            (Some(a), Some(b)) => pairs.push((a, b)),
            _ => {
                return Err(RobotError::Srdf {
                    path: path.to_path_buf(),
                    message: format!("<disable_collisions{tag}> needs link1=\"..\" and link2=\"..\""),
                });
            }
        }
    }
    Ok(pairs)
}
