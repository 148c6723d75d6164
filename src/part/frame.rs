//! The part frame: a mesh as CAD writes it (millimetres, any up axis, far
//! from its own origin) turned into the frame the rest of engrave works in
//! (metres, up axis +z, origin where the user said), before the pose.

use nalgebra::{Point3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use super::Mesh;
use super::mesh::bounds;

/// Where the part frame's origin sits on the mesh.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PartOrigin {
    /// The mesh's own origin.
    #[default]
    Mesh,
    /// The centre of the mesh's bounding box.
    Center,
    /// The centre of the bounding box's lower face (along the up axis).
    BottomCenter,
}

/// The length unit of the mesh file's coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Units {
    #[default]
    M,
    Mm,
    In,
}

impl Units {
    pub fn metres(self) -> f64 {
        match self {
            Self::M => 1.0,
            Self::Mm => 1e-3,
            Self::In => 0.0254,
        }
    }
}

/// The mesh axis that points up, away from the surface to engrave.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum UpAxis {
    #[serde(rename = "+x")]
    PlusX,
    #[serde(rename = "-x")]
    MinusX,
    #[serde(rename = "+y")]
    PlusY,
    #[serde(rename = "-y")]
    MinusY,
    #[default]
    #[serde(rename = "+z")]
    PlusZ,
    #[serde(rename = "-z")]
    MinusZ,
}

impl UpAxis {
    /// The turn that takes this mesh axis to +z.
    fn rotation(self) -> Rotation3<f64> {
        use std::f64::consts::{FRAC_PI_2, PI};
        match self {
            Self::PlusZ => Rotation3::identity(),
            Self::MinusZ => Rotation3::from_axis_angle(&Vector3::x_axis(), PI),
            Self::PlusY => Rotation3::from_axis_angle(&Vector3::x_axis(), FRAC_PI_2),
            Self::MinusY => Rotation3::from_axis_angle(&Vector3::x_axis(), -FRAC_PI_2),
            Self::PlusX => Rotation3::from_axis_angle(&Vector3::y_axis(), -FRAC_PI_2),
            Self::MinusX => Rotation3::from_axis_angle(&Vector3::y_axis(), FRAC_PI_2),
        }
    }
}

/// How a mesh file's coordinates become the part frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct PartFrame {
    pub origin: PartOrigin,
    pub units: Units,
    pub up: UpAxis,
}

/// What [`PartFrame::apply`] did, for `plan` to print.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PartFrameReport {
    /// The mesh's bounding box in the file's own coordinates and units.
    pub file_min: [f64; 3],
    pub file_max: [f64; 3],
    /// The part frame's origin in the file's coordinates and units.
    pub origin_in_file: [f64; 3],
    /// The bounding box in the part frame, metres.
    pub part_min: [f64; 3],
    pub part_max: [f64; 3],
}

impl PartFrame {
    /// The mesh in the part frame: scaled to metres, turned so that `up` is
    /// +z, and moved so that the chosen origin is at (0, 0, 0).
    pub fn apply(&self, mesh: Mesh) -> (Mesh, PartFrameReport) {
        let (file_min, file_max) = mesh.bounds();
        let turn = self.up.rotation();
        let scale = self.units.metres();
        let turned: Vec<Point3<f64>> = mesh.vertices.iter().map(|v| turn * (v * scale)).collect();
        let (lo, hi) = bounds(&turned);
        let origin = match self.origin {
            PartOrigin::Mesh => Point3::origin(),
            PartOrigin::Center => nalgebra::center(&lo, &hi),
            PartOrigin::BottomCenter => Point3::new(0.5 * (lo.x + hi.x), 0.5 * (lo.y + hi.y), lo.z),
        };
        let shift = origin.coords;
        let vertices: Vec<Point3<f64>> = turned.into_iter().map(|v| v - shift).collect();
        let normals = mesh.normals.iter().map(|n| turn * n).collect();
        let origin_in_file = turn.inverse() * origin / scale;
        let report = PartFrameReport {
            file_min: file_min.into(),
            file_max: file_max.into(),
            origin_in_file: origin_in_file.into(),
            part_min: (lo - shift).into(),
            part_max: (hi - shift).into(),
        };
        // A rigid turn, a positive scale and a shift keep every triangle and normal valid.
        (Mesh { vertices, triangles: mesh.triangles, normals }, report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wedge() -> Mesh {
        // One triangle in millimetres, facing +y, far from the origin.
        let vertices = vec![
            Point3::new(1000.0, 2000.0, 3000.0),
            Point3::new(1000.0, 2000.0, 3100.0),
            Point3::new(1200.0, 2000.0, 3000.0),
        ];
        Mesh::new(vertices, vec![[0, 1, 2]], None).unwrap()
    }

    #[test]
    fn millimetres_up_y_centred_become_metres_up_z_about_the_origin() {
        let frame = PartFrame { origin: PartOrigin::Center, units: Units::Mm, up: UpAxis::PlusY };
        let (mesh, report) = frame.apply(wedge());
        assert_eq!(report.file_min, [1000.0, 2000.0, 3000.0]);
        let (lo, hi) = mesh.bounds();
        assert!((lo.coords + hi.coords).norm() < 1e-12, "centred: {lo} {hi}");
        assert!(((hi - lo) - Vector3::new(0.2, 0.1, 0.0)).norm() < 1e-12, "{lo} {hi}");
        // The face pointed along the file's +y: now it points up.
        assert!((mesh.normals[0] - Vector3::z()).norm() < 1e-12, "{}", mesh.normals[0]);
        let o = report.origin_in_file;
        assert!((o[0] - 1100.0).abs() < 1e-9 && (o[1] - 2000.0).abs() < 1e-9 && (o[2] - 3050.0).abs() < 1e-9, "{o:?}");
    }

    #[test]
    fn bottom_centre_puts_the_lowest_point_at_zero_and_mesh_keeps_the_file_origin() {
        let frame = PartFrame { origin: PartOrigin::BottomCenter, units: Units::Mm, up: UpAxis::PlusZ };
        let (mesh, _) = frame.apply(wedge());
        let (lo, hi) = mesh.bounds();
        assert!(lo.z.abs() < 1e-12 && (lo.x + hi.x).abs() < 1e-12 && (hi.z - 0.1).abs() < 1e-12);
        let (same, report) = PartFrame::default().apply(wedge());
        assert_eq!(same.vertices, wedge().vertices);
        assert_eq!(report.origin_in_file, [0.0; 3]);
        for up in [UpAxis::PlusX, UpAxis::MinusX, UpAxis::PlusY, UpAxis::MinusY, UpAxis::PlusZ, UpAxis::MinusZ] {
            let axis = match up {
                UpAxis::PlusX => Vector3::x(),
                UpAxis::MinusX => -Vector3::x(),
                UpAxis::PlusY => Vector3::y(),
                UpAxis::MinusY => -Vector3::y(),
                UpAxis::PlusZ => Vector3::z(),
                UpAxis::MinusZ => -Vector3::z(),
            };
            assert!((up.rotation() * axis - Vector3::z()).norm() < 1e-12, "{up:?}");
        }
        assert!((Units::In.metres() - 0.0254).abs() < 1e-15);
    }
}
