//! The clearance objective (`problem::Clearance`) as the kernels read it:
//! flat records of its capsules, obstacles and pairs (`abi`), and each
//! distinct distance field once, whose node values the field obstacles
//! point at.

use std::sync::Arc;

use super::abi::{
    Capsule, ClearancePair, OBSTACLE_BOX, OBSTACLE_FIELD, OBSTACLE_PLANE, OTHER_CAPSULE, OTHER_OBSTACLE, Obstacle,
};
use crate::part::{DistanceField, Shape};
use crate::problem::{Clearance, Other, Problem};

/// The records of one clearance objective, field pointers not yet set.
pub(super) struct Records<'a> {
    pub(super) capsules: Vec<Capsule>,
    pub(super) obstacles: Vec<Obstacle>,
    pub(super) pairs: Vec<ClearancePair>,
    /// Every distinct field (by its `Arc`) once, in first-use order.
    pub(super) fields: Vec<&'a Arc<DistanceField>>,
    /// Per obstacle: its field's index in `fields`.
    pub(super) field_of: Vec<Option<usize>>,
}

impl<'a> Records<'a> {
    pub(super) fn of(clearance: &'a Clearance) -> Self {
        let capsules = clearance
            .capsules
            .iter()
            .map(|c| Capsule {
                frame: c.frame as i32,
                tool: c.tool as i32,
                a: c.a.coords.into(),
                b: c.b.coords.into(),
                radius: c.radius,
            })
            .collect();
        let mut shared: Vec<&'a Arc<DistanceField>> = Vec::new();
        let mut field_of = Vec::new();
        let obstacles = clearance
            .obstacles
            .iter()
            .map(|o| {
                let mut record = Obstacle {
                    kind: OBSTACLE_PLANE,
                    dims: [0; 3],
                    quat: [0.0, 0.0, 0.0, 1.0],
                    trans: [0.0; 3],
                    normal: [0.0; 3],
                    offset: 0.0,
                    half: [0.0; 3],
                    origin: [0.0; 3],
                    cell: 0.0,
                    error_m: 0.0,
                    solid_lo: [0.0; 3],
                    solid_hi: [0.0; 3],
                    values: 0,
                };
                let pose = |r: &mut Obstacle, pose: &nalgebra::Isometry3<f64>| {
                    r.quat = pose.rotation.quaternion().coords.into();
                    r.trans = pose.translation.vector.into();
                };
                let mut index = None;
                match &o.shape {
                    Shape::Plane { normal, offset } => {
                        record.normal = normal.into_inner().into();
                        record.offset = *offset;
                    }
                    Shape::Box { pose: at, half } => {
                        record.kind = OBSTACLE_BOX;
                        pose(&mut record, at);
                        record.half = (*half).into();
                    }
                    Shape::Field { pose: at, field } => {
                        record.kind = OBSTACLE_FIELD;
                        pose(&mut record, at);
                        record.dims = field.dims.map(|n| n as i32);
                        record.origin = field.origin.coords.into();
                        record.cell = field.cell;
                        record.error_m = field.error_m;
                        record.solid_lo = field.solid_box[0].coords.into();
                        record.solid_hi = field.solid_box[1].coords.into();
                        index = Some(shared.iter().position(|f| Arc::ptr_eq(f, field)).unwrap_or_else(|| {
                            shared.push(field);
                            shared.len() - 1
                        }));
                    }
                }
                field_of.push(index);
                record
            })
            .collect();
        let pairs = clearance
            .pairs
            .iter()
            .map(|p| {
                let (other_kind, other) = match p.other {
                    Other::Capsule(c) => (OTHER_CAPSULE, c),
                    Other::Obstacle(o) => (OTHER_OBSTACLE, o),
                };
                let at_part = clearance.works_at_part(p) as i32;
                ClearancePair { capsule: p.capsule as i32, other_kind, other: other as i32, at_part, margin: p.margin }
            })
            .collect();
        Self { capsules, obstacles, pairs, fields: shared, field_of }
    }

    /// Points every field obstacle at its field's values (`values[i]`: the
    /// device address of `fields[i]`'s).
    pub(super) fn point_at(&mut self, values: &[u64]) {
        for (o, f) in self.obstacles.iter_mut().zip(&self.field_of) {
            if let Some(f) = f {
                o.values = values[*f];
            }
        }
    }
}

/// The clearance records of a problem as bytes, for running the kernels on
/// the CPU (`tests/kernel_emulation.rs`), which places them and the field
/// values itself and sets the pointers.
pub struct KernelClearance<'a> {
    pub capsules: Vec<u8>,
    /// Field obstacles' `values` null.
    pub obstacles: Vec<u8>,
    pub pairs: Vec<u8>,
    /// Each distinct field's node values once.
    pub fields: Vec<&'a [f64]>,
    /// Per obstacle: its field's index in `fields`, or -1.
    pub obstacle_field: Vec<i64>,
}

/// `problem`'s clearance records (see [`KernelClearance`]), or `None` without clearance.
pub fn kernel_clearance_bytes<const N: usize>(problem: &Problem<N>) -> Option<KernelClearance<'_>> {
    let records = Records::of(problem.clearance.as_deref()?);
    Some(KernelClearance {
        capsules: bytes(&records.capsules),
        obstacles: bytes(&records.obstacles),
        pairs: bytes(&records.pairs),
        fields: records.fields.iter().map(|f| f.values.as_slice()).collect(),
        obstacle_field: records.field_of.iter().map(|f| f.map_or(-1, |i| i as i64)).collect(),
    })
}

fn bytes<T: Copy>(records: &[T]) -> Vec<u8> {
    // SAFETY: the records are repr(C) plain numbers without implicit padding.
    unsafe { std::slice::from_raw_parts(records.as_ptr().cast::<u8>(), size_of_val(records)) }.to_vec()
}
