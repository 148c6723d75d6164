//! Initialization for whole-raster programs: per-frame IK on a coarse grid
//! of keyframes (continuation outward from the centre, each keyframe
//! warm-started from its neighbour), bilinear interpolation in joint space
//! for every pixel, linear extrapolation along the row for overscan; and
//! the warm start on it, which carries a previous solve's correction over
//! where both initializations are one branch of the per-frame IK.

use nalgebra::SVector;
use rayon::prelude::*;

use super::frame_ik::{frame_q, set_frame_q, solve_frame};
use crate::problem::Problem;
use crate::toolpath::FrameMap;

/// Keyframe spacing in pixels.
const SPACING: usize = 16;

fn grid(len: usize) -> Vec<usize> {
    let mut g: Vec<usize> = (0..len).step_by(SPACING).collect();
    if g.last() != Some(&(len - 1)) {
        g.push(len - 1);
    }
    g
}

/// Initial joint values for every trajectory of `problem` (B*T*N).
pub fn initialize<const N: usize>(problem: &Problem<N>, layout: FrameMap, seed: &SVector<f64, N>) -> Vec<f64> {
    let t = problem.frames();
    let mut q = vec![0.0; problem.batch() * t * N];
    q.par_chunks_mut(t * N).enumerate().for_each(|(b, qb)| initialize_one(problem, b, layout, seed, qb));
    q
}

/// a + f (b - a), in joint space.
fn lerp<const N: usize>(a: SVector<f64, N>, b: SVector<f64, N>, f: f64) -> SVector<f64, N> {
    a * (1.0 - f) + b * f
}

/// The keyframes below and above `v` on `grid` and where `v` lies between them (0 to 1).
fn span(grid: &[usize], v: usize) -> (usize, usize, f64) {
    let hi = grid.partition_point(|&g| g < v).clamp(1, grid.len().max(2) - 1).min(grid.len() - 1);
    let lo = hi.saturating_sub(1);
    let f = if grid[hi] == grid[lo] { 0.0 } else { (v - grid[lo]) as f64 / (grid[hi] - grid[lo]) as f64 };
    (lo, hi, f)
}

fn initialize_one<const N: usize>(
    problem: &Problem<N>,
    b: usize,
    layout: FrameMap,
    seed: &SVector<f64, N>,
    q: &mut [f64],
) {
    let t = problem.frames();
    let index = |row: usize, col: usize| b * t + layout.frame(row, col);
    let (rows, cols) = (grid(layout.height), grid(layout.width));
    let (rc, cc) = (rows.len() / 2, cols.len() / 2);
    // The centre keyframe to convergence, then up and down its column (the two halves at once).
    let mut centre = *seed;
    solve_frame(problem, index(rows[rc], cols[cc]), &mut centre, 200, true);
    let walk = |keys: &mut [SVector<f64, N>], at: &dyn Fn(usize) -> usize| {
        let mut current = centre;
        for (i, k) in keys.iter_mut().enumerate() {
            solve_frame(problem, at(i), &mut current, 40, true);
            *k = current;
        }
    };
    let mut above = vec![centre; rows.len() - rc - 1];
    let mut below = vec![centre; rc];
    rayon::join(
        || walk(&mut above, &|i| index(rows[rc + 1 + i], cols[cc])),
        || walk(&mut below, &|i| index(rows[rc - 1 - i], cols[cc])),
    );
    let mut key = vec![*seed; rows.len() * cols.len()];
    let column = below.iter().rev().chain([&centre]).chain(&above);
    for (r, k) in column.enumerate() {
        key[r * cols.len() + cc] = *k;
    }
    // Each keyframe row outward from its centre column, rows in parallel.
    key.par_chunks_mut(cols.len()).enumerate().for_each(|(r, row_keys)| {
        let start = row_keys[cc];
        for order in [(cc + 1..cols.len()).collect::<Vec<_>>(), (0..cc).rev().collect()] {
            let mut current = start;
            for c in order {
                solve_frame(problem, index(rows[r], cols[c]), &mut current, 40, true);
                row_keys[c] = current;
            }
        }
    });
    // Interpolation between keyframes, rows in parallel (each row's frames are its own).
    let solve_at = |row: usize, col: usize, from: SVector<f64, N>| {
        let mut current = from;
        solve_frame(problem, index(row, col), &mut current, 40, true);
        current
    };
    let cost_at = |row: usize, col: usize, q: &SVector<f64, N>| problem.frame_cost(index(row, col), q);
    let switches = branch_switches(layout, &rows, &cols, &key, solve_at, cost_at);
    let per_row = layout.frames_per_row();
    q[..layout.height * per_row * N].par_chunks_mut(per_row * N).enumerate().for_each(|(row, q)| {
        let origin = row * per_row;
        let (r0, r1, fr) = span(&rows, row);
        let k = |r: usize, c: usize| key[r * cols.len() + c];
        // Down keyframe column c: linear, or a step past the cell's switch row.
        let down = |c: usize| match &switches[r0 * cols.len() + c] {
            Some(s) => s.at(row, (rows[r0], k(r0, c)), (rows[r1], k(r1, c))),
            None => lerp(k(r0, c), k(r1, c), fr),
        };
        for col in 0..layout.width {
            let (c0, c1, fc) = span(&cols, col);
            let value = lerp(down(c0), down(c1), fc);
            set_frame_q(q, layout.frame(row, col) - origin, &value);
        }
        // Overscan: continue each row end linearly in joint space.
        let (first, last) = (layout.overscan, layout.overscan + layout.width - 1);
        let at = frame_q::<N>;
        let (lead, trail) = if layout.width > 1 {
            (at(q, first) - at(q, first + 1), at(q, last) - at(q, last - 1))
        } else {
            (SVector::zeros(), SVector::zeros())
        };
        for kf in 1..=layout.overscan {
            let v = at(q, first) + lead * kf as f64;
            set_frame_q(q, first - kf, &v);
            let v = at(q, last) + trail * kf as f64;
            set_frame_q(q, last + kf, &v);
        }
    });
}

