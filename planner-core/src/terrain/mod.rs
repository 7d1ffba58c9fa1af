//! The ground: a piecewise-linear profile `z = s(r)` in the excavation plane.
//!
//! Coordinates are those of the base frame O (`config/machine.toml`): `r` is
//! the horizontal distance from the swing axis, `z` the height, both in m.
//! The profile is a polyline of `2..=P` points with `r` strictly increasing;
//! `P` is a const generic so that the storage is a fixed array (no heap).
//!
//! Conventions (the same as `check_machine.py`'s `terrain_z` and
//! `terrain_normal`, so the planner and the checker agree to the last bit
//! wherever they can):
//!
//! * outside `[r_first, r_last]` the height is extrapolated as a constant
//!   (the first or last point's `z`) and the slope is 0, the normal `(0, 1)`;
//! * at a breakpoint `r = r_i` the height is continuous; the slope and the
//!   normal are those of the segment on the LEFT, `[r_{i-1}, r_i]`, which is
//!   the first segment with `r0 <= r <= r1`; at `r = r_first` that is the first
//!   segment, at `r = r_last` the last one;
//! * depth is `s(r) - z`: positive below the surface.
//!
//! Queries (`height`, `slope`, ...) are infallible and cheap; a NaN argument
//! gives a NaN answer (never a panic). Construction and [`Terrain::lower`]
//! validate their input and return a typed [`TerrainError`].
//!
//! For the solver, [`Terrain::smooth_height`] rounds every kink (including
//! the two ends, where the constant extrapolation meets the first and last
//! segment) with a quadratic blend, which is C1 and exact away from the kinks;
//! [`SmoothedTerrain`] wraps it as a [`Surface`] for the soil model.

use crate::params::MAX_TERRAIN_POINTS;

mod simplify;
pub use simplify::Lowering;

/// Why a profile or a cut was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TerrainError {
    /// Fewer than two points.
    TooFewPoints,
    /// More points than the capacity `P` (for [`Terrain::lower`]: even after
    /// merging nearly collinear points within [`SIMPLIFY_TOLERANCE`]; for
    /// [`Terrain::simplify`]: its `max_points`, not reachable within its
    /// tolerance).
    TooManyPoints {
        /// The capacity `P`.
        capacity: usize,
    },
    /// Point `index` has a NaN or infinite coordinate (for
    /// [`Terrain::lower`], `index` is in the cut; `usize::MAX` means the result
    /// itself overflowed).
    NonFinite {
        /// Index of the offending point.
        index: usize,
    },
    /// Point `index` does not have a larger `r` than point `index - 1`.
    NotIncreasing {
        /// Index of the offending point.
        index: usize,
    },
    /// A [`Terrain::simplify`] tolerance that is negative or not finite.
    InvalidTolerance,
}

impl core::fmt::Display for TerrainError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::TooFewPoints => write!(f, "terrain needs at least 2 points"),
            Self::TooManyPoints { capacity } => {
                write!(
                    f,
                    "terrain needs more than its capacity of {capacity} points"
                )
            }
            Self::NonFinite { index } => write!(f, "terrain point {index} is not finite"),
            Self::NotIncreasing { index } => {
                write!(f, "terrain point {index}: r must be strictly increasing")
            }
            Self::InvalidTolerance => {
                write!(
                    f,
                    "terrain simplification tolerance must be finite and >= 0"
                )
            }
        }
    }
}

/// A ground surface as the soil model sees it: height and slope at a radius.
///
/// Implemented by [`Terrain`] (the true piecewise-linear profile) and by
/// [`SmoothedTerrain`] (its C1 rounding for the solver). `Sync`: the SQP
/// may evaluate two halves of a trajectory on two threads
/// ([`crate::fork::Fork`]).
pub trait Surface: Sync {
    /// `(s(r), ds/dr(r))`, m and m/m.
    fn height_slope(&self, r: f64) -> (f64, f64);

    /// An upper bound of `s(r)` over `r_lo <= r <= r_hi`, m; `+inf` when
    /// unknown (the default) or for a NaN or empty range. The soil model
    /// uses it to skip a bucket that is clear of the ground as a whole.
    fn max_height(&self, r_lo: f64, r_hi: f64) -> f64 {
        let _ = (r_lo, r_hi);
        f64::INFINITY
    }
}

/// Merging tolerance of [`Terrain::lower`] when the result would exceed the
/// capacity: an interior point whose height differs from the chord of its
/// neighbours by at most this much may be dropped, m.
pub const SIMPLIFY_TOLERANCE: f64 = 1e-3;

