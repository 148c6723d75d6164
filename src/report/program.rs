//! The timed joint program as files (CSV with units, NPY) and its
//! per-frame excitation (peak joint acceleration and jerk at each frame).

use std::io::Write;

use super::npy::write_rows_npy;
use super::targets::write_lines;
use crate::diff::Samples;
use crate::retime::{Program, Sampling};

/// The program as a (samples, n + 2) float64 .npy: t, q, power.
pub fn write_program_npy(out: &mut dyn Write, p: &Program) -> std::io::Result<()> {
    let n = p.dofs;
    write_rows_npy(out, p.t.len(), n + 2, |first, block| {
        for (k, row) in (first..).zip(block.chunks_exact_mut(n + 2)) {
            row[0] = p.t[k];
            row[1..=n].copy_from_slice(&p.q[k * n..(k + 1) * n]);
            row[n + 1] = p.power[k];
        }
    })
}

/// The samples of a program at its rate as [`write_program_npy`] writes
/// them, sampled while they are written (a 1 kHz program is never held).
pub fn write_sampled_npy(out: &mut dyn Write, sampling: &Sampling) -> std::io::Result<()> {
    let n = sampling.dofs();
    write_rows_npy(out, sampling.len(), n + 2, |first, block| {
        sampling.run(first, block.len() / (n + 2), |i, sample| {
            let row = &mut block[i * (n + 2)..(i + 1) * (n + 2)];
            row[0] = sample.t;
            row[1..=n].copy_from_slice(sample.q);
            row[n + 1] = sample.power;
        });
    })
}

/// CSV with a header naming each column and its unit: `t_s,<joint>_rad...,power`.
pub fn write_program_csv(out: &mut dyn Write, joints: &[&str], p: &Program) -> std::io::Result<()> {
    let header: Vec<String> = std::iter::once("t_s".to_string())
        .chain(joints.iter().map(|j| format!("{j}_rad")))
        .chain(std::iter::once("power".to_string()))
        .collect();
    writeln!(out, "{}", header.join(","))?;
    let n = p.dofs;
    write_lines(out, p.t.len(), |k, text| {
        let mut float = ryu::Buffer::new();
        text.push_str(float.format(p.t[k]));
        for v in &p.q[k * n..(k + 1) * n] {
            text.push(',');
            text.push_str(float.format(*v));
        }
        text.push(',');
        text.push_str(float.format(p.power[k]));
    })
}

/// Peak |joint acceleration| and |joint jerk| (max over joints) at every
/// frame of the path, from finite differences of the program at its own
/// rate: each sample's value goes to the frames its path parameter spans.
pub fn frame_excitation(p: &Program, frames: usize) -> (Vec<f64>, Vec<f64>) {
    let (n, rate, len) = (p.dofs, p.rate, p.t.len());
    let (mut acc, mut jerk) = (vec![0.0f64; frames], vec![0.0f64; frames]);
    if len < 4 || frames == 0 {
        return (acc, jerk);
    }
    let q = Samples::new(&p.q, n);
    for k in 1..len - 2 {
        let (mut a, mut jk) = (0.0f64, 0.0f64);
        for j in 0..n {
            a = a.max((q.second(k - 1, j) * rate * rate).abs());
            jk = jk.max((q.third(k - 1, j) * rate * rate * rate).abs());
        }
        let first = (p.s[k].round().max(0.0) as usize).min(frames - 1);
        let last = (p.s[k + 1].round().max(0.0) as usize).min(frames - 1).max(first);
        for f in first..=last {
            acc[f] = acc[f].max(a);
            jerk[f] = jerk[f].max(jk);
        }
    }
    (acc, jerk)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// q = c t^3 has acceleration 6 c t and jerk 6 c; frames advance one per two samples.
    #[test]
    fn excitation_is_the_finite_difference_rate_spread_over_the_frames_it_spans() {
        let (rate, c, samples) = (100.0, 0.5, 40);
        let t: Vec<f64> = (0..samples).map(|k| k as f64 / rate).collect();
        let p = Program {
            rate,
            dofs: 1,
            q: t.iter().map(|t| c * t * t * t).collect(),
            s: (0..samples).map(|k| k as f64 / 2.0).collect(),
            power: vec![0.0; samples],
            t,
        };
        let frames = samples / 2;
        let (acc, jerk) = frame_excitation(&p, frames);
        assert!(jerk[1..frames - 1].iter().all(|j| (j - 6.0 * c).abs() < 1e-6), "{jerk:?}");
        // The acceleration grows along the path; every frame got a value.
        assert!(acc[1..frames - 1].windows(2).all(|w| w[1] > w[0]));
        assert!((acc[5] - 6.0 * c * (11.0 / rate)).abs() < 0.1, "{}", acc[5]);
        let mut bytes = Vec::new();
        write_program_npy(&mut bytes, &p).unwrap();
        let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
        assert_eq!(npy.shape(), [samples as u64, 3]);
        let rows: Vec<f64> = npy.into_vec().unwrap();
        assert_eq!(rows[3..6], [p.t[1], p.q[1], 0.0]);
    }
}