/// A branch switch between two keyframes one above the other: the upper
/// keyframe's branch down to image row `last` (solved there: `above`), the
/// lower's from `last + 1` (`below`).
struct Switch<const N: usize> {
    last: usize,
    above: SVector<f64, N>,
    below: SVector<f64, N>,
}

impl<const N: usize> Switch<N> {
    /// The joints at image `row` between keyframe rows `top` (keyframe
    /// `upper`) and `bottom` (`lower`): each branch linear to the switch.
    fn at(
        &self,
        row: usize,
        (top, upper): (usize, SVector<f64, N>),
        (bottom, lower): (usize, SVector<f64, N>),
    ) -> SVector<f64, N> {
        let along = |from: usize, to: usize| if to > from { (row - from) as f64 / (to - from) as f64 } else { 0.0 };
        if row > self.last {
            lerp(self.below, lower, along(self.last + 1, bottom))
        } else {
            lerp(upper, self.above, along(top, self.last))
        }
    }
}

/// Per keyframe cell row and keyframe column (`rows` x `cols`, the last
/// row unused): the switch where the two keyframes of that column are on
/// different branches, else `None` (interpolated linearly). `solve_at(row,
/// col, from)` is the per-frame IK at a pixel from a start, `cost_at(row,
/// col, q)` its per-frame cost.
///
/// Blending two branches passes through the configurations between them,
/// which an obstacle may fill (on the sample the spin beside the clamp:
/// +0.6 and -1.0 rad, and the frames between in the clamp), and steps the
/// joint by a sixteenth of the switch at every turnaround. A solved program
/// switches branches between two rows instead, where they join at the row
/// end on which the branches agree; so does this, at the join nearest the
/// cell's middle whose end column is linear, each side continued from its
/// keyframe to the switch. A cell whose every join switches stays linear,
/// and so does one whose switched columns cost more per frame than blended
/// (a start that no branch continues well, e.g. through an obstacle).
fn branch_switches<const N: usize>(
    layout: FrameMap,
    rows: &[usize],
    cols: &[usize],
    key: &[SVector<f64, N>],
    solve_at: impl Fn(usize, usize, SVector<f64, N>) -> SVector<f64, N> + Sync,
    cost_at: impl Fn(usize, usize, &SVector<f64, N>) -> f64 + Sync,
) -> Vec<Option<Switch<N>>> {
    let width = cols.len();
    let k = |r: usize, c: usize| key[r * width + c];
    let apart = |r: usize, c: usize| (k(r, c) - k(r + 1, c)).amax() >= BRANCH_SWITCH;
    let last_row = |r: usize| {
        // Row `last` joins row `last + 1` at its end: keyframe column 0 or the last.
        let joins_linearly = |last: usize| {
            let ends_right = layout.frame(last, layout.width - 1) > layout.frame(last, 0);
            !apart(r, if ends_right { width - 1 } else { 0 })
        };
        let (top, bottom) = (rows[r], rows[r + 1]);
        let middle = (top + bottom) / 2;
        (top..bottom).filter(|&last| joins_linearly(last)).min_by_key(|&last| last.abs_diff(middle))
    };
    let cells: Vec<(usize, usize)> = (0..rows.len().saturating_sub(1))
        .filter(|&r| (0..width).any(|c| apart(r, c)))
        .filter_map(|r| last_row(r).map(|last| (r, last)))
        .collect();
    let switched: Vec<Vec<(usize, Switch<N>)>> = cells
        .into_par_iter()
        .map(|(r, last)| {
            let (top, bottom) = (rows[r], rows[r + 1]);
            let switches: Vec<(usize, Switch<N>)> = (0..width)
                .filter(|&c| apart(r, c))
                .map(|c| {
                    let (above, below) = (solve_at(last, cols[c], k(r, c)), solve_at(last + 1, cols[c], k(r + 1, c)));
                    (c, Switch { last, above, below })
                })
                .collect();
            // The switched and the blended columns' per-frame costs over the cell's rows.
            let (mut stepped, mut blended) = (0.0, 0.0);
            for (c, switch) in &switches {
                let (upper, lower) = (k(r, *c), k(r + 1, *c));
                for row in top..=bottom {
                    let f = (row - top) as f64 / (bottom - top) as f64;
                    stepped += cost_at(row, cols[*c], &switch.at(row, (top, upper), (bottom, lower)));
                    blended += cost_at(row, cols[*c], &lerp(upper, lower, f));
                }
            }
            if stepped < blended { switches.into_iter().map(|(c, s)| (r * width + c, s)).collect() } else { Vec::new() }
        })
        .collect();
    let mut switches: Vec<Option<Switch<N>>> = (0..rows.len() * width).map(|_| None).collect();
    for (at, switch) in switched.into_iter().flatten() {
        switches[at] = Some(switch);
    }
    switches
}

