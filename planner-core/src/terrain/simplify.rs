//! Thinning a profile to a point budget with a bound on how far the surface
//! moves ([`Terrain::simplify`]), and lowering a profile through a wider
//! one and thinning it back ([`Terrain::lower_thinned`]).
//!
//! Why: every dig cycle lowers the profile by a cut measured in 5 cm bins,
//! so a pit dug cycle after cycle collects breakpoints faster than the
//! fixed capacity allows. Whoever lowers the terrain lowers it into a wider
//! profile and thins the result back to the capacity here, with a stated
//! tolerance, instead of refusing the update and planning on stale ground.

use super::{area_between, Terrain, TerrainError};

/// What [`Terrain::lower_thinned`] changed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lowering {
    /// Cross-section removed, m^2 ([`area_between`] the profile before and
    /// after, thinning included).
    pub area: f64,
    /// Largest vertical move of the surface by the thinning, m (0 when the
    /// lowered profile fitted as it was).
    pub thinned_by: f64,
}

impl<const P: usize> Terrain<P> {
    /// Thins the profile to at most `max_points` points: drops, one at a
    /// time, the interior point whose removal moves the surface least (the
    /// largest vertical distance, m, between the original profile and the
    /// chord that replaces it, counted over every original point the chord
    /// spans), as long as that stays within `tolerance` (m). The first and
    /// last points are kept, so the profile's extent does not change.
    ///
    /// Returns the largest vertical distance between the profile before and
    /// after, m (0 when it already fits; exact, since both are piecewise
    /// linear and the new breakpoints are a subset of the old ones).
    ///
    /// Errors, with `self` unchanged: [`TerrainError::TooFewPoints`] for
    /// `max_points < 2`, [`TerrainError::InvalidTolerance`] for a negative
    /// or non-finite `tolerance`, [`TerrainError::TooManyPoints`] (with
    /// `capacity = max_points`) when the budget cannot be met within it.
    pub fn simplify(&mut self, max_points: usize, tolerance: f64) -> Result<f64, TerrainError> {
        if max_points < 2 {
            return Err(TerrainError::TooFewPoints);
        }
        if !(tolerance.is_finite() && tolerance >= 0.0) {
            return Err(TerrainError::InvalidTolerance);
        }
        if self.len <= max_points {
            return Ok(0.0);
        }
        // `self` keeps the original points until the budget is met.
        // `kept[k]`: index in `self` of the current point k; `cost[k]`:
        // how far dropping the current interior point k would move the surface.
        let mut kept = [0usize; P];
        let mut cost = [0.0f64; P];
        for (k, slot) in kept[..self.len].iter_mut().enumerate() {
            *slot = k;
        }
        let mut len = self.len;
        for k in 1..len - 1 {
            cost[k] = removal_cost(self, kept[k - 1], kept[k + 1]);
        }
        while len > max_points {
            // With `len > max_points >= 2` there is an interior point; its
            // cost is finite for a valid profile (a NaN compares above).
            let best = (1..len - 1)
                .map(|k| (k, cost[k]))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .filter(|(_, c)| *c <= tolerance);
            let Some((k, _)) = best else {
                return Err(TerrainError::TooManyPoints {
                    capacity: max_points,
                });
            };
            kept.copy_within(k + 1..len, k);
            cost.copy_within(k + 1..len, k);
            len -= 1;
            // Only the two new neighbours' chords changed.
            for j in [k - 1, k] {
                if j >= 1 && j + 1 < len {
                    cost[j] = removal_cost(self, kept[j - 1], kept[j + 1]);
                }
            }
        }
        // Each chord was within `tolerance` when it was made; the distance
        // of the result is that of its own chords.
        let moved = kept[..len]
            .windows(2)
            .fold(0.0f64, |m, w| m.max(removal_cost(self, w[0], w[1])));
        // In place: `kept` increases, so `kept[k] >= k` is not yet overwritten.
        for k in 0..len {
            self.pts[k] = self.pts[kept[k]];
        }
        self.len = len;
        Ok(moved)
    }

    /// Lowers the surface to `cut` as [`Terrain::lower`] does, but in a
    /// profile with room for `W` points, which is then thinned back to this
    /// profile's capacity `P` within `tolerance` (m, [`Terrain::simplify`]).
    /// This is how a pit dug cycle after cycle stays within the capacity.
    ///
    /// Errors, with `self` unchanged: those of [`Terrain::lower`] (a cut
    /// too detailed for `W` points gives [`TerrainError::TooManyPoints`]
    /// with `capacity = W`) and of [`Terrain::simplify`] (a lowered
    /// profile that `P` points cannot follow within `tolerance` gives
    /// `capacity = P`). Memory: one `Terrain<W>` on the stack, `16 W + 8`
    /// bytes.
    pub fn lower_thinned<const W: usize>(
        &mut self,
        cut: &[[f64; 2]],
        tolerance: f64,
    ) -> Result<Lowering, TerrainError> {
        if !(tolerance.is_finite() && tolerance >= 0.0) {
            return Err(TerrainError::InvalidTolerance);
        }
        let mut wide = Terrain::<W>::new(self.points())?;
        wide.lower(cut)?;
        let thinned_by = wide.simplify(P, tolerance)?;
        let new = Terrain::<P>::new(wide.points())?;
        let area = area_between(self, &new);
        *self = new;
        Ok(Lowering { area, thinned_by })
    }
}

/// Largest vertical distance of the original points strictly between
/// `a` and `b` from the chord of `a` and `b`, m.
fn removal_cost<const P: usize>(t: &Terrain<P>, a: usize, b: usize) -> f64 {
    let (pa, pb) = (t.pts[a], t.pts[b]);
    let slope = (pb[1] - pa[1]) / (pb[0] - pa[0]);
    t.pts[a + 1..b].iter().fold(0.0, |m, p| {
        let chord = pa[1] + slope * (p[0] - pa[0]);
        m.max(libm::fabs(p[1] - chord))
    })
}
