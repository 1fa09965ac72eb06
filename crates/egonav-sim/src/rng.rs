//! Seeded random streams: every draw in the bench comes from a ChaCha stream derived from the
//! scene (or scenario) name, the seed and the stream's purpose, never from process state
//! (DESIGN.md §4), so one episode replays bit-identically whatever ran before it.

use egonav_core::hash::fnv1a;
use rand::SeedableRng as _;
use rand_chacha::ChaCha8Rng;

/// The RNG for one purpose (`stream`, e.g. "furniture", "depth_noise") of one scene and seed.
pub fn rng_for(scope: &str, seed: u64, stream: &str) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    let parts = [fnv1a(scope.as_bytes()), seed, fnv1a(stream.as_bytes()), 0x5eed_e90a_7b3c_0001];
    for (chunk, v) in key.chunks_exact_mut(8).zip(parts) {
        chunk.copy_from_slice(&v.to_le_bytes());
    }
    ChaCha8Rng::from_seed(key)
}

/// A standard normal draw (Box–Muller), deterministic for a given RNG state.
pub fn normal(rng: &mut ChaCha8Rng) -> f32 {
    use rand::Rng as _;
    let u1: f32 = rng.random_range(f32::EPSILON..1.0);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}
