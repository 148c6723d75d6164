//! The structs the kernels take by value, laid out exactly as in
//! `kernels/common.cuh` and `kernels/pcg.cu` (and `LmRule`, which the CPU
//! driver shares, in `solve/lm.rs`), and the clearance records the
//! parameters point at. Device pointers are u64; every pad is explicit.

use cudarc::driver::{DeviceRepr, ValidAsZeroBits};

use crate::problem::{Clearance, Problem};

#[repr(C)]
#[derive(Clone, Copy)]
pub struct Joint {
    pub rot: [f64; 9],
    pub trans: [f64; 3],
    pub axis: [f64; 3],
    pub revolute: i32,
    pub along_z: i32,
}

#[repr(C)]
#[derive(Clone, Copy)]
pub struct Params<const N: usize> {
    pub batch: i32,
    pub frames: i32,
    pub blocks: i32,
    pub dim: i32,
    pub dt: f64,
    pub joint: [Joint; N],
    pub tip_rot: [f64; 9],
    pub tip_trans: [f64; 3],
    pub limit_lo: [f64; N],
    pub limit_hi: [f64; N],
    pub rest: [f64; N],
    pub vmax: [f64; N],
    pub w_limit: f64,
    pub w_rest: f64,
    pub w_vlim: f64,
    pub order: [i32; 3],
    pub pad: i32,
    pub coeff: [[f64; 4]; 3],
    pub sw2: [[f64; N]; 3],
    pub target_pos: u64,
    pub target_axis: u64,
    pub w_pos: u64,
    pub w_axis: u64,
    pub pinned: u64,
    /// Collision clearance (`Problem::clearance`; all 0 without it): the
    /// record counts, the golden-section steps of a box approach.
    pub n_capsules: i32,
    pub n_obstacles: i32,
    pub n_pairs: i32,
    pub golden_iterations: i32,
    pub w_collision: f64,
    /// Frame 0 of the body (the base link in the world), rotation row-major.
    pub mount_rot: [f64; 9],
    pub mount_trans: [f64; 3],
    /// Device arrays of [`Capsule`], [`Obstacle`] and [`ClearancePair`]
    /// (set by the upload; 0 here).
    pub capsules: u64,
    pub obstacles: u64,
    pub pairs: u64,
}

/// Target and pin buffers the parameters point at.
pub struct ProblemPointers {
    pub target_pos: u64,
    pub target_axis: u64,
    pub w_pos: u64,
    pub w_axis: u64,
    pub pinned: u64,
}

impl<const N: usize> Params<N> {
    pub fn new(problem: &Problem<N>, blocks: usize, m: usize, ptr: ProblemPointers) -> Self {
        let (joints, tip_rotation, tip_translation) = problem.kin.describe();
        let row_major = |r: &nalgebra::Matrix3<f64>| std::array::from_fn(|i| r[(i / 3, i % 3)]);
        let mut order = [0; 3];
        let mut coeff = [[0.0; 4]; 3];
        let mut sw2 = [[0.0; N]; 3];
        for (s, st) in problem.stencils.iter().enumerate() {
            order[s] = st.order() as i32;
            coeff[s][..st.coeffs.len()].copy_from_slice(&st.coeffs);
            sw2[s] = st.weight.map(|w| w * w);
        }
        let clearance = problem.clearance.as_deref();
        let count = |n: fn(&Clearance) -> usize| clearance.map_or(0, |c| n(c) as i32);
        let (mount_rotation, mount_translation) = problem.kin.mount();
        Self {
            batch: problem.batch() as i32,
            frames: problem.frames() as i32,
            blocks: blocks as i32,
            dim: (blocks * m) as i32,
            dt: problem.dt,
            joint: joints.map(|j| Joint {
                rot: row_major(&j.rotation),
                trans: j.translation.into(),
                axis: j.axis.into(),
                revolute: j.revolute as i32,
                along_z: (j.axis == nalgebra::Vector3::z()) as i32,
            }),
            tip_rot: row_major(&tip_rotation),
            tip_trans: tip_translation.into(),
            limit_lo: problem.limit_lo,
            limit_hi: problem.limit_hi,
            rest: problem.rest.into(),
            vmax: problem.velocity_max,
            w_limit: problem.w_limit,
            w_rest: problem.w_rest,
            w_vlim: problem.w_velocity_limit,
            order,
            pad: 0,
            coeff,
            sw2,
            target_pos: ptr.target_pos,
            target_axis: ptr.target_axis,
            w_pos: ptr.w_pos,
            w_axis: ptr.w_axis,
            pinned: ptr.pinned,
            n_capsules: count(|c| c.capsules.len()),
            n_obstacles: count(|c| c.obstacles.len()),
            n_pairs: count(|c| c.pairs.len()),
            golden_iterations: crate::part::GOLDEN_ITERATIONS as i32,
            w_collision: clearance.map_or(0.0, |c| c.weight),
            mount_rot: row_major(&mount_rotation),
            mount_trans: mount_translation.into(),
            capsules: 0,
            obstacles: 0,
            pairs: 0,
        }
    }
}

/// A collision capsule, fixed in moving frame `frame` (0: the base link,
/// i + 1: the child of moving joint i), as `robot::Capsule`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Capsule {
    pub frame: i32,
    /// 1 on the tool link.
    pub tool: i32,
    pub a: [f64; 3],
    pub b: [f64; 3],
    pub radius: f64,
}

/// `Obstacle::kind`.
pub const OBSTACLE_PLANE: i32 = 0;
pub const OBSTACLE_BOX: i32 = 1;
pub const OBSTACLE_FIELD: i32 = 2;

