//! Terrain change: the soil the bucket tip swept out during a work cycle.
//!
//! During a cycle the tip's lowest path below the surface is recorded in
//! bins of `r`; at the end of the cycle ([`crate::Plant::end_cycle`]) the
//! terrain is lowered to that path (`planner_core::terrain::Terrain::lower_thinned`,
//! which keeps `min(old, cut)`), so the next cycle meets the new surface.
//! The volume dug is the removed cross-section times the bucket width.

use planner_core::params::MAX_TERRAIN_POINTS;
use planner_core::terrain::{DefaultTerrain, TerrainError};

/// Width of the `r` bins the tip path is recorded in, m.
pub const BIN_WIDTH: f64 = 0.05;

/// Capacity of the profile a cut is merged into before it is thinned back
/// to [`MAX_TERRAIN_POINTS`].
pub const WIDE_POINTS: usize = 4 * MAX_TERRAIN_POINTS;

/// How far thinning the lowered profile back to the terrain's capacity may
/// move the surface, m: well below the tip's tracking error (16-39 mm RMS
/// in the demo), which the recorded cut carries anyway.
pub const THINNING_TOLERANCE: f64 = 0.01;

/// The lowest tip point in each `r` bin of the current cycle.
#[derive(Debug, Clone, Default)]
pub struct DigTracker {
    /// (bin index, r, z) of the lowest point seen in each visited bin.
    bins: std::collections::BTreeMap<i64, [f64; 2]>,
}

/// What a finished cycle removed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DigResult {
    /// Cross-section removed, m^2.
    pub area: f64,
    /// Volume dug = area x bucket width, m^3.
    pub volume: f64,
    /// Largest vertical move of the surface by thinning the lowered profile
    /// to the terrain's capacity, m (0 when it fit).
    pub thinned_by: f64,
}

impl DigTracker {
    /// Records the tip at `(r, z)` if it is below `terrain`.
    pub fn record(&mut self, terrain: &DefaultTerrain, r: f64, z: f64) {
        if !(r.is_finite() && z.is_finite()) || z >= terrain.height(r) {
            return;
        }
        let key = (r / BIN_WIDTH).floor() as i64;
        let e = self.bins.entry(key).or_insert([r, z]);
        if z < e[1] {
            *e = [r, z];
        }
    }

    /// Lowers `terrain` to the recorded path and clears it.
    ///
    /// The cut is merged into a profile with room for [`WIDE_POINTS`], which
    /// is then thinned back to the terrain's capacity within
    /// [`THINNING_TOLERANCE`] (`Terrain::lower_thinned`): a pit dug cycle after
    /// cycle collects a breakpoint per 5 cm bin and per crossing, more than
    /// the capacity holds after three or four cycles. A cut too detailed
    /// even for the wide profile is thinned (every other bin, the deeper of
    /// each pair) until it fits. On an error `terrain` is unchanged.
    pub fn finish(
        &mut self,
        terrain: &mut DefaultTerrain,
        bucket_width: f64,
    ) -> Result<DigResult, TerrainError> {
        let mut cut: Vec<[f64; 2]> = self.bins.values().copied().collect();
        self.bins.clear();
        if cut.len() < 2 {
            return Ok(DigResult {
                area: 0.0,
                volume: 0.0,
                thinned_by: 0.0,
            });
        }
        loop {
            match terrain.lower_thinned::<WIDE_POINTS>(&cut, THINNING_TOLERANCE) {
                Ok(l) => {
                    return Ok(DigResult {
                        area: l.area,
                        volume: l.area * bucket_width,
                        thinned_by: l.thinned_by,
                    })
                }
                Err(TerrainError::TooManyPoints {
                    capacity: WIDE_POINTS,
                }) if cut.len() > 4 => {
                    // Keep the deepest point of each pair: the cut stays a lower bound of the path.
                    cut = cut
                        .chunks(2)
                        .map(|c| {
                            *c.iter()
                                .min_by(|a, b| a[1].total_cmp(&b[1]))
                                .unwrap_or(&c[0])
                        })
                        .collect();
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// Number of bins visited so far this cycle.
    pub fn len(&self) -> usize {
        self.bins.len()
    }

    /// True before the tip went below the surface this cycle.
    pub fn is_empty(&self) -> bool {
        self.bins.is_empty()
    }
}
