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

/// Solves trajectory 0 of `a` through direct's assembling path, the blocks
/// handed out by an assembly callback as the LM's problem would.
fn assemble_and_solve(a: &engrave::band::BlockTridiagonal, lambda: f64, rhs: &[f64]) -> Result<Vec<f64>, SolveError> {
    let (m, len) = (a.m, a.block_len());
    let assemble = |range: std::ops::Range<usize>, d: &mut [f64], l: &mut [f64], g: &mut [f64], h: &mut [f64]| {
        assert_eq!(
            (d.len(), l.len(), g.len(), h.len()),
            (range.len() * len, range.len() * len, range.len() * m, range.len() * m)
        );
        d.copy_from_slice(&a.diag[range.start * len..range.end * len]);
        l.copy_from_slice(&a.lower[range.start * len..range.end * len]);
        for (gi, r) in g.iter_mut().zip(&rhs[range.start * m..range.end * m]) {
            *gi = -r;
        }
        h.fill(1.0);
    };
    let mut band = engrave::band::BlockTridiagonal::zeros(1, a.blocks, a.dofs, a.m / a.dofs);
    let (mut g, mut h, mut x) = (vec![0.0; a.dim()], vec![0.0; a.dim()], vec![0.0; a.dim()]);
    Direct::default().assemble_and_solve(&mut band, lambda, &assemble, &mut g, &mut h, &mut x)?;
    assert!(g.iter().zip(rhs).all(|(gi, r)| *gi == -r), "g is the assembled gradient");
    Ok(x)
}

fn max_rel_diff(x: &[f64], expected: &[f64]) -> f64 {
    let scale = expected.iter().fold(0.0f64, |s, v| s.max(v.abs()));
    x.iter().zip(expected).fold(0.0f64, |s, (p, q)| s.max((p - q).abs())) / scale
}

#[test]
fn direct_from_both_ends_matches_the_oracle_and_the_one_way_sweep() {
    let mut rng = StdRng::seed_from_u64(21);
    // m = 14 and 7 (fixed-size kernels), 6 and 12 (any size); chains of 1 to 5 blocks,
    // and across the 1024-block pipeline chunks of both workers.
    for (dofs, k) in [(7, 2), (7, 1), (3, 2), (6, 2)] {
        for blocks in [1, 2, 3, 4, 5, 2049, 4100] {
            for triangular in [true, false] {
                let a = random_system(&mut rng, 1, blocks, dofs, k, triangular);
                let rhs: Vec<f64> = (0..a.dim()).map(|_| rng.random_range(-1.0..1.0)).collect();
                let x = assemble_and_solve(&a, 1e-3, &rhs).unwrap();
                let mut expected = vec![0.0; a.dim()];
                let what = format!("m {} blocks {blocks} triangular {triangular}", a.m);
                if blocks < 100 {
                    DenseOracle.solve(&mut a.clone(), &[1e-3], &rhs, &mut expected).unwrap();
                    assert!(
                        max_rel_diff(&x, &expected) <= 1e-12,
                        "{what}: vs the oracle {:e}",
                        max_rel_diff(&x, &expected)
                    );
                }
                Direct::default().solve(&mut a.clone(), &[1e-3], &rhs, &mut expected).unwrap();
                assert!(max_rel_diff(&x, &expected) <= 1e-11, "{what}: vs one way {:e}", max_rel_diff(&x, &expected));
            }
        }
    }
}

#[test]
fn direct_from_both_ends_names_a_failing_pivot_on_either_side_and_in_the_middle() {
    let mut rng = StdRng::seed_from_u64(23);
    let blocks = 3000;
    // Superblocks 0 (first, forward), 1499 (last forward), 1500 (the middle), 1501, 2999 (backward).
    for block in [0, 1499, 1500, 1501, 2999] {
        let mut a = random_system(&mut rng, 1, blocks, 7, 2, true);
        let m = a.m;
        let j = 7 + 5;
        let range = a.block_range(0, block);
        a.diag[range][j * m + j] = -1e3;
        let err = assemble_and_solve(&a, 0.0, &vec![1.0; a.dim()]).unwrap_err();
        let SolveError::NotPositiveDefinite { trajectory, frame, joint, .. } = err else { panic!("{err}") };
        assert_eq!((trajectory, frame, joint), (0, 2 * block + 1, 5), "block {block}: {err}");
    }
}