/// Points off the chord of their neighbours by at most this are exactly
/// redundant and always dropped by [`Terrain::lower`], m.
pub const COLLINEAR_TOLERANCE: f64 = 1e-9;

/// Horizontal width of the wall [`Terrain::lower`] puts where a cut begins
/// or ends below the surface (a vertical step cannot be a function `s(r)`), m.
pub const WALL_WIDTH: f64 = 1e-3;

/// A piecewise-linear terrain profile with room for `P` points.
#[derive(Debug, Clone, Copy)]
pub struct Terrain<const P: usize> {
    pts: [[f64; 2]; P],
    len: usize,
}

/// Equal when the points are (the unused slots do not count).
impl<const P: usize> PartialEq for Terrain<P> {
    fn eq(&self, other: &Self) -> bool {
        self.points() == other.points()
    }
}

/// The terrain with the capacity of a scenario's profile.
pub type DefaultTerrain = Terrain<MAX_TERRAIN_POINTS>;

impl<const P: usize> Terrain<P> {
    /// A profile through `points` = `[r, z]` in m.
    ///
    /// Needs `2..=P` finite points with `r` strictly increasing.
    pub fn new(points: &[[f64; 2]]) -> Result<Self, TerrainError> {
        validate(points)?;
        if points.len() > P {
            return Err(TerrainError::TooManyPoints { capacity: P });
        }
        let mut pts = [[0.0; 2]; P];
        pts[..points.len()].copy_from_slice(points);
        Ok(Self {
            pts,
            len: points.len(),
        })
    }

    /// The points `[r, z]`, m.
    pub fn points(&self) -> &[[f64; 2]] {
        &self.pts[..self.len]
    }

    /// Index `i` of the segment `[r_i, r_{i+1}]` used at `r` (left at a
    /// kink), clamped to the first / last segment outside the range.
    fn segment(&self, r: f64) -> usize {
        let k = self.points().partition_point(|p| p[0] < r);
        k.clamp(1, self.len - 1) - 1
    }

    /// Slope of segment `i`.
    fn seg_slope(&self, i: usize) -> f64 {
        let (a, b) = (self.pts[i], self.pts[i + 1]);
        (b[1] - a[1]) / (b[0] - a[0])
    }

    /// Height s(r), m (constant outside the points).
    pub fn height(&self, r: f64) -> f64 {
        let first = self.pts[0];
        let last = self.pts[self.len - 1];
        if r <= first[0] {
            return first[1];
        }
        if r >= last[0] {
            return last[1];
        }
        if r.is_nan() {
            return f64::NAN;
        }
        let i = self.segment(r);
        let (a, b) = (self.pts[i], self.pts[i + 1]);
        a[1] + (b[1] - a[1]) * (r - a[0]) / (b[0] - a[0])
    }

    /// Slope ds/dr of the segment containing `r` (left segment at a kink),
    /// 0 outside `[r_first, r_last]`; NaN for a NaN `r`.
    pub fn slope(&self, r: f64) -> f64 {
        if r.is_nan() {
            return f64::NAN;
        }
        if r < self.pts[0][0] || r > self.pts[self.len - 1][0] {
            return 0.0;
        }
        self.seg_slope(self.segment(r))
    }

    /// Upward unit normal `(n_r, n_z)` at `r` (`(0, 1)` outside the points).
    pub fn normal(&self, r: f64) -> [f64; 2] {
        let m = self.slope(r);
        let l = libm::sqrt(1.0 + m * m);
        [-m / l, 1.0 / l]
    }

    /// Depth of `(r, z)` below the surface, `s(r) - z`, m (positive below).
    pub fn depth(&self, r: f64, z: f64) -> f64 {
        self.height(r) - z
    }
    /// Slopes left and right of breakpoint `k` (0 beyond the ends).
    fn kink_slopes(&self, k: usize) -> (f64, f64) {
        let left = if k == 0 { 0.0 } else { self.seg_slope(k - 1) };
        let right = if k + 1 == self.len {
            0.0
        } else {
            self.seg_slope(k)
        };
        (left, right)
    }

    /// Half-width of the blend at breakpoint `k`: `half`, but at most half
    /// of each adjacent segment, so that neighbouring blends never overlap.
    fn blend_half_width(&self, k: usize, half: f64) -> f64 {
        let mut w = half;
        if k > 0 {
            w = w.min(0.5 * (self.pts[k][0] - self.pts[k - 1][0]));
        }
        if k + 1 < self.len {
            w = w.min(0.5 * (self.pts[k + 1][0] - self.pts[k][0]));
        }
        w
    }