/// A warm start on the initialization `init`: `init` plus the correction a
/// previous solve of the same raster made to its initialization `before`
/// (its joints `q` minus `before`), in the share of each frame that
/// [`carried_share`] gives (B*T*N each).
pub fn warm_start<const N: usize>(layout: FrameMap, init: &[f64], q: &[f64], before: &[f64]) -> Vec<f64> {
    let share = carried_share::<N>(layout, init, q, before);
    let mut q0 = init.to_vec();
    q0.par_chunks_mut(N).zip(q.par_chunks(N)).zip(before.par_chunks(N)).zip(&share).for_each(
        |(((v, old), before), &share)| {
            for ((v, old), before) in v.iter_mut().zip(old).zip(before) {
                *v += share * (old - before);
            }
        },
    );
    q0
}

/// A keyframe cell where no joint's initialization moved by more than this
/// at a corner between the two solves, and no joint's correction varies by
/// more than this over its pixels (radians, or metres for a prismatic
/// joint), is on one smooth branch of the per-frame IK in both: it carries
/// the whole correction (see [`carried_share`]).
pub const CARRY_FULL: f64 = 0.25;
/// A cell where either reaches this switches between branches (the spin
/// about the tool axis, the elbow; 1.5 rad of spin on the sample): it
/// carries none. In between, the share fades linearly.
pub const CARRY_NONE: f64 = BRANCH_SWITCH;

/// Where two keyframes one above the other differ by this in a joint
/// (radians, or metres for a prismatic joint), they are on different
/// branches of the per-frame IK (the spin about the tool axis, the elbow).
pub const BRANCH_SWITCH: f64 = 0.5;

