//! Shared strategies of the integration tests.

use coopsearch_core::geometry::Obstacle;
use proptest::prelude::*;

/// A random circle, rectangle or triangle inside the default 150 x 100 m area.
pub fn obstacle() -> impl Strategy<Value = Obstacle> {
    prop_oneof![
        (10.0..140.0f64, 10.0..90.0f64, 1.0..12.0f64)
            .prop_map(|(x, y, r)| Obstacle::circle([x, y], r)),
        (5.0..130.0f64, 5.0..80.0f64, 2.0..20.0f64, 2.0..20.0f64)
            .prop_map(|(x, y, w, h)| Obstacle::rect([x, y], [x + w, y + h])),
        (10.0..130.0f64, 10.0..80.0f64, 2.0..15.0f64).prop_map(|(x, y, s)| Obstacle::polygon(
            vec![[x, y], [x + s, y], [x + 0.5 * s, y + s]]
        )),
    ]
}