    /// C1 smoothing of the profile: `(height, slope)` at `r`, m and m/m.
    ///
    /// Every breakpoint `r_k`, including the two ends (where the constant
    /// extrapolation meets the first / last segment), is rounded over
    /// `[r_k - w, r_k + w]`, `w = min(width / 2, half of each adjacent
    /// segment)`, by the quadratic that matches value and slope at both ends:
    /// `q(r) = z_k + m_L (r - r_k) + (m_R - m_L) (r - r_k + w)^2 / (4 w)`.
    /// Elsewhere the result equals [`Self::height`] and [`Self::slope`]
    /// exactly. The rounded curve lies on the convex side of each kink, by
    /// at most `|m_R - m_L| w / 4` (at the kink). `width <= 0` or NaN gives
    /// the raw profile.
    pub fn smooth_height(&self, r: f64, width: f64) -> (f64, f64) {
        if r.is_nan() {
            return (f64::NAN, f64::NAN);
        }
        let i = self.segment(r);
        if width > 0.0 {
            for k in [i, i + 1] {
                let w = self.blend_half_width(k, width / 2.0);
                let rk = self.pts[k][0];
                if libm::fabs(r - rk) < w {
                    let (ml, mr) = self.kink_slopes(k);
                    let x = r - rk + w;
                    let z = self.pts[k][1] + ml * (r - rk) + (mr - ml) * x * x / (4.0 * w);
                    return (z, ml + (mr - ml) * x / (2.0 * w));
                }
            }
        }
        self.height_slope_on(r, i)
    }

    /// `(height(r), slope(r))` with one segment search instead of two;
    /// `i` is `self.segment(r)` and `r` is not NaN (both callers return
    /// early for it). The per-element soil forces ask for both at every
    /// bucket element of every state.
    fn height_slope_on(&self, r: f64, i: usize) -> (f64, f64) {
        let first = self.pts[0];
        let last = self.pts[self.len - 1];
        if r < first[0] {
            return (first[1], 0.0);
        }
        if r >= last[0] {
            // As `height`: the last point's z itself, and the last
            // segment's slope at `r_last` (0 beyond it).
            return (last[1], if r > last[0] { 0.0 } else { self.seg_slope(i) });
        }
        // At `r = r_first` (segment 0) the interpolation gives `z_first` exactly.
        let (a, b) = (self.pts[i], self.pts[i + 1]);
        let height = a[1] + (b[1] - a[1]) * (r - a[0]) / (b[0] - a[0]);
        (height, self.seg_slope(i))
    }

    /// Lowers the surface where a dig removed soil; returns the removed
    /// cross-section area, m^2 (see [`area_between`]).
    ///
    /// `cut` = `[r, z]` points (m), `2..` finite, `r` strictly increasing,
    /// else the matching [`TerrainError`] with the index in `cut`. Over the
    /// cut's r-range the new surface is `min(old, cut)`, with a breakpoint
    /// where they cross; outside it the surface is unchanged. Where the cut
    /// begins (ends) below the surface, a wall is added: the cut is extended
    /// by a point on the old surface [`WALL_WIDTH`] before its first (after
    /// its last) point, since `s(r)` cannot step vertically.
    ///
    /// Exactly redundant points (off the chord of their neighbours by at
    /// most [`COLLINEAR_TOLERANCE`]) are dropped. If the result still needs
    /// more than `P` points, the interior point closest to the chord of its
    /// neighbours is dropped, one at a time, as long as that moves the
    /// surface by at most [`SIMPLIFY_TOLERANCE`] there; otherwise
    /// [`TerrainError::TooManyPoints`]. On any error `self` is unchanged.
    pub fn lower(&mut self, cut: &[[f64; 2]]) -> Result<f64, TerrainError> {
        validate(cut)?;
        let old = *self;
        let (first, last) = (cut[0], cut[cut.len() - 1]);
        let head = (first[1] < old.height(first[0])).then(|| {
            let r = first[0] - WALL_WIDTH;
            [r, old.height(r)]
        });
        let tail = (last[1] < old.height(last[0])).then(|| {
            let r = last[0] + WALL_WIDTH;
            [r, old.height(r)]
        });
        let cv = CutView {
            head,
            body: cut,
            tail,
        };
        let (lo, hi) = (cv.get(0)[0], cv.get(cv.len() - 1)[0]);

        let mut out = Buffer::<P> {
            pts: [[0.0; 2]; P],
            len: 0,
        };
        // Merge the old and the cut abscissae; between two consecutive ones
        // both polylines are linear, so min(old, cut) has at most one more
        // breakpoint there: where their difference changes sign.
        let (mut i, mut j) = (0, 0);
        let mut prev: Option<(f64, f64, f64)> = None; // (r, old z, cut z - old z)
        while i < old.len || j < cv.len() {
            let ro = if i < old.len {
                old.pts[i][0]
            } else {
                f64::INFINITY
            };
            let rc = if j < cv.len() {
                cv.get(j)[0]
            } else {
                f64::INFINITY
            };
            let r = ro.min(rc);
            let z_old = if ro == r {
                old.pts[i][1]
            } else {
                old.height(r)
            };
            if ro == r {
                i += 1;
            }
            if rc == r {
                j += 1;
            }
            let inside = (lo..=hi).contains(&r);
            let diff = if inside { cv.height(r) - z_old } else { 0.0 };
            if !diff.is_finite() {
                // Finite inputs whose arithmetic overflowed (|z| ~ 1e308).
                return Err(TerrainError::NonFinite { index: usize::MAX });
            }
            if let Some((rp, zp, dp)) = prev {
                if (dp < 0.0 && diff > 0.0) || (dp > 0.0 && diff < 0.0) {
                    let rx = rp + (r - rp) * dp / (dp - diff);
                    if rx > rp && rx < r {
                        out.push([rx, zp + (z_old - zp) * (rx - rp) / (r - rp)])?;
                    }
                }
            }
            out.push([r, z_old + diff.min(0.0)])?;
            prev = Some((r, z_old, diff));
        }
        out.drop_collinear();
        if !out.pts[..out.len].iter().flatten().all(|x| x.is_finite()) {
            return Err(TerrainError::NonFinite { index: usize::MAX });
        }
        let new = Self {
            pts: out.pts,
            len: out.len,
        };
        let area = area_between(&old, &new);
        if !area.is_finite() {
            return Err(TerrainError::NonFinite { index: usize::MAX });
        }
        *self = new;
        Ok(area)
    }
}

