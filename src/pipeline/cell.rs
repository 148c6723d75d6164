//! The cell the arm works in, as the clearance objective sees it: the
//! arm's capsules, the placed part, the job's fixtures and the floor.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use nalgebra::{Unit, Vector3};

use crate::config::{CollisionKeys, CollisionMode, FixtureKeys, FixtureKind};
use crate::part::{
    DistanceField, FieldCache, FieldError, Mesh, MeshError, Obstacle, PartFrame, PartOrigin, Pose, Role, Shape,
    Surface, UpAxis,
};
use crate::problem::{Clearance, Margins, Other, TooManyCapsules};
use crate::robot::{Body, Chain, LinkCapsule, RobotError, disabled_pairs};

/// Why the cell could not be built.
#[derive(Debug, thiserror::Error)]
pub enum CellError {
    #[error(transparent)]
    Robot(#[from] RobotError),
    #[error("fixture '{name}': {source}")]
    Mesh { name: String, source: MeshError },
    #[error("distance field of {what}: {source}")]
    Field { what: String, source: FieldError },
    #[error(transparent)]
    Capsules(#[from] TooManyCapsules),
    #[error(
        "collision.mode = \"on\", but the robot has no capsules: its URDF has no <collision> primitives on the chain's links ({meshes} meshes, which give none); list them in [[collision.capsule]]"
    )]
    NoCapsules { meshes: usize },
}

/// How a mesh's distance field came out.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FieldReport {
    pub cell_mm: f64,
    pub nodes: usize,
    pub bytes: usize,
    /// Largest interpolation error found at check points, mm.
    pub error_mm: f64,
    /// Building it, or reading it from the cache.
    pub build_s: f64,
    /// Read from the field cache (`collision.field_cache`).
    pub cached: bool,
}

/// The collision world of a plan.
#[derive(Debug, Clone)]
pub struct Cell {
    /// Pairs and geometry; its weight is set per problem.
    pub clearance: Clearance,
    /// The part's distance field, and each mesh fixture's, in order.
    pub fields: Vec<(String, FieldReport)>,
    /// The SRDF the disabled pairs came from.
    pub srdf: Option<PathBuf>,
}

