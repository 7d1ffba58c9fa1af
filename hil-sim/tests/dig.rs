//! The terrain a dig cycle leaves: cycle after cycle at the same spot, as
//! the demo digs, the lowered profile is thinned back to the terrain's
//! capacity within `THINNING_TOLERANCE` instead of refusing the update.

use hil_sim::dig::{DigTracker, BIN_WIDTH, THINNING_TOLERANCE};
use planner_core::params::MAX_TERRAIN_POINTS;
use planner_core::terrain::{DefaultTerrain, SIMPLIFY_TOLERANCE};

/// The tip path of cycle `k`: a bowl 0.25 m deeper each cycle, shifted by
/// a few cm from cycle to cycle and with mm of tracking scatter, sampled
/// every 5 mm as the plant's 1 kHz ticks record it.
fn tip_path(k: usize) -> Vec<[f64; 2]> {
    let shift = 0.03 * ((k * 7) % 5) as f64;
    (0..=700)
        .map(|i| {
            let r = 5.2 + shift + 0.005 * i as f64;
            let x = (r - 6.95 - shift) / 1.75;
            let scatter = 2e-3 * ((i * 37 + k * 11) % 7) as f64 / 7.0;
            [r, 0.3 - (0.6 + 0.25 * k as f64) * (1.0 - x * x) + scatter]
        })
        .collect()
}

#[test]
fn a_pit_dug_cycle_after_cycle_keeps_updating_the_terrain() {
    let mut terrain = DefaultTerrain::new(&[[3.0, 0.0], [12.0, 0.0]]).unwrap();
    let mut tracker = DigTracker::default();
    let mut thinned = 0;
    for k in 0..12 {
        let before = terrain;
        let path = tip_path(k);
        for &[r, z] in &path {
            tracker.record(&terrain, r, z);
        }
        let result = tracker
            .finish(&mut terrain, 1.0)
            .unwrap_or_else(|e| panic!("cycle {k}: {e}"));
        assert!(terrain.points().len() <= MAX_TERRAIN_POINTS);
        assert!(
            result.thinned_by <= THINNING_TOLERANCE,
            "cycle {k}: {result:?}"
        );
        // More than `Terrain::lower`'s own 1 mm merging: the update this replaces failed.
        thinned += usize::from(result.thinned_by > SIMPLIFY_TOLERANCE);
        assert!(result.area > 0.0 && result.volume == result.area);
        eprintln!("cycle {k}: {result:?}, {} points", terrain.points().len());
        // The surface went down to the lowest tip point of every 5 cm bin
        // below the old ground (what the tracker records), and rose nowhere,
        // both up to the thinning's tolerance.
        let mut lowest = std::collections::BTreeMap::<i64, [f64; 2]>::new();
        for &[r, z] in path.iter().filter(|p| p[1] < before.height(p[0])) {
            let e = lowest
                .entry((r / BIN_WIDTH).floor() as i64)
                .or_insert([r, z]);
            if z < e[1] {
                *e = [r, z];
            }
        }
        for &[r, z] in lowest.values() {
            let h = terrain.height(r);
            assert!(
                h <= z + THINNING_TOLERANCE,
                "cycle {k} r {r}: {h} above the tip {z}"
            );
        }
        for r in path
            .iter()
            .map(|p| p[0])
            .chain(terrain.points().iter().map(|p| p[0]))
        {
            let (h, old) = (terrain.height(r), before.height(r));
            assert!(
                h <= old + THINNING_TOLERANCE,
                "cycle {k} r {r}: rose from {old} to {h}"
            );
        }
    }
    assert!(thinned > 0, "no cycle needed the thinning");
}