/// `∫ (upper(r) - lower(r)) dr`, m^2, over the union of the two profiles'
/// r-ranges (outside it both are constant, so their difference is too and a
/// finite area needs a bound). Exact: between consecutive breakpoints of
/// either profile the integrand is linear, so the trapezoid rule is exact;
/// signed (negative where `lower` is above `upper`). After
/// [`Terrain::lower`], `area_between(&before, &after)` is the removed
/// cross-section; times the bucket width it is the volume dug.
pub fn area_between<const A: usize, const B: usize>(upper: &Terrain<A>, lower: &Terrain<B>) -> f64 {
    let (u, l) = (upper.points(), lower.points());
    let (mut i, mut j) = (0, 0);
    let mut prev: Option<(f64, f64)> = None;
    let mut area = 0.0;
    while i < u.len() || j < l.len() {
        let ru = if i < u.len() { u[i][0] } else { f64::INFINITY };
        let rl = if j < l.len() { l[j][0] } else { f64::INFINITY };
        let r = ru.min(rl);
        if ru == r {
            i += 1;
        }
        if rl == r {
            j += 1;
        }
        let gap = upper.height(r) - lower.height(r);
        if let Some((rp, gp)) = prev {
            area += 0.5 * (gap + gp) * (r - rp);
        }
        prev = Some((r, gap));
    }
    area
}

/// The cut polyline with its optional wall points before and after.
struct CutView<'a> {
    head: Option<[f64; 2]>,
    body: &'a [[f64; 2]],
    tail: Option<[f64; 2]>,
}

impl CutView<'_> {
    fn len(&self) -> usize {
        self.body.len() + usize::from(self.head.is_some()) + usize::from(self.tail.is_some())
    }

    fn get(&self, k: usize) -> [f64; 2] {
        let k = match self.head {
            Some(h) if k == 0 => return h,
            Some(_) => k - 1,
            None => k,
        };
        match self.tail {
            Some(t) if k == self.body.len() => t,
            _ => self.body[k],
        }
    }

    /// Linear interpolation for `r` inside the range (clamped outside).
    fn height(&self, r: f64) -> f64 {
        let n = self.len();
        // First k with r_k >= r, by bisection.
        let (mut a, mut b) = (0, n);
        while a < b {
            let m = (a + b) / 2;
            if self.get(m)[0] < r {
                a = m + 1;
            } else {
                b = m;
            }
        }
        if a == 0 {
            return self.get(0)[1];
        }
        if a == n {
            return self.get(n - 1)[1];
        }
        let (p, q) = (self.get(a - 1), self.get(a));
        p[1] + (q[1] - p[1]) * (r - p[0]) / (q[0] - p[0])
    }
}

