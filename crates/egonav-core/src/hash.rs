//! 64-bit FNV-1a, the one fixed hash of the workspace: seeds of random streams, scene splits,
//! checksums of weight files. std's hashers are not stable across releases; this one is
//! specified, so its values are the same on every platform and Rust version.

/// The FNV-1a 64 offset basis.
const OFFSET_BASIS: u64 = 0xcbf2_9ce4_8422_2325;
/// The FNV-1a 64 prime.
const PRIME: u64 = 0x0100_0000_01b3;

/// FNV-1a 64 of `bytes`.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h = Fnv1a::default();
    h.update(bytes);
    h.finish()
}

/// Streaming FNV-1a 64: [`Fnv1a::update`] with the parts in order gives [`fnv1a`] of their
/// concatenation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Fnv1a(u64);

impl Default for Fnv1a {
    fn default() -> Self {
        Self(OFFSET_BASIS)
    }
}

impl Fnv1a {
    /// A hash whose offset basis is mixed with `salt` (basis XOR salt): one family of hashes per
    /// salt, as the model's parameter initialisation uses per seed. `salted(0)` is the default.
    pub fn salted(salt: u64) -> Self {
        Self(OFFSET_BASIS ^ salt)
    }

    /// Feeds bytes.
    pub fn update(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.0 = (self.0 ^ u64::from(*b)).wrapping_mul(PRIME);
        }
    }

    /// The hash so far.
    pub fn finish(&self) -> u64 {
        self.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_published_test_vectors() {
        assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn streaming_equals_one_shot_and_salt_zero_is_plain() {
        let mut h = Fnv1a::default();
        h.update(b"foo");
        h.update(b"bar");
        assert_eq!(h.finish(), fnv1a(b"foobar"));
        let mut s = Fnv1a::salted(0);
        s.update(b"foobar");
        assert_eq!(s.finish(), fnv1a(b"foobar"));
    }
}
