//! The structs the kernels take by value, laid out exactly as in
//! `kernels/common.cuh` and `kernels/pcg.cu` (and `LmRule`, which the CPU
//! driver shares, in `solve/lm.rs`). Device pointers are u64.

use cudarc::driver::DeviceRepr;

use crate::problem::Problem;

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
        }
    }
}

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
unsafe impl DeviceRepr for crate::solve::LmRule {}
unsafe impl DeviceRepr for LmState {}
unsafe impl DeviceRepr for Band {}
unsafe impl DeviceRepr for Segments {}
unsafe impl DeviceRepr for Cg {}