impl Cell {
    /// The cell of a job, or `None` where clearance is off (or `auto` and
    /// the robot has no capsules).
    pub fn new(
        keys: &CollisionKeys,
        fixtures: &[FixtureKeys],
        chain: &Chain,
        urdf: &Path,
        surface: &Surface,
    ) -> Result<Option<Self>, CellError> {
        let given: Vec<LinkCapsule> = keys
            .capsule
            .iter()
            .map(|c| LinkCapsule { link: c.link.clone(), a: c.a.into(), b: c.b.into(), radius: c.radius })
            .collect();
        let body = Body::new(chain, &given, keys.padding)?;
        match keys.mode {
            CollisionMode::Off => return Ok(None),
            CollisionMode::Auto if body.capsules.is_empty() => return Ok(None),
            CollisionMode::On if body.capsules.is_empty() => {
                return Err(CellError::NoCapsules { meshes: chain.mesh_collisions });
            }
            _ => {}
        }
        let margins = Margins { own: keys.margin_self, world: keys.margin_world, tool: keys.tool_margin };
        let widest = body.capsules.iter().map(|c| c.radius).fold(0.0, f64::max);
        let cell = keys.grid_mm * 1e-3;
        // Far enough that every pair near its margin lies inside the grid.
        let band = widest + margins.world.max(margins.tool) + 2.0 * cell;
        let mut fields = Vec::new();
        let cache = keys.field_cache.then(FieldCache::default_dir).flatten().map(FieldCache::new);
        let mut field = |what: &str, mesh: &Mesh| -> Result<Arc<DistanceField>, CellError> {
            let start = Instant::now();
            let kind = DistanceField::kind_of(mesh);
            let (f, cached) = match &cache {
                Some(cache) => cache.field(mesh, kind, band, cell),
                None => DistanceField::build(mesh, kind, band, cell).map(|f| (f, false)),
            }
            .map_err(|source| CellError::Field { what: what.to_string(), source })?;
            fields.push((
                what.to_string(),
                FieldReport {
                    cell_mm: keys.grid_mm,
                    nodes: f.values.len(),
                    bytes: f.bytes(),
                    error_mm: f.error_m * 1e3,
                    build_s: start.elapsed().as_secs_f64(),
                    cached,
                },
            ));
            Ok(Arc::new(f))
        };
        let mut obstacles = vec![Obstacle {
            name: "part".into(),
            shape: Shape::Field { pose: *surface.placement(), field: field("the part", surface.mesh())? },
            role: Role::Part,
        }];
        for f in fixtures {
            let shape = match f.kind {
                FixtureKind::Box => {
                    let [x, y, z] = f.size.unwrap_or_default();
                    Shape::Box { pose: f.pose.isometry(), half: Vector3::new(x, y, z) * 0.5 }
                }
                FixtureKind::Plane => {
                    let [x, y, z] = f.normal.unwrap_or([0.0, 0.0, 1.0]);
                    Shape::Plane { normal: Unit::new_normalize(Vector3::new(x, y, z)), offset: f.offset.unwrap_or(0.0) }
                }
                FixtureKind::Mesh => {
                    let path = f.file.clone().unwrap_or_default();
                    let loaded =
                        Mesh::load(&path).map_err(|source| CellError::Mesh { name: f.name.clone(), source })?;
                    let frame = PartFrame { origin: PartOrigin::Mesh, units: f.units, up: UpAxis::PlusZ };
                    let (mesh, _) = frame.apply(loaded);
                    Shape::Field { pose: f.pose.isometry(), field: field(&format!("fixture '{}'", f.name), &mesh)? }
                }
            };
            obstacles.push(Obstacle { name: f.name.clone(), shape, role: Role::Fixture });
        }
        if let Some(z) = keys.floor_z {
            obstacles.push(Obstacle {
                name: "floor".into(),
                shape: Shape::Plane { normal: Vector3::z_axis(), offset: z },
                role: Role::Floor,
            });
        }
        let srdf = keys.srdf.clone().or_else(|| Some(urdf.with_extension("srdf")).filter(|p| p.exists()));
        let mut disabled = match &srdf {
            Some(path) => disabled_pairs(path)?,
            None => Vec::new(),
        };
        disabled.extend(keys.ignore.iter().map(|[a, b]| (a.clone(), b.clone())));
        let clearance = Clearance::new(&body, obstacles, &disabled, margins, 1.0)?;
        Ok(Some(Self { clearance, fields, srdf }))
    }

    /// This cell with the part moved to `pose`.
    pub fn reposed(&self, pose: &Pose) -> Self {
        let mut cell = self.clone();
        for o in cell.clearance.obstacles.iter_mut().filter(|o| o.role == Role::Part) {
            if let Shape::Field { pose: at, .. } = &mut o.shape {
                *at = pose.isometry();
            }
        }
        cell
    }

    /// The clearance objective at `weight`.
    pub fn objective(&self, weight: f64) -> Arc<Clearance> {
        Arc::new(self.clearance.with_weight(weight))
    }

    /// The objective for a batch of part poses: the part sits elsewhere in
    /// each, so only the fixtures, the floor and the arm itself are checked.
    pub fn objective_without_part(&self, weight: f64) -> Arc<Clearance> {
        let c = &self.clearance;
        Arc::new(c.with_pairs(weight, |p| !matches!(p.other, Other::Obstacle(o) if c.obstacles[o].role == Role::Part)))
    }
}

/// What plan.json says of the cell.
#[derive(Debug, serde::Serialize)]
pub struct CellSummary {
    pub capsules: Vec<CapsuleSummary>,
    pub objects: Vec<String>,
    pub pairs: usize,
    pub self_pairs: usize,
    pub srdf: Option<String>,
    pub fields: Vec<(String, FieldReport)>,
}

#[derive(Debug, serde::Serialize)]
pub struct CapsuleSummary {
    pub link: String,
    pub radius_m: f64,
    pub tool: bool,
}

impl CellSummary {
    pub fn of(cell: &Cell) -> Self {
        let c = &cell.clearance;
        Self {
            capsules: c
                .capsules
                .iter()
                .map(|k| CapsuleSummary { link: k.link.clone(), radius_m: k.radius, tool: k.tool })
                .collect(),
            objects: c.obstacles.iter().map(|o| o.name.clone()).collect(),
            pairs: c.pairs.len(),
            self_pairs: c.pairs.iter().filter(|p| matches!(p.other, Other::Capsule(_))).count(),
            srdf: cell.srdf.as_ref().map(|p| p.display().to_string()),
            fields: cell.fields.clone(),
        }
    }
}
