//! Image -> serpentine frames, on tiny rasters where every frame is known.

use std::path::Path;

use engrave::part::{Mesh, Pose, Surface};
use engrave::progress::Silent;
use engrave::toolpath::{
    FrameKind, ImageSize, OffPartPolicy, Placement, PlacementSpec, PowerRange, ProcessImage, Raster, Toolpath,
    ToolpathError, ToolpathSpec,
};
use nalgebra::{Point3, Vector3};

/// A flat 0.4 m x 0.3 m plate at z = 0, as two triangles (or one, half the plate).
fn plate(both_halves: bool) -> Surface {
    let vertices = vec![
        Point3::new(-0.2, -0.15, 0.0),
        Point3::new(0.2, -0.15, 0.0),
        Point3::new(0.2, 0.15, 0.0),
        Point3::new(-0.2, 0.15, 0.0),
    ];
    let mut triangles = vec![[0, 1, 2]];
    if both_halves {
        triangles.push([0, 2, 3]);
    }
    let mesh = Mesh::new(vertices, triangles, None).unwrap();
    Surface::new(mesh, &Pose::IDENTITY, Path::new("plate")).unwrap()
}

/// `image` over the whole footprint of `surface`, as by default.
fn plan(image: &ProcessImage, surface: &Surface, spec: ToolpathSpec) -> Result<Toolpath, ToolpathError> {
    let placement = Placement::new(&PlacementSpec::default(), &surface.footprint(), image.raster);
    Toolpath::plan(image, surface, &placement, spec, &Silent)
}

/// A 4x3 image whose luminance encodes the pixel index.
fn image(power: PowerRange) -> ProcessImage {
    let luma = image::ImageBuffer::from_fn(4, 3, |c, r| image::Luma([(r * 4 + c) as f32 / 11.0]));
    ProcessImage::from_luma(&luma, power, false)
}

