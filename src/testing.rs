//! Test support: a seeded generator, so randomized suites repeat exactly.

/// Uniform values in [0, 1) from a 64-bit LCG started at `seed`.
pub(crate) fn uniform(mut seed: u64) -> impl FnMut() -> f64 {
    move || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    }
}
