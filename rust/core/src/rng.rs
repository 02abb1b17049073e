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
}