/// How much of a previous solve's correction (its joints `q` minus its
/// initialization `before`) a warm start carries onto the initialization
/// `init` of the same raster, per frame of every trajectory (B*T, 0 to 1).
///
/// A correction belongs to the initialization it corrected, and carries
/// over only where both initializations are one smooth branch of the
/// per-frame IK. Where the keyframe continuation switches between branches
/// (bilinear, a ramp over the cell between two keyframes on different
/// branches) the solution switches sharply, at a row LM chose, so the
/// correction there is a sawtooth of up to half the branches' distance.
/// Carried onto an initialization whose keyframes took the other branch, it
/// leaves an island of the other branch beside the new switch (sample,
/// 5 mm, 5 mm and back: peak jerk 12,362 rad/s^3 against the cold solve's
/// 282); carried onto the same ramp, it keeps the previous pose's switch
/// row (96x76 at 40 Hz, 5 mm: converged 3.4% above the cold solve's cost,
/// peak jerk 729 against 475). LM leaves neither minimum. So a cell where a
/// corner's initialization moved by about a branch's distance
/// ([`CARRY_NONE`]), or moved at all while the correction varies by that
/// much over the cell, starts from the new initialization alone, as a cold
/// solve does: share 0 on the cell, fading to 1 over the cells beside it, 1
/// beyond. Overscan frames take the share of their row's end. A warm start
/// then ends where a cold solve of the same pose does; one of the same pose
/// (the same initialization) starts from the previous solution itself.
pub fn carried_share<const N: usize>(layout: FrameMap, init: &[f64], q: &[f64], before: &[f64]) -> Vec<f64> {
    let t = layout.frames();
    let (rows, cols) = (grid(layout.height), grid(layout.width));
    let cells = |grid: &[usize]| grid.len().saturating_sub(1).max(1);
    let (cell_rows, cell_cols) = (cells(&rows), cells(&cols));
    let bounds = |grid: &[usize], i: usize| (grid[i], grid[(i + 1).min(grid.len() - 1)]);
    let carried = |change: f64| ((CARRY_NONE - change) / (CARRY_NONE - CARRY_FULL)).clamp(0.0, 1.0);
    let mut share = vec![1.0; init.len() / N];
    share.par_chunks_mut(t).enumerate().for_each(|(b, share)| {
        let at = |row: usize, col: usize| (b * t + layout.frame(row, col)) * N;
        // Per cell: the most a corner's initialization moved, and the most
        // the correction varies over the cell's pixels, in any joint.
        let change: Vec<f64> = (0..cell_rows * cell_cols)
            .into_par_iter()
            .map(|cell| {
                let ((r0, r1), (c0, c1)) = (bounds(&rows, cell / cell_cols), bounds(&cols, cell % cell_cols));
                let moved = [(r0, c0), (r0, c1), (r1, c0), (r1, c1)]
                    .iter()
                    .flat_map(|&(r, c)| (0..N).map(move |j| at(r, c) + j))
                    .map(|i| (init[i] - before[i]).abs())
                    .fold(0.0, f64::max);
                let (mut low, mut high) = ([f64::INFINITY; N], [f64::NEG_INFINITY; N]);
                for row in r0..=r1 {
                    for col in c0..=c1 {
                        let i = at(row, col);
                        for j in 0..N {
                            let c = q[i + j] - before[i + j];
                            (low[j], high[j]) = (low[j].min(c), high[j].max(c));
                        }
                    }
                }
                // Where the initialization did not move (a re-solve of the same pose),
                // the previous solution's switch is this pose's own and carries.
                let varies = if moved > 0.0 { (0..N).map(|j| high[j] - low[j]).fold(0.0, f64::max) } else { 0.0 };
                moved.max(varies)
            })
            .collect();
        // Each keyframe: the least share of the cells it is a corner of, so
        // that a switching cell carries nothing once interpolated.
        let near = |i: usize, cells: usize| i.saturating_sub(1)..(i + 1).min(cells);
        let width = cols.len();
        let key: Vec<f64> = (0..rows.len() * width)
            .map(|k| {
                let (r, c) = (k / width, k % width);
                near(r, cell_rows)
                    .flat_map(|r| near(c, cell_cols).map(move |c| r * cell_cols + c))
                    .map(|cell| carried(change[cell]))
                    .fold(1.0, f64::min)
            })
            .collect();
        let per_row = layout.frames_per_row();
        for row in 0..layout.height {
            let (r0, r1, fr) = span(&rows, row);
            // Interpolated as the share left behind, so that cells of whole shares stay exactly 1.
            let lost = |r: usize, c: usize| 1.0 - key[r * width + c];
            for col in 0..layout.width {
                let (c0, c1, fc) = span(&cols, col);
                let left = lost(r0, c0) * ((1.0 - fr) * (1.0 - fc))
                    + lost(r0, c1) * ((1.0 - fr) * fc)
                    + lost(r1, c0) * (fr * (1.0 - fc))
                    + lost(r1, c1) * (fr * fc);
                share[layout.frame(row, col)] = (1.0 - left).clamp(0.0, 1.0);
            }
            let (first, last) = (row * per_row + layout.overscan, row * per_row + layout.overscan + layout.width - 1);
            for kf in 1..=layout.overscan {
                (share[first - kf], share[last + kf]) = (share[first], share[last]);
            }
        }
    });
    share
}

