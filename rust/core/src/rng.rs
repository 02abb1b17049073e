//! Seeded random streams, one per purpose, all derived from the reset seed, so
//! that drawing more or fewer numbers for one purpose never shifts another.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What a stream is used for; its value is the ChaCha stream number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u64)]
pub enum Stream {
    Spawn = 1,
    Targets = 2,
    Perception = 3,
    Detection = 4,
    /// Used by benchmarks and tests to draw controls.
    Controls = 5,
    /// The obstacles generated for the `cluttered` scenario (crate::layout).
    Layout = 6,
    /// The cluster centres of the `hotspots` scenario.
    Hotspots = 10,
    /// The motion of moving targets (headings, turns, waypoints).
    TargetMotion = 11,
    /// Agent `i` plans from stream `Planner + i`.
    Planner = 1000,
}

/// The generator of one purpose for one episode seed.
pub fn stream(seed: u64, purpose: Stream) -> ChaCha8Rng {
    stream_at(seed, purpose as u64)
}

/// Like [`stream`] with an explicit stream number (per-agent streams).
pub fn stream_at(seed: u64, number: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(number);
    rng
}

/// The unit tests' random cases: xorshift64 (13, 7, 17), so that a test's
/// cases are fixed by its seed alone, whatever `rand`'s algorithms become.
#[cfg(test)]
pub(crate) struct XorShift(u64);

#[cfg(test)]
impl XorShift {
    /// A stream from a nonzero `seed`.
    pub(crate) fn new(seed: u64) -> XorShift {
        XorShift(seed)
    }

    /// The next state, every bit of it.
    pub(crate) fn next_u64(&mut self) -> u64 {
        let x = &mut self.0;
        *x ^= *x << 13;
        *x ^= *x >> 7;
        *x ^= *x << 17;
        *x
    }

    /// A uniform value in `[0, 1)` from the next state's top 53 bits.
    pub(crate) fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// A uniform value in `[lo, hi)`.
    pub(crate) fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_are_independent_and_reproducible() {
        let a: u64 = stream(7, Stream::Spawn).random();
        let b: u64 = stream(7, Stream::Targets).random();
        let c: u64 = stream(7, Stream::Spawn).random();
        assert_ne!(a, b);
        assert_eq!(a, c);
        let d: u64 = stream(8, Stream::Spawn).random();
        assert_ne!(a, d);
    }

    #[test]
    fn the_test_stream_is_xorshift64() {
        // the first states from 1, worked by hand: 1 ^ 1 << 13 = 0x2001, then
        // ^ >> 7 (0x40) = 0x2041, then ^ << 17 = 0x4082_2041
        let mut x = XorShift::new(1);
        assert_eq!(x.next_u64(), 0x4082_2041);
        let mut y = XorShift::new(1);
        y.next_u64();
        let mut z = XorShift::new(1);
        let state = {
            z.next_u64();
            z.next_u64()
        };
        assert_eq!(y.unit(), (state >> 11) as f64 / (1u64 << 53) as f64);
        let u = XorShift::new(7).uniform(-3.0, 5.0);
        assert!((-3.0..5.0).contains(&u));
    }
}