#[test]
fn serpentine_order_and_overscan_layout() {
    let spec = ToolpathSpec { overscan: 2, dt: 0.01, ..ToolpathSpec::default() };
    let path = plan(&image(PowerRange::default()), &plate(true), spec).unwrap();
    assert_eq!(path.len(), 3 * (4 + 2 * 2));
    assert_eq!(path.map.frames_per_row(), 8);
    let (rows, cols): (Vec<u32>, Vec<i64>) = (0..path.len()).map(|f| path.map.cell(f)).unzip();
    let expected_cols: Vec<i64> =
        [vec![-2, -1, 0, 1, 2, 3, 4, 5], vec![5, 4, 3, 2, 1, 0, -1, -2], vec![-2, -1, 0, 1, 2, 3, 4, 5]].concat();
    assert_eq!(cols, expected_cols);
    assert_eq!(rows, [[0u32; 8], [1; 8], [2; 8]].concat());
    for i in 0..path.len() {
        let (row, col) = (rows[i] as f64, cols[i] as f64);
        // Pixel centres, and overscan continuing each row at the pixel pitch.
        let expected = Point3::new(-0.2 + (col + 0.5) * 0.1, 0.15 - (row + 0.5) * 0.1, 0.0);
        assert!((path.position[i] - expected).norm() < 1e-12, "frame {i}");
        assert!((path.axis[i] - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12, "inward normal");
        assert!((path.time(i) - i as f64 * 0.01).abs() < 1e-15);
        let inside = (0.0..4.0).contains(&col);
        assert_eq!(path.map.kind(i) == FrameKind::Pixel, inside, "frame {i}");
        if inside {
            let darkness = 1.0 - (row * 4.0 + col) / 11.0;
            assert!((path.power[i] - darkness).abs() < 1e-6, "frame {i}");
        } else {
            assert_eq!(path.power[i], 0.0, "overscan carries no power");
        }
    }
}

#[test]
fn power_range_and_inversion() {
    let power: PowerRange = "0.2,0.8".parse().unwrap();
    let img = image(power);
    assert!((img.value(0, 0) - 0.8).abs() < 1e-6, "black pixel gets max power");
    assert!((img.value(2, 3) - 0.2).abs() < 1e-6, "white pixel gets min power");
    let luma = image::ImageBuffer::from_pixel(2, 2, image::Luma([0.25f32]));
    let inverted = ProcessImage::from_luma(&luma, PowerRange::default(), true);
    assert!((inverted.value(1, 1) - 0.25).abs() < 1e-6);
    assert!("0.9,0.1".parse::<PowerRange>().is_err());
    assert!("2,3".parse::<PowerRange>().is_err());
    assert!("12x0".parse::<Raster>().is_err());
    assert!("12 by 3".parse::<Raster>().is_err());
    assert_eq!("64x48".parse::<Raster>().unwrap(), Raster { width: 64, height: 48 });
}

#[test]
fn rays_that_miss_the_part_are_counted_and_named() {
    let err = plan(&image(PowerRange::default()), &plate(false), ToolpathSpec::default()).unwrap_err();
    let ToolpathError::OffPart(off) = &err else {
        panic!("expected an off-part error, got {err}");
    };
    let (count, total, row, col) = (off.count, off.total, off.row, off.col);
    assert_eq!(total, 12);
    // The missing half is the upper-left triangle: pixel centres with y > 0.75 x.
    let misses = (0..3)
        .flat_map(|r| (0..4).map(move |c| (r, c)))
        .filter(|&(r, c)| {
            let (x, y) = (-0.2 + (c as f64 + 0.5) * 0.1, 0.15 - (r as f64 + 0.5) * 0.1);
            y > 0.75 * x
        })
        .count();
    assert_eq!(count, misses);
    assert_eq!((row, col), (0, 0));
    assert!(err.to_string().contains(&format!("{count} of 12 image pixels miss the part")), "{err}");
    // The missing pixels' box, in mm of the part frame, and the view of them.
    let [x0, _, _, y1] = off.missing_mm;
    assert!((x0 + 150.0).abs() < 1e-9 && (y1 - 100.0).abs() < 1e-9, "{:?}", off.missing_mm);
    assert_eq!(off.view.missing.len(), count);
    assert!(off.view.on_part.iter().any(|&on| on) && off.view.on_part.iter().any(|&on| !on));
    // The image's centre is on the cut: no size fits around it.
    assert!(err.to_string().contains("no size of the image fits around its centre (0.0, 0.0) mm"), "{err}");
    // Moved into the remaining half, a smaller image fits there.
    let spec = PlacementSpec { center_mm: Some([100.0, -60.0]), ..PlacementSpec::default() };
    let img = image(PowerRange::default());
    let placement = Placement::new(&spec, &plate(false).footprint(), img.raster);
    let err = Toolpath::plan(&img, &plate(false), &placement, ToolpathSpec::default(), &Silent).unwrap_err();
    let message = err.to_string();
    let suggested = message.split("image.size = [").nth(1).and_then(|rest| rest.split(']').next()).expect(&message);
    let [w, h]: [f64; 2] = suggested.split(", ").map(|v| v.parse().unwrap()).collect::<Vec<_>>().try_into().unwrap();
    // The suggested size plans.
    let size = Some(ImageSize { width_mm: Some(w), height_mm: Some(h) });
    let placement = Placement::new(&PlacementSpec { size, ..spec }, &plate(false).footprint(), img.raster);
    Toolpath::plan(&img, &plate(false), &placement, ToolpathSpec::default(), &Silent).expect(&message);
}

#[test]
fn single_column_rows_still_get_overscan_along_the_row() {
    let luma = image::ImageBuffer::from_pixel(1, 2, image::Luma([0.0f32]));
    let img = ProcessImage::from_luma(&luma, PowerRange::default(), false);
    let path = plan(&img, &plate(true), ToolpathSpec { overscan: 1, dt: 0.01, ..ToolpathSpec::default() }).unwrap();
    let cols: Vec<i64> = (0..path.len()).map(|f| path.map.cell(f).1).collect();
    assert_eq!(cols, [-1, 0, 1, 1, 0, -1]);
    assert!((path.position[0].x - (-0.4 - 0.0)).abs() < 1e-12, "{}", path.position[0]);
}

#[test]
fn white_pixels_may_lie_off_the_part_and_follow_the_smooth_surface() {
    // All white: power 0 everywhere; half the plate is missing.
    let luma = image::ImageBuffer::from_pixel(4, 3, image::Luma([1.0f32]));
    let white = ProcessImage::from_luma(&luma, PowerRange::default(), false);
    let (smooth, _) = cut_grid_plate().with_fit().unwrap();
    let allow = ToolpathSpec { off_part: OffPartPolicy::White, ..ToolpathSpec::default() };
    let path = plan(&white, &smooth, allow).unwrap();
    assert_eq!(path.len(), 12);
    assert!(path.position.iter().all(|p| p.z.abs() < 1e-9) && path.axis.iter().all(|a| (a.z + 1.0).abs() < 1e-9));
    // Without the policy, or without a smooth surface to follow, they are still an error.
    assert!(matches!(plan(&white, &smooth, ToolpathSpec::default()), Err(ToolpathError::OffPart(_))));
    assert!(matches!(plan(&white, &cut_grid_plate(), allow), Err(ToolpathError::OffPart(_))));
    // A powered pixel off the part is an error whatever the policy.
    assert!(matches!(plan(&image(PowerRange::default()), &smooth, allow), Err(ToolpathError::OffPart(_))));
}

/// The plate of `plate`, meshed 8 x 6, with the triangles above y = 0.75 x cut away.
fn cut_grid_plate() -> Surface {
    let (nx, ny) = (8, 6);
    let vertices: Vec<Point3<f64>> = (0..=ny)
        .flat_map(|j| {
            (0..=nx)
                .map(move |i| Point3::new(-0.2 + 0.4 * i as f64 / nx as f64, -0.15 + 0.3 * j as f64 / ny as f64, 0.0))
        })
        .collect();
    let index = |i: usize, j: usize| (j * (nx + 1) + i) as u32;
    let mut triangles = Vec::new();
    for j in 0..ny {
        for i in 0..nx {
            for t in [
                [index(i, j), index(i + 1, j), index(i + 1, j + 1)],
                [index(i, j), index(i + 1, j + 1), index(i, j + 1)],
            ] {
                let c = t.iter().fold(Vector3::zeros(), |s, &v| s + vertices[v as usize].coords) / 3.0;
                if c.y <= 0.75 * c.x {
                    triangles.push(t);
                }
            }
        }
    }
    let mesh = Mesh::new(vertices, triangles, None).unwrap();
    Surface::new(mesh, &Pose::IDENTITY, Path::new("cut plate")).unwrap()
}
