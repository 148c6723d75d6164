//! `cargo bench --bench band`: the linear backends alone on a random SPD
//! block-tridiagonal system shaped like the sample's (m = 14: 7 joints, 2
//! frames per superblock, triangular couplings), median of 5 solves, in one
//! run so that backends compare as ratios; then the LM's pipelined direct
//! solve from both ends (assembly here: a copy of the system's blocks).

use std::time::Instant;

use engrave::band::BlockTridiagonal;
use engrave::solve::{Direct, LinearSolver, Pcg, PcgSettings, Spike};

/// Deterministic pseudo-random numbers in [-1, 1) (xorshift).
fn uniform(state: &mut u64) -> f64 {
    *state ^= *state << 13;
    *state ^= *state >> 7;
    *state ^= *state << 17;
    (*state >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

fn system(blocks: usize) -> BlockTridiagonal {
    let mut a = BlockTridiagonal::zeros(1, blocks, 7, 2);
    let m = a.m;
    let mut state = 0x9e3779b97f4a7c15;
    for i in 0..blocks {
        let range = a.block_range(0, i);
        let g: Vec<f64> = (0..m * m).map(|_| uniform(&mut state)).collect();
        let d = &mut a.diag[range.clone()];
        for c in 0..m {
            for r in 0..m {
                d[c * m + r] = (0..m).map(|p| g[p * m + r] * g[p * m + c]).sum::<f64>();
            }
            d[c * m + c] += 2.0 * m as f64;
        }
        if i + 1 < blocks {
            for c in 0..m {
                for r in 0..=c {
                    a.lower[range.start + c * m + r] = uniform(&mut state);
                }
            }
        }
    }
    a
}

fn main() {
    println!("{:>9} {:>8} {:>12} {:>14}", "blocks", "backend", "solve_ms", "ns_per_block");
    for blocks in [4096, 65536, 540_000] {
        let a = system(blocks);
        let rhs: Vec<f64> = (0..a.dim()).map(|i| ((i * 7919) % 1000) as f64 / 1000.0).collect();
        let mut x = vec![0.0; rhs.len()];
        let mut backends: Vec<Box<dyn LinearSolver>> = vec![
            Box::new(Direct::default()),
            Box::new(Spike::new(None)),
            Box::new(Pcg::new(PcgSettings { tolerance: 1e-8, max_iterations: 200 })),
        ];
        for solver in backends.iter_mut() {
            let mut times = Vec::new();
            for _ in 0..5 {
                let mut work = a.clone();
                let start = Instant::now();
                solver.solve(&mut work, &[1e-3], &rhs, &mut x).expect("SPD system");
                times.push(start.elapsed().as_secs_f64());
            }
            times.sort_by(f64::total_cmp);
            let t = times[2];
            println!("{blocks:>9} {:>8} {:>12.2} {:>14.0}", solver.name(), t * 1e3, t * 1e9 / blocks as f64);
        }
    }
    println!("\n{:>9} {:>12} {:>12} {:>14}", "blocks", "pipelined", "solve_ms", "ns_per_block");
    let blocks = 540_000;
    {
        let a = system(blocks);
        let (m, len) = (a.m, a.block_len());
        let g: Vec<f64> = (0..a.dim()).map(|i| ((i * 7919) % 1000) as f64 / 1000.0).collect();
        let assemble = |range: std::ops::Range<usize>, d: &mut [f64], l: &mut [f64], gc: &mut [f64], hc: &mut [f64]| {
            d.copy_from_slice(&a.diag[range.start * len..range.end * len]);
            l.copy_from_slice(&a.lower[range.start * len..range.end * len]);
            gc.copy_from_slice(&g[range.start * m..range.end * m]);
            for (hb, db) in hc.chunks_mut(m).zip(d.chunks(len)) {
                hb.iter_mut().enumerate().for_each(|(j, h)| *h = db[j * m + j]);
            }
        };
        let (mut work, mut gw, mut hd, mut x) = (a.clone(), vec![0.0; a.dim()], vec![0.0; a.dim()], vec![0.0; a.dim()]);
        let mut times = Vec::new();
        for _ in 0..5 {
            let start = Instant::now();
            Direct::default()
                .assemble_and_solve(&mut work, 1e-3, &assemble, &mut gw, &mut hd, &mut x)
                .expect("SPD system");
            times.push(start.elapsed().as_secs_f64());
        }
        times.sort_by(f64::total_cmp);
        let t = times[2];
        println!("{blocks:>9} {:>12} {:>12.2} {:>14.0}", "direct", t * 1e3, t * 1e9 / blocks as f64);
    }
}