/// References for the register-blocked kernels: one rank-1 update after
/// another (S, W) and the right-looking Cholesky, as written before them.
fn reference_sub_outer(m: usize, w: &[f64], s: &mut [f64]) {
    for p in 0..m {
        for c in 0..m {
            for r in 0..m {
                s[c * m + r] -= w[p * m + c] * w[p * m + r];
            }
        }
    }
}

fn reference_to_w(m: usize, c: &[f64], l: &mut [f64]) {
    for j in 0..m {
        for p in 0..j {
            for r in 0..m {
                l[j * m + r] -= c[p * m + j] * l[p * m + r];
            }
        }
        let inv = 1.0 / c[j * m + j];
        for r in 0..m {
            l[j * m + r] *= inv;
        }
    }
}

fn reference_cholesky(m: usize, a: &mut [f64]) {
    for j in 0..m {
        let d = a[j * m + j].sqrt();
        a[j * m + j] = d;
        let inv = 1.0 / d;
        for r in j + 1..m {
            a[j * m + r] *= inv;
        }
        for c in j + 1..m {
            for r in c..m {
                a[c * m + r] -= a[j * m + c] * a[j * m + r];
            }
        }
    }
}

#[test]
fn the_register_blocked_kernels_match_one_update_after_another_bit_for_bit() {
    use engrave::band::kernels::{NonPositivePivot, cholesky_fixed, solve_right_lower_t_fixed, sub_outer_fixed};
    fn case<const M: usize>(rng: &mut StdRng) {
        let g: Vec<f64> = (0..M * M).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut a = vec![0.0; M * M];
        for c in 0..M {
            for r in 0..M {
                a[c * M + r] =
                    (0..M).map(|p| g[p * M + r] * g[p * M + c]).sum::<f64>() + if r == c { 1.0 } else { 0.0 };
            }
        }
        let (mut c, mut c_ref) = (a.clone(), a.clone());
        cholesky_fixed::<M>(&mut c).unwrap();
        reference_cholesky(M, &mut c_ref);
        for col in 0..M {
            assert_eq!(c[col * M + col..(col + 1) * M], c_ref[col * M + col..(col + 1) * M], "m {M}: C column {col}");
            assert_eq!(c[col * M..col * M + col], a[col * M..col * M + col], "m {M}: the upper triangle is kept");
        }
        let l: Vec<f64> = (0..M * M).map(|_| rng.random_range(-1.0..1.0)).collect();
        let (mut w, mut w_ref) = (l.clone(), l);
        solve_right_lower_t_fixed::<M>(&c, &mut w);
        reference_to_w(M, &c, &mut w_ref);
        assert_eq!(w, w_ref, "m {M}: W");
        let (mut s, mut s_ref) = (a.clone(), a);
        sub_outer_fixed::<M>(&w, &mut s);
        reference_sub_outer(M, &w, &mut s_ref);
        assert_eq!(s, s_ref, "m {M}: S - W W^T");
        // A non-positive pivot is named by its row.
        let mut bad = vec![0.0; M * M];
        (0..M).for_each(|j| bad[j * M + j] = if j == M - 2 { -3.0 } else { 1.0 });
        assert_eq!(cholesky_fixed::<M>(&mut bad), Err(NonPositivePivot { row: M - 2, value: -3.0 }));
    }
    let mut rng = StdRng::seed_from_u64(31);
    for _ in 0..20 {
        case::<7>(&mut rng);
        case::<14>(&mut rng);
        case::<21>(&mut rng);
    }
}
