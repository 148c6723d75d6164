//! The planned targets as a (T, 11) float64 table: NPY for programs, CSV for people.

use std::io::Write;

use rayon::prelude::*;

use crate::toolpath::Toolpath;

pub const TARGET_COLUMNS: [&str; 11] = ["px", "py", "pz", "ax", "ay", "az", "power", "in_image", "row", "col", "t"];

/// Integer-valued columns, written without a decimal point in CSV.
const INTEGER_COLUMNS: [bool; 11] = [false, false, false, false, false, false, false, true, true, true, false];

fn row_of(path: &Toolpath, i: usize) -> [f64; 11] {
    let (p, a) = (path.position[i], path.axis[i]);
    let (row, col) = path.map.cell(i);
    [
        p.x,
        p.y,
        p.z,
        a.x,
        a.y,
        a.z,
        path.power[i],
        path.map.in_image(i) as u8 as f64,
        row as f64,
        col as f64,
        path.time(i),
    ]
}

/// The table, row-major.
pub fn target_rows(path: &Toolpath) -> Vec<f64> {
    let mut rows = vec![0.0; path.len() * 11];
    rows.par_chunks_mut(11).enumerate().for_each(|(i, row)| row.copy_from_slice(&row_of(path, i)));
    rows
}

/// Writes the table as CSV with a header line; rows are formatted in
/// parallel chunks.
pub fn write_csv(out: &mut dyn Write, rows: &[f64]) -> std::io::Result<()> {
    writeln!(out, "{}", TARGET_COLUMNS.join(","))?;
    write_lines(out, rows.len() / 11, |i, text| {
        let mut float = ryu::Buffer::new();
        for (j, &v) in rows[i * 11..(i + 1) * 11].iter().enumerate() {
            if j > 0 {
                text.push(',');
            }
            if INTEGER_COLUMNS[j] {
                text.push_str(itoa::Buffer::new().format(v as i64));
            } else {
                text.push_str(float.format(v));
            }
        }
    })
}

/// Writes `rows` lines, each formatted by `line` (without its newline), in
/// parallel chunks but in order, holding only a few chunks of text at once.
pub(crate) fn write_lines(
    out: &mut dyn Write,
    rows: usize,
    line: impl Fn(usize, &mut String) + Sync,
) -> std::io::Result<()> {
    const CHUNK: usize = 1 << 14;
    const BATCH: usize = 8;
    let chunks = rows.div_ceil(CHUNK);
    for first in (0..chunks).step_by(BATCH) {
        let texts: Vec<String> = (first..(first + BATCH).min(chunks))
            .into_par_iter()
            .map(|c| {
                let mut text = String::with_capacity(CHUNK * 64);
                for i in c * CHUNK..((c + 1) * CHUNK).min(rows) {
                    line(i, &mut text);
                    text.push('\n');
                }
                text
            })
            .collect();
        for text in texts {
            out.write_all(text.as_bytes())?;
        }
    }
    Ok(())
}

/// Writes a joint trajectory (T x n, frame-major) as CSV: frame, t, one
/// column per joint (rad).
pub fn write_joints_csv(out: &mut dyn Write, names: &[&str], q: &[f64], dt: f64) -> std::io::Result<()> {
    let n = names.len();
    writeln!(out, "frame,t,{}", names.join(","))?;
    write_lines(out, q.len() / n, |frame, text| {
        let mut float = ryu::Buffer::new();
        text.push_str(itoa::Buffer::new().format(frame));
        text.push(',');
        text.push_str(float.format(frame as f64 * dt));
        for v in &q[frame * n..(frame + 1) * n] {
            text.push(',');
            text.push_str(float.format(*v));
        }
    })
}

/// Why a joints file cannot be read.
#[derive(Debug, thiserror::Error)]
#[error("cannot read {path} as a float64 .npy of frames x joints: {message}")]
pub struct NpyError {
    pub path: std::path::PathBuf,
    pub message: String,
}

/// A 2-D float64 .npy (as `write_npy` writes it): values row-major, and the columns.
pub fn read_npy(path: &std::path::Path) -> Result<(Vec<f64>, usize), NpyError> {
    let fail = |message: String| NpyError { path: path.to_path_buf(), message };
    let bytes = std::fs::read(path).map_err(|e| fail(e.to_string()))?;
    let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| fail(e.to_string()))?;
    let shape = npy.shape().to_vec();
    if shape.len() != 2 || npy.order() != npyz::Order::C {
        return Err(fail(format!("shape {shape:?}; expected (frames, joints), C order")));
    }
    let columns = shape[1] as usize;
    let values: Vec<f64> = npy.into_vec().map_err(|e| fail(e.to_string()))?;
    Ok((values, columns))
}
