//! A warm re-solve ends where a cold solve of the same pose does, also where
//! the initialization switches between branches of the per-frame IK.
//!
//! On the sample part the keyframe continuation switches the spin about the
//! tool axis (joint 7, about 1.5 rad) between two keyframe rows near the left
//! edge, and the switch moves with the part. At 96x76 (40 Hz, overscan 8) a
//! 5 mm move keeps the switch between the same keyframes and a second one
//! moves it to the next keyframe row. Carrying the previous solve's whole
//! correction (the previous solution minus its initialization) kept the old
//! switch, or, once the keyframes switched, added an island of the other
//! branch: LM, run to convergence, ended 3.4% and 6.2% above the cold
//! solve's cost, with peak jerk 729 against 475 rad/s^3 after the first
//! move and 870 against 819 after the second (at the sample's 1152x912,
//! 5 mm, 5 mm and back, 12,362 against 282).

use engrave::config::JobFile;
use engrave::pipeline::{Change, Session, SolveRecord, SolveSettings};
use engrave::progress::Silent;
use engrave::solve::DeviceChoice;

fn job() -> JobFile {
    let mut job = JobFile::default();
    job.image.raster = Some("96x76".parse().unwrap());
    job.path.overscan = 8;
    job.path.rate = 40.0;
    job.solver.device = DeviceChoice::Cpu;
    // To convergence, so that warm and cold compare their minima, not where the tolerance stopped them.
    job.solver.iterations = 400;
    job.solver.tolerance = 1e-8;
    job
}

fn assert_same_minimum(move_number: usize, warm: &SolveRecord, cold: &SolveRecord) {
    let what = format!(
        "move {move_number}: warm {} iterations, cost {:.7}, peak jerk {:.1}, pos max {:.3e} mm; \
         cold {} iterations, cost {:.7}, peak jerk {:.1}, pos max {:.3e} mm",
        warm.iterations,
        warm.final_cost,
        warm.metrics.all.qddd_max,
        warm.metrics.image.pos_err_mm.max,
        cold.iterations,
        cold.final_cost,
        cold.metrics.all.qddd_max,
        cold.metrics.image.pos_err_mm.max
    );
    assert!(warm.warm && !cold.warm, "{what}");
    assert!((warm.final_cost - cold.final_cost).abs() <= 1e-5 * cold.final_cost, "{what}");
    let (w, c) = (&warm.metrics, &cold.metrics);
    assert!((w.all.qddd_max - c.all.qddd_max).abs() <= 0.01 * c.all.qddd_max, "{what}");
    assert!((w.image.pos_err_mm.max - c.image.pos_err_mm.max).abs() <= 0.01 * c.image.pos_err_mm.max + 1e-5, "{what}");
    // The correction carried elsewhere still saves iterations.
    assert!(warm.iterations < cold.iterations, "{what}");
}

// Five solves to convergence: about 15 s with --release, 6.5 min unoptimized (as CI runs it).
#[test]
fn a_warm_re_solve_across_a_branch_switch_ends_where_a_cold_one_does() {
    let job = job();
    let settings = SolveSettings::of(&job).unwrap();
    let mut session = Session::start(job, settings, &Silent).unwrap();
    for move_number in 1..=2 {
        let warm = session.change(&Change::Move([5.0, 0.0, 0.0]), &Silent).unwrap().clone();
        let cold = session.resolve(true, &Silent).unwrap().clone();
        assert_same_minimum(move_number, &warm, &cold);
    }
}
