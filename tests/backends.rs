//! Every linear backend against the dense Cholesky oracle, on seeded random
//! SPD block-tridiagonal systems, with one test body.

use engrave::solve::{DenseOracle, Direct, LinearSolver, Pcg, PcgSettings, SolveError, Spike};
use rand::{Rng, SeedableRng, rngs::StdRng};

mod common;
use common::random_system;

fn check(solver: &mut dyn LinearSolver, tolerance: f64) {
    let mut rng = StdRng::seed_from_u64(11);
    // (batch, blocks, dofs, frames per block): several m, N, B, N odd.
    let shapes = [(1, 1, 3, 1), (1, 2, 2, 2), (1, 7, 3, 2), (2, 13, 7, 2), (3, 33, 4, 1), (1, 41, 7, 3), (4, 10, 7, 1)];
    for &(batch, blocks, dofs, k) in &shapes {
        for triangular in [true, false] {
            let a = random_system(&mut rng, batch, blocks, dofs, k, triangular);
            let lambda: Vec<f64> = (0..batch).map(|b| [0.0, 1e-3, 0.5][b % 3]).collect();
            let rhs: Vec<f64> = (0..batch * a.dim()).map(|_| rng.random_range(-1.0..1.0)).collect();
            let (mut x, mut expected) = (vec![0.0; rhs.len()], vec![0.0; rhs.len()]);
            solver.solve(&mut a.clone(), &lambda, &rhs, &mut x).unwrap();
            DenseOracle.solve(&mut a.clone(), &lambda, &rhs, &mut expected).unwrap();
            let scale = expected.iter().fold(0.0f64, |s, v| s.max(v.abs()));
            let err = x.iter().zip(&expected).fold(0.0f64, |s, (p, q)| s.max((p - q).abs()));
            assert!(
                err <= tolerance * scale,
                "{}: shape {:?} triangular {triangular}: error {err:e}",
                solver.name(),
                (batch, blocks, dofs, k)
            );
        }
    }
}

#[test]
fn direct_matches_the_oracle() {
    check(&mut Direct::default(), 1e-12);
}

#[test]
fn spike_matches_the_oracle_for_every_partition_count() {
    for parts in [None, Some(1), Some(2), Some(3), Some(5), Some(1000)] {
        check(&mut Spike::new(parts), 1e-11);
    }
}

#[test]
fn spike_with_half_as_many_partitions_as_blocks() {
    let mut rng = StdRng::seed_from_u64(5);
    for blocks in [4, 9, 16, 31] {
        let a = random_system(&mut rng, 2, blocks, 3, 2, true);
        let rhs: Vec<f64> = (0..2 * a.dim()).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (mut x, mut expected) = (vec![0.0; rhs.len()], vec![0.0; rhs.len()]);
        Spike::new(Some(blocks / 2)).solve(&mut a.clone(), &[0.0, 0.1], &rhs, &mut x).unwrap();
        DenseOracle.solve(&mut a.clone(), &[0.0, 0.1], &rhs, &mut expected).unwrap();
        for (p, q) in x.iter().zip(&expected) {
            assert!((p - q).abs() < 1e-11, "{blocks} blocks");
        }
    }
}

#[test]
fn pcg_converges_to_the_oracle_within_its_tolerance() {
    let mut pcg = Pcg::new(PcgSettings { tolerance: 1e-12, max_iterations: 2000 });
    check(&mut pcg, 1e-9);
}

#[test]
fn a_non_positive_pivot_names_trajectory_frame_and_joint() {
    let mut rng = StdRng::seed_from_u64(9);
    let mut a = random_system(&mut rng, 2, 6, 7, 2, true);
    let m = a.m;
    // Frame 9 (superblock 4, second frame), joint 3 of trajectory 1: a negative diagonal.
    let range = a.block_range(1, 4);
    let j = 7 + 3;
    a.diag[range][j * m + j] = -50.0;
    let rhs = vec![1.0; 2 * a.dim()];
    let mut x = vec![0.0; rhs.len()];
    for solver in [&mut Direct::default() as &mut dyn LinearSolver, &mut Spike::new(Some(2)), &mut DenseOracle] {
        let err = solver.solve(&mut a.clone(), &[0.0, 0.0], &rhs, &mut x).unwrap_err();
        let SolveError::NotPositiveDefinite { trajectory, frame, joint, .. } = err else {
            panic!("{}: expected a pivot error, got {err}", solver.name());
        };
        assert_eq!((trajectory, frame, joint), (1, 9, 3), "{}: {err}", solver.name());
    }
}