#[cfg(test)]
mod tests {
    use super::*;

    const LAYOUT: FrameMap = FrameMap { width: 64, height: 96, overscan: 3 };

    /// Two joints per frame of LAYOUT: joint 0 from `spin(row, col)`, joint 1 smooth and small.
    fn joints(spin: impl Fn(usize, usize) -> f64) -> Vec<f64> {
        let mut q = vec![f64::NAN; LAYOUT.frames() * 2];
        for row in 0..LAYOUT.height {
            for col in 0..LAYOUT.width {
                let f = LAYOUT.frame(row, col);
                q[2 * f] = spin(row, col);
                q[2 * f + 1] = 0.3 + 1e-3 * row as f64 - 2e-3 * col as f64;
            }
            // Overscan frames are not looked at.
            let per_row = LAYOUT.frames_per_row();
            for f in (row * per_row..(row + 1) * per_row).filter(|&f| !LAYOUT.in_image(f)) {
                q[2 * f] = 9.0;
                q[2 * f + 1] = -9.0;
            }
        }
        q
    }

    /// 0 up to `from`, 1 from `to`, linear between.
    fn ramp(v: usize, from: usize, to: usize) -> f64 {
        ((v as f64 - from as f64) / (to - from) as f64).clamp(0.0, 1.0)
    }

    /// Keyframes of LAYOUT's grid with joint 0 from `spin(keyframe row, keyframe column)`.
    fn keys(spin: impl Fn(usize, usize) -> f64) -> (Vec<usize>, Vec<usize>, Vec<SVector<f64, 2>>) {
        let (rows, cols) = (grid(LAYOUT.height), grid(LAYOUT.width));
        let key = (0..rows.len() * cols.len())
            .map(|k| SVector::<f64, 2>::new(spin(k / cols.len(), k % cols.len()), 0.3))
            .collect();
        (rows, cols, key)
    }

    #[test]
    fn a_branch_switch_steps_between_rows_that_join_where_the_branches_agree() {
        // The spin at keyframe columns 0 and 1 (pixels 0 and 16) is +0.6 down
        // to keyframe row 2 (pixel row 32) and -1.0 from row 3 (pixel 48) on;
        // further right both branches are near 0.
        let (rows, cols, key) = keys(|r, c| {
            if c >= 2 {
                0.01 * r as f64
            } else if r <= 2 {
                0.6
            } else {
                -1.0
            }
        });
        // The per-frame IK continues a branch: it returns its start, marked by the row.
        let solve_at =
            |row: usize, _col: usize, from: SVector<f64, 2>| from + nalgebra::Vector2::new(0.0, 1e-3 * row as f64);
        // Per frame, the spin costs its distance from the nearest branch.
        let cost_at = |_row: usize, _col: usize, q: &SVector<f64, 2>| (q[0] - 0.6).abs().min((q[0] + 1.0).abs());
        let switches = branch_switches(LAYOUT, &rows, &cols, &key, solve_at, cost_at);
        for (k, switch) in switches.iter().enumerate() {
            let (r, c) = (k / cols.len(), k % cols.len());
            match switch {
                Some(s) => {
                    assert!(r == 2 && c < 2, "keyframe row {r}, column {c}");
                    // Row 40 is the middle, and even rows end on the right, where the branches agree.
                    assert_eq!(s.last, 40);
                    assert_eq!(s.above, nalgebra::Vector2::new(0.6, 0.3 + 0.040));
                    assert_eq!(s.below, nalgebra::Vector2::new(-1.0, 0.3 + 0.041));
                }
                None => assert!(!(r == 2 && c < 2), "keyframe row {r}, column {c} should switch"),
            }
        }
        // Where the frames between favour the blend (e.g. an obstacle on both branches), it stays linear.
        let between = |_row: usize, _col: usize, q: &SVector<f64, 2>| (q[0] + 0.2).abs();
        assert!(branch_switches(LAYOUT, &rows, &cols, &key, solve_at, between).iter().all(Option::is_none));
        // Where the branches differ at both row ends, no join is smooth: linear.
        let (rows, cols, key) = keys(|r, _| if r <= 2 { 0.6 } else { -1.0 });
        assert!(branch_switches(LAYOUT, &rows, &cols, &key, solve_at, cost_at).iter().all(Option::is_none));
        // An odd row joins the next on the left: with the branches apart on the right, the switch row is odd.
        let width = grid(LAYOUT.width).len();
        let (rows, cols, key) = keys(|r, c| {
            if c + 2 < width {
                0.01 * r as f64
            } else if r <= 2 {
                0.6
            } else {
                -1.0
            }
        });
        let lasts: Vec<usize> =
            branch_switches(LAYOUT, &rows, &cols, &key, solve_at, cost_at).iter().flatten().map(|s| s.last).collect();
        assert!(!lasts.is_empty() && lasts.iter().all(|&last| last % 2 == 1 && last.abs_diff(40) == 1), "{lasts:?}");
    }

