//! `cargo bench --bench plan`: planning (load, ray cast, reach check) and
//! writing the plan outputs on the sample, per raster size; median of 5.

use std::time::Instant;

use engrave::pipeline::{Plan, PlanSettings};
use engrave::progress::Silent;
use engrave::report::OutputSet;

fn main() {
    let sizes = ["288x228", "576x456", "1152x912"];
    println!("{:>10} {:>10} {:>12} {:>12} {:>12}", "raster", "frames", "plan_ms", "write_ms", "Mframes/s");
    for size in sizes {
        let settings = PlanSettings { raster: Some(size.parse().expect("valid raster")), ..PlanSettings::sample() };
        let dir = tempfile::tempdir().expect("temp dir");
        let mut runs = Vec::new();
        let mut frames = 0;
        for _ in 0..5 {
            let start = Instant::now();
            let mut plan = Plan::new(settings.clone(), &Silent).expect("sample plans");
            let planned = start.elapsed().as_secs_f64();
            let mut out = OutputSet::new(dir.path()).expect("output dir");
            plan.stage_outputs(&mut out).expect("outputs stage");
            out.commit().expect("outputs commit");
            runs.push((planned, start.elapsed().as_secs_f64() - planned));
            frames = plan.frames();
        }
        runs.sort_by(|a, b| (a.0 + a.1).total_cmp(&(b.0 + b.1)));
        let (plan_s, write_s) = runs[runs.len() / 2];
        println!(
            "{size:>10} {frames:>10} {:>12.1} {:>12.1} {:>12.2}",
            plan_s * 1e3,
            write_s * 1e3,
            frames as f64 / (plan_s + write_s) / 1e6
        );
    }
}