/// An object of the cell, as `part::Shape`. A pose's rotation is the
/// unit quaternion nalgebra's `Isometry3` holds, (i, j, k, w): the kernels
/// apply it by the same formula, so that they round as the CPU does.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Obstacle {
    pub kind: i32,
    /// Field: nodes per axis.
    pub dims: [i32; 3],
    /// Box / field: the pose (rotation as a quaternion, translation).
    pub quat: [f64; 4],
    pub trans: [f64; 3],
    /// Plane: solid below normal . p = offset.
    pub normal: [f64; 3],
    pub offset: f64,
    /// Box: half sides along the pose's axes.
    pub half: [f64; 3],
    /// Field: node (0, 0, 0) in the field's frame, node spacing, build error,
    /// and the box holding the solid (corners, the field's frame).
    pub origin: [f64; 3],
    pub cell: f64,
    pub error_m: f64,
    pub solid_lo: [f64; 3],
    pub solid_hi: [f64; 3],
    /// Field: device pointer to its node values (f64, x fastest), shared by
    /// every obstacle of the same field.
    pub values: u64,
}

/// `ClearancePair::other_kind`.
pub const OTHER_CAPSULE: i32 = 0;
pub const OTHER_OBSTACLE: i32 = 1;

/// A checked pair, as `problem::Pair`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClearancePair {
    pub capsule: i32,
    pub other_kind: i32,
    pub other: i32,
    /// 1: a tool capsule against the part (`Clearance::works_at_part`).
    pub at_part: i32,
    pub margin: f64,
}

/// One frame's closest approaches, as the `approaches` kernel writes them
/// (`problem::FrameApproach`; pair indices -1 for none).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Approach {
    pub min: f64,
    pub inside: f64,
    pub map: f64,
    pub pair: i32,
    pub inside_pair: i32,
}

impl Approach {
    pub fn frame(&self) -> crate::problem::FrameApproach {
        let index = |i: i32| usize::try_from(i).ok();
        crate::problem::FrameApproach {
            min: self.min,
            pair: index(self.pair),
            inside: self.inside,
            inside_pair: index(self.inside_pair),
            map: self.map,
        }
    }
}

// The sizes common.cuh's records have (tests/emulate/lm_driver.cpp checks
// them against the compiled C++ too).
const _: () = assert!(size_of::<Capsule>() == 64 && align_of::<Capsule>() == 8);
const _: () = assert!(size_of::<Obstacle>() == 224 && align_of::<Obstacle>() == 8);
const _: () = assert!(size_of::<ClearancePair>() == 24 && align_of::<ClearancePair>() == 8);
const _: () = assert!(size_of::<Approach>() == 32 && align_of::<Approach>() == 8);
const _: () = assert!(size_of::<Params<7>>() == 1728 && std::mem::offset_of!(Params<7>, n_capsules) == 1584);
const _: () = assert!(std::mem::offset_of!(Params<7>, pairs) == 1720);

#[repr(C)]
#[derive(Clone, Copy)]
pub struct LmState {
    pub cost: u64,
    pub lambda: u64,
    pub growth: u64,
    pub converged: u64,
    pub done: u64,
    pub cost_trace: u64,
    pub damping: u64,
    pub accepted: u64,
    pub error: u64,
    pub error_pivot: u64,
    pub step: u64,
    pub pending: u64,
    pub why: u64,
}

#[repr(C)]
#[derive(Clone, Copy)]
pub struct Band {
    pub ed: u64,
    pub el: u64,
    pub hf: u64,
    pub vstep: u64,
    pub lambda: u64,
    pub batch: i32,
    pub blocks: i32,
}

#[repr(C)]
#[derive(Clone, Copy)]
pub struct Segments {
    pub length: i32,
    pub count: i32,
    pub origin_scale: i64,
    pub c: u64,
    pub sr: u64,
    pub sl: u64,
    pub sc: u64,
    pub rr: u64,
    pub rl: u64,
    pub gt: u64,
    pub u: u64,
}

#[repr(C)]
#[derive(Clone, Copy)]
pub struct Cg {
    pub pc: u64,
    pub rows: u64,
    pub r: u64,
    pub dir: u64,
    pub z: u64,
    pub ad: u64,
    pub partial: u64,
    pub rz: u64,
    pub alpha: u64,
    pub beta: u64,
    pub target: u64,
    pub active: u64,
    pub iterations: u64,
    pub max_iterations: i32,
    pub tolerance: f64,
    pub blocks_x: i32,
    pub n: i64,
}

unsafe impl<const N: usize> DeviceRepr for Params<N> {}
// SAFETY: the clearance records are repr(C) plain numbers with explicit
// pads (all zeros is a valid record of each).
unsafe impl DeviceRepr for Capsule {}
unsafe impl DeviceRepr for Obstacle {}
unsafe impl DeviceRepr for ClearancePair {}
unsafe impl ValidAsZeroBits for Capsule {}
unsafe impl ValidAsZeroBits for Obstacle {}
unsafe impl ValidAsZeroBits for ClearancePair {}
unsafe impl DeviceRepr for Approach {}
unsafe impl ValidAsZeroBits for Approach {}
unsafe impl DeviceRepr for crate::solve::LmRule {}
unsafe impl DeviceRepr for LmState {}
unsafe impl DeviceRepr for Band {}
unsafe impl DeviceRepr for Segments {}
unsafe impl DeviceRepr for Cg {}
