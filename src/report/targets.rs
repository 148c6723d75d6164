//! The planned targets as a (T, 11) float64 table: NPY for programs, CSV for people.

use std::io::Write;

use npyz::WriterBuilder;
use rayon::prelude::*;

use crate::toolpath::{FrameKind, Toolpath};

pub const TARGET_COLUMNS: [&str; 11] = ["px", "py", "pz", "ax", "ay", "az", "power", "in_image", "row", "col", "t"];

/// Integer-valued columns, written without a decimal point in CSV.
const INTEGER_COLUMNS: [bool; 11] = [false, false, false, false, false, false, false, true, true, true, false];

fn row_of(path: &Toolpath, i: usize) -> [f64; 11] {
    let (p, a) = (path.position[i], path.axis[i]);
    [
        p.x,
        p.y,
        p.z,
        a.x,
        a.y,
        a.z,
        path.power[i],
        (path.kind[i] == FrameKind::Pixel) as u8 as f64,
        path.row[i] as f64,
        path.col[i] as f64,
        path.time(i),
    ]
}

/// The table, row-major.
pub fn target_rows(path: &Toolpath) -> Vec<f64> {
    let mut rows = vec![0.0; path.len() * 11];
    rows.par_chunks_mut(11).enumerate().for_each(|(i, row)| row.copy_from_slice(&row_of(path, i)));
    rows
}

/// Writes a row-major float64 matrix with `columns` columns as NPY.
pub fn write_npy(out: &mut dyn Write, rows: &[f64], columns: usize) -> std::io::Result<()> {
    let mut writer = npyz::WriteOptions::<f64>::new()
        .default_dtype()
        .shape(&[(rows.len() / columns) as u64, columns as u64])
        .writer(out)
        .begin_nd()?;
    writer.extend(rows.iter().copied())?;
    writer.finish()
}

/// Writes the table as CSV with a header line; rows are formatted in
/// parallel chunks.
pub fn write_csv(out: &mut dyn Write, rows: &[f64]) -> std::io::Result<()> {
    writeln!(out, "{}", TARGET_COLUMNS.join(","))?;
    const CHUNK: usize = 1 << 14;
    for block in rows.chunks(CHUNK * 11 * 8) {
        let texts: Vec<String> = block.par_chunks(CHUNK * 11).map(format_rows).collect();
        for text in texts {
            out.write_all(text.as_bytes())?;
        }
    }
    Ok(())
}

fn format_rows(rows: &[f64]) -> String {
    let mut text = String::with_capacity(rows.len() * 16);
    let mut float = ryu::Buffer::new();
    for row in rows.chunks_exact(11) {
        for (j, &v) in row.iter().enumerate() {
            if j > 0 {
                text.push(',');
            }
            if INTEGER_COLUMNS[j] {
                text.push_str(itoa::Buffer::new().format(v as i64));
            } else {
                text.push_str(float.format(v));
            }
        }
        text.push('\n');
    }
    text
}

/// Writes a joint trajectory (T x n, frame-major) as CSV: frame, t, one
/// column per joint (rad).
pub fn write_joints_csv(out: &mut dyn Write, names: &[&str], q: &[f64], dt: f64) -> std::io::Result<()> {
    let n = names.len();
    writeln!(out, "frame,t,{}", names.join(","))?;
    const CHUNK: usize = 1 << 14;
    let texts: Vec<String> = q
        .par_chunks(CHUNK * n)
        .enumerate()
        .map(|(chunk, rows)| {
            let mut text = String::with_capacity(rows.len() * 20);
            let mut float = ryu::Buffer::new();
            for (i, row) in rows.chunks_exact(n).enumerate() {
                let frame = chunk * CHUNK + i;
                text.push_str(itoa::Buffer::new().format(frame));
                text.push(',');
                text.push_str(float.format(frame as f64 * dt));
                for v in row {
                    text.push(',');
                    text.push_str(float.format(*v));
                }
                text.push('\n');
            }
            text
        })
        .collect();
    for text in texts {
        out.write_all(text.as_bytes())?;
    }
    Ok(())
}
