//! Float64 tables as NPY, their rows made in parallel and written in order.

use std::io::Write;

use npyz::WriterBuilder;
use rayon::prelude::*;

/// Rows of a streamed table made at once, per parallel block.
const BLOCK_ROWS: usize = 1 << 13;
/// Blocks made while the previous ones are written.
const BATCH_BLOCKS: usize = 32;

/// A (rows, columns) float64 .npy whose values `fill(first, block)` makes
/// (the rows from `first` on, row-major) in parallel blocks, one batch
/// made while the one before it is written, in order.
pub fn write_rows_npy(
    out: &mut dyn Write,
    rows: usize,
    columns: usize,
    fill: impl Fn(usize, &mut [f64]) + Sync,
) -> std::io::Result<()> {
    npyz::WriteOptions::<f64>::new()
        .default_dtype()
        .shape(&[rows as u64, columns as u64])
        .writer(&mut *out)
        .write_header_only()?;
    let blocks = rows.div_ceil(BLOCK_ROWS);
    let batches = blocks.div_ceil(BATCH_BLOCKS);
    let make = |batch: usize| -> Vec<Vec<u8>> {
        (batch * BATCH_BLOCKS..((batch + 1) * BATCH_BLOCKS).min(blocks))
            .into_par_iter()
            .map(|b| {
                let first = b * BLOCK_ROWS;
                let mut values = vec![0.0; BLOCK_ROWS.min(rows - first) * columns];
                fill(first, &mut values);
                let mut bytes = Vec::with_capacity(values.len() * 8);
                values.iter().for_each(|v| bytes.extend_from_slice(&v.to_le_bytes()));
                bytes
            })
            .collect()
    };
    let mut ready = if batches > 0 { make(0) } else { Vec::new() };
    for next in 1..=batches {
        let mut made = Vec::new();
        rayon::in_place_scope(|scope| {
            if next < batches {
                scope.spawn(|_| made = make(next));
            }
            ready.iter().try_for_each(|bytes| out.write_all(bytes))
        })?;
        ready = made;
    }
    Ok(())
}

/// Writes a row-major float64 matrix with `columns` columns as NPY.
pub fn write_npy(out: &mut dyn Write, rows: &[f64], columns: usize) -> std::io::Result<()> {
    write_rows_npy(out, rows.len() / columns, columns, |first, block| {
        block.copy_from_slice(&rows[first * columns..first * columns + block.len()]);
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rows over several batches (and a short last block) land in order, each where its index says.
    #[test]
    fn rows_made_in_parallel_batches_are_written_in_order() {
        let rows = 2 * BLOCK_ROWS * BATCH_BLOCKS + BLOCK_ROWS + 123;
        let mut bytes = Vec::new();
        write_rows_npy(&mut bytes, rows, 3, |first, block| {
            for (k, row) in (first..).zip(block.chunks_exact_mut(3)) {
                row.copy_from_slice(&[k as f64, -(k as f64), 0.5 * k as f64]);
            }
        })
        .unwrap();
        let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
        assert_eq!(npy.shape(), [rows as u64, 3]);
        let values: Vec<f64> = npy.into_vec().unwrap();
        for (k, row) in values.chunks_exact(3).enumerate() {
            assert_eq!(row, [k as f64, -(k as f64), 0.5 * k as f64], "row {k}");
        }
    }
}