/// Output polyline of [`Terrain::lower`], simplified when it fills up.
struct Buffer<const P: usize> {
    pts: [[f64; 2]; P],
    len: usize,
}

impl<const P: usize> Buffer<P> {
    /// Vertical distance of point `k` from the chord of `k - 1` and `k + 1`.
    fn deviation(&self, k: usize) -> f64 {
        let (a, p, b) = (self.pts[k - 1], self.pts[k], self.pts[k + 1]);
        let chord = a[1] + (b[1] - a[1]) * (p[0] - a[0]) / (b[0] - a[0]);
        libm::fabs(p[1] - chord)
    }

    fn remove(&mut self, k: usize) {
        self.pts.copy_within(k + 1..self.len, k);
        self.len -= 1;
    }

    fn push(&mut self, p: [f64; 2]) -> Result<(), TerrainError> {
        if self.len > 0 && p[0] <= self.pts[self.len - 1][0] {
            // Same r up to rounding: the function value is the same point.
            // (A NaN passes and is caught by the finiteness check in `lower`.)
            return Ok(());
        }
        if self.len == P {
            // Drop the interior point nearest to its chord (never the last
            // one: later points still attach to it).
            let best = (1..self.len.saturating_sub(1))
                .map(|k| (k, self.deviation(k)))
                .min_by(|x, y| x.1.total_cmp(&y.1));
            match best {
                Some((k, dev)) if dev <= SIMPLIFY_TOLERANCE => self.remove(k),
                _ => return Err(TerrainError::TooManyPoints { capacity: P }),
            }
        }
        self.pts[self.len] = p;
        self.len += 1;
        Ok(())
    }

    /// Drops every interior point within [`COLLINEAR_TOLERANCE`] of the
    /// chord of its neighbours.
    fn drop_collinear(&mut self) {
        let mut k = 1;
        while k + 1 < self.len {
            if self.deviation(k) <= COLLINEAR_TOLERANCE {
                self.remove(k);
            } else {
                k += 1;
            }
        }
    }
}

/// The C1-smoothed view of a [`Terrain`] ([`Terrain::smooth_height`]) as a
/// [`Surface`] for the soil model.
#[derive(Debug, Clone, Copy)]
pub struct SmoothedTerrain<'a, const P: usize> {
    terrain: &'a Terrain<P>,
    width: f64,
}

impl<'a, const P: usize> SmoothedTerrain<'a, P> {
    /// Rounds every kink of `terrain` over `width` (m) in total.
    pub fn new(terrain: &'a Terrain<P>, width: f64) -> Self {
        Self { terrain, width }
    }
}

impl<const P: usize> Surface for SmoothedTerrain<'_, P> {
    fn height_slope(&self, r: f64) -> (f64, f64) {
        self.terrain.smooth_height(r, self.width)
    }

    /// Each rounding quadratic is convex or concave between two points of
    /// the raw profile at most `width / 2` from its kink, and lies below
    /// the higher of them or below the kink: the raw profile's maximum over
    /// the range widened by `width / 2` bounds it.
    fn max_height(&self, r_lo: f64, r_hi: f64) -> f64 {
        let pad = if self.width > 0.0 {
            self.width / 2.0
        } else {
            0.0
        };
        self.terrain.max_height(r_lo - pad, r_hi + pad)
    }
}

impl<const P: usize> Surface for Terrain<P> {
    fn height_slope(&self, r: f64) -> (f64, f64) {
        if r.is_nan() {
            return (f64::NAN, f64::NAN);
        }
        self.height_slope_on(r, self.segment(r))
    }

    /// Exact: the larger end value or a breakpoint inside the range.
    fn max_height(&self, r_lo: f64, r_hi: f64) -> f64 {
        if r_lo.partial_cmp(&r_hi).is_none_or(|o| o.is_gt()) {
            return f64::INFINITY;
        }
        let inside = self
            .points()
            .iter()
            .filter(|p| p[0] > r_lo && p[0] < r_hi)
            .fold(f64::NEG_INFINITY, |m, p| m.max(p[1]));
        self.height(r_lo).max(self.height(r_hi)).max(inside)
    }
}

/// `2..` finite points, `r` strictly increasing.
fn validate(points: &[[f64; 2]]) -> Result<(), TerrainError> {
    if points.len() < 2 {
        return Err(TerrainError::TooFewPoints);
    }
    for (i, p) in points.iter().enumerate() {
        if !(p[0].is_finite() && p[1].is_finite()) {
            return Err(TerrainError::NonFinite { index: i });
        }
        if i > 0 && p[0] <= points[i - 1][0] {
            return Err(TerrainError::NotIncreasing { index: i });
        }
    }
    Ok(())
}
