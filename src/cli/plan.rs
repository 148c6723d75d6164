//! `engrave plan`: the toolpath's targets and the files that describe them.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::{ArgMatches, Args};

use engrave::config::SAMPLE_OUTPUT_DIR;
use engrave::pipeline::{Plan, PlanError, PlanSettings};
use engrave::progress::Progress;

use super::Failure;
use super::args::{Flags, JobArgs, JobSource, TableArgs, job_folder, value};
use super::bars::Bars;

#[derive(Args)]
pub struct PlanArgs {
    #[command(flatten)]
    pub source: JobSource,
    #[command(flatten)]
    pub job: JobArgs,
    #[command(flatten)]
    pub tables: TableArgs,
    /// Output directory (created if missing; files are replaced atomically)
    #[arg(long, value_name = "DIR", default_value = SAMPLE_OUTPUT_DIR)]
    pub out: PathBuf,
    /// No progress bars or summary
    #[arg(long, short)]
    pub quiet: bool,
}

pub fn plan(args: PlanArgs, given: &ArgMatches) -> Result<ExitCode, Failure> {
    let start = Instant::now();
    let job = args.source.job(given, |f: &mut Flags| {
        args.job.apply(f)?;
        args.tables.apply(f)?;
        Ok(f.set("out", value(&args.out))?)
    })?;
    let mut out = job_folder(&job, "plan", &job.output.dir, &args.source.inputs())?;
    let progress = Bars::new(args.quiet);
    let mut plan = Plan::new_in(PlanSettings::of(&job)?, &job.output.dir, &progress)?;
    progress.spinner("writing the targets, toolpath.png and plan.json");
    plan.stage_outputs(&mut out, job.output.csv_tables)?;
    let written = out.commit().map_err(PlanError::from)?;
    progress.finish();
    if !args.quiet {
        let s = plan.summary();
        println!(
            "planned {} frames ({} raster, overscan {}, {:.1} h at {:.0} Hz) in {:.2} s",
            s.frames,
            s.raster,
            s.overscan,
            s.duration_s / 3600.0,
            1.0 / s.dt,
            start.elapsed().as_secs_f64()
        );
        let f = &s.part_frame;
        let mm = |v: [f64; 3]| v.map(|c| format!("{:.1}", c * 1e3)).join(", ");
        println!(
            "part: box ({}) .. ({}) in the file's units, origin at ({}) there; in the part frame ({}) .. ({}) mm",
            f.file_min.map(|c| format!("{c:.4}")).join(", "),
            f.file_max.map(|c| format!("{c:.4}")).join(", "),
            f.origin_in_file.map(|c| format!("{c:.4}")).join(", "),
            mm(f.part_min),
            mm(f.part_max)
        );
        match &s.fit {
            Some(fit) => println!(
                "surface: smooth, {}x{} knot spans, {:.4} mm from the mesh at most ({:.4} mm RMS)",
                fit.spans[0], fit.spans[1], fit.max_mm, fit.rms_mm
            ),
            None => println!("surface: the mesh's triangles"),
        }
        if let Some(st) = &s.stretch {
            println!(
                "image: {:.1} x {:.1} mm, pixels stretched up to {:.3}x by the slope (row {}, column {}, {})",
                s.placement.width_m * 1e3,
                s.placement.height_m * 1e3,
                st.factor,
                st.row,
                st.column,
                st.direction
            );
        }
        for path in written {
            println!("  {}", path.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}