    #[test]
    fn a_smooth_change_carries_the_whole_correction_exactly() {
        let before = joints(|row, col| 0.4 + 2e-3 * row as f64 + 1e-3 * col as f64);
        let init = joints(|row, col| 0.45 + 2.1e-3 * row as f64 + 1e-3 * col as f64);
        // LM's correction: up to 0.1 rad, smooth.
        let q: Vec<f64> = before.iter().enumerate().map(|(i, b)| b + 0.1 * ((i / 2) as f64 * 1e-3).sin()).collect();
        let share = carried_share::<2>(LAYOUT, &init, &q, &before);
        assert_eq!(share.len(), LAYOUT.frames());
        assert!(share.iter().all(|&s| s == 1.0));
    }

    #[test]
    fn cells_of_a_branch_switch_carry_nothing() {
        // The spin switches by 1.5 rad near the left edge (columns up to 16,
        // fading out by column 32): the previous initialization by a ramp
        // between keyframe rows 32 and 48, the previous solution sharply at
        // row 40; the new initialization's keyframes at row 48 took the
        // other branch, so its ramp lies between rows 48 and 64.
        let edge = |col: usize| 1.0 - ramp(col, 16, 32);
        let before = joints(|row, col| 0.5 - 1.5 * ramp(row, 32, 48) * edge(col));
        let q = joints(|row, col| 0.5 - 1.5 * f64::from(u8::from(row >= 40)) * edge(col) + 0.01);
        let init = joints(|row, col| 0.52 - 1.5 * ramp(row, 48, 64) * edge(col));
        let share = carried_share::<2>(LAYOUT, &init, &q, &before);
        let at = |row: usize, col: usize| share[LAYOUT.frame(row, col)];
        // The cells with the switch or a corner that took the other branch
        // (rows 32 to 64, columns up to 32) carry nothing ...
        for (row, col) in [(32, 0), (40, 0), (40, 31), (47, 8), (48, 20), (56, 0), (64, 32)] {
            assert_eq!(at(row, col), 0.0, "row {row}, column {col}");
        }
        // ... the cells beside them fade ...
        assert!((at(24, 0) - 0.5).abs() < 1e-12 && (at(72, 8) - 0.5).abs() < 1e-12);
        assert!((at(40, 40) - 0.5).abs() < 1e-12 && (at(24, 40) - 0.75).abs() < 1e-12);
        // ... and the rest keeps the whole correction, overscan as its row's end.
        for (row, col) in [(0, 0), (16, 8), (80, 0), (95, 30), (40, 48), (40, 63)] {
            assert_eq!(at(row, col), 1.0, "row {row}, column {col}");
        }
        let per_row = LAYOUT.frames_per_row();
        for row in [24, 40, 90] {
            assert_eq!(share[row * per_row], at(row, if row % 2 == 0 { 0 } else { 63 }));
            assert_eq!(share[(row + 1) * per_row - 1], at(row, if row % 2 == 0 { 63 } else { 0 }));
        }
        // A re-solve of the same pose starts from the previous solution itself, switch and all.
        assert!(carried_share::<2>(LAYOUT, &before, &q, &before).iter().all(|&s| s == 1.0));
        // So the start holds no sawtooth: no step of the spin between neighbouring rows beyond the ramp's.
        let start: Vec<f64> = (0..init.len()).map(|i| init[i] + share[i / 2] * (q[i] - before[i])).collect();
        for row in 0..LAYOUT.height - 1 {
            for col in 0..LAYOUT.width {
                let step = start[2 * LAYOUT.frame(row + 1, col)] - start[2 * LAYOUT.frame(row, col)];
                assert!(step.abs() < 0.1, "row {row}, column {col}: {step}");
            }
        }
    }
}
