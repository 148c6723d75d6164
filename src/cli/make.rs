//! `engrave make-dome` and `make-images`: the sample's mesh and pictures.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;

use engrave::ErrorKind;
use engrave::part::Dome;
use engrave::report::OutputSet;
use engrave::toolpath::Raster;

use super::Failure;

#[derive(Args)]
pub struct DomeArgs {
    /// Output directory for dome.obj and dome.stl
    #[arg(long, value_name = "DIR", default_value = "parts/workpieces")]
    pub out: PathBuf,
    /// Radius of curvature in metres
    #[arg(long, value_name = "M", default_value_t = 0.6)]
    pub radius: f64,
    /// Footprint WIDTHxDEPTH in metres
    #[arg(long, value_name = "WxD", default_value = "0.40x0.32")]
    pub size: String,
    /// Mesh resolution: quads along the width and the depth (two triangles each)
    #[arg(long, value_name = "NXxNY", default_value = "80x64")]
    pub cells: Raster,
}

#[derive(Args)]
pub struct ImagesArgs {
    /// Output directory
    #[arg(long, value_name = "DIR", default_value = "parts/images")]
    pub out: PathBuf,
}

pub fn make_dome(args: DomeArgs) -> Result<ExitCode, Failure> {
    let (width, depth) = args
        .size
        .split_once(['x', 'X'])
        .and_then(|(w, d)| Some((w.trim().parse::<f64>().ok()?, d.trim().parse::<f64>().ok()?)))
        .ok_or_else(|| {
            Failure::usage(format!("--size '{}' is not WIDTHxDEPTH in metres (e.g. 0.40x0.32)", args.size))
        })?;
    let dome = Dome {
        radius: args.radius,
        width,
        depth,
        cells_x: args.cells.width as usize,
        cells_y: args.cells.height as usize,
    };
    let mesh = dome.mesh().map_err(|e| Failure::new(ErrorKind::Usage, e))?;
    let mut out = OutputSet::new(&args.out)?;
    out.stage("dome.obj", |w| mesh.write_obj(w))?;
    out.stage("dome.stl", |w| mesh.write_stl(w))?;
    for path in out.commit()? {
        println!("wrote {} ({} triangles)", path.display(), mesh.triangles.len());
    }
    Ok(ExitCode::SUCCESS)
}

pub fn make_images(args: ImagesArgs) -> Result<ExitCode, Failure> {
    let mut out = OutputSet::new(&args.out)?;
    let images = [
        ("engrave-sample.png", engrave::sample::engraving_sample(1152, 912)),
        ("calibration.png", engrave::sample::calibration_chart(576, 456)),
    ];
    for (name, img) in &images {
        out.stage(name, |w| engrave::report::write_png(img, w))?;
    }
    for path in out.commit()? {
        println!("wrote {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}
