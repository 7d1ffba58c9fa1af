//! A fixed-size reachability map over (r, z, heading), built once from the
//! model by the planar IK.
//!
//! The grid covers the tip's workspace box `[r_min, r_max] x [z_min, z_max]`
//! (found by sampling the joint range) in `NR x NZ` cells and the heading
//! circle `[HEADING_START, HEADING_START + 2 pi)` in `NH <= 64` sectors. Each
//! (r, z) cell stores one `u64` whose bit `k` says "some pose with the tip in
//! this cell and the heading in sector `k` is inside the joint limits"
//! (boom, stick and bucket; the swing is free). A cell is marked when the
//! IK succeeds at any of its corners or at its centre (corner samples are
//! shared by the 8 adjacent cells), so the map slightly over-approximates
//! the reachable set near its boundary: a clear bit means unreachable (up to
//! the sampling), a set bit still needs the exact IK. Memory:
//! [`ReachabilityMap::BYTES`] `= 8 NR NZ` bytes plus four bounds.

use core::f64::consts::{PI, TAU};

use super::ik::PlanarArm;
use crate::model::Model;

/// Start of the heading window, rad (-315 deg): the dig's headings
/// (-60 .. -300 deg, clockwise from the entry to the lift) lie inside it
/// without wrapping.
pub const HEADING_START: f64 = -1.75 * PI;

/// A reachable heading interval `[lo, hi]` at one (r, z) cell, rad, with
/// `HEADING_START <= lo < HEADING_START + 2 pi` and `lo <= hi <= lo + 2 pi`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadingRange {
    /// Lower end, rad.
    pub lo: f64,
    /// Upper end, rad.
    pub hi: f64,
}

impl HeadingRange {
    /// Whether heading `h` (any multiple of 2 pi) lies inside.
    pub fn contains(&self, h: f64) -> bool {
        if !h.is_finite() {
            return false;
        }
        let x = self.lo + libm::fmod(libm::fmod(h - self.lo, TAU) + TAU, TAU);
        x <= self.hi
    }
}

/// Reachability of (r, z, heading) in `NR x NZ x NH` cells (`NH <= 64`).
#[derive(Debug, Clone)]
pub struct ReachabilityMap<const NR: usize, const NZ: usize, const NH: usize> {
    cells: [[u64; NZ]; NR],
    r_min: f64,
    r_max: f64,
    z_min: f64,
    z_max: f64,
}

/// The map the planner uses: 48 x 48 cells over the workspace (about
/// 0.2 m x 0.35 m for the reference machine) and 64 heading sectors of
/// 5.6 deg; 18 432 bytes of bits.
pub type DefaultReachabilityMap = ReachabilityMap<48, 48, 64>;

/// Samples per joint when the workspace box is searched.
const BOX_SAMPLES: usize = 24;
/// Padding of the workspace box, m.
const BOX_PAD: f64 = 0.25;

impl<const NR: usize, const NZ: usize, const NH: usize> ReachabilityMap<NR, NZ, NH> {
    const SHAPE_OK: () = assert!(NR > 0 && NZ > 0 && NH > 0 && NH <= 64);

    /// Bytes of the bit grid, `8 NR NZ` (the whole struct adds 32 bytes of
    /// bounds).
    pub const BYTES: usize = 8 * NR * NZ;

    /// Builds the map: `(NR + 1)(NZ + 1) NH` corner and `NR NZ NH` centre
    /// IK solutions, no allocation.
    pub fn build(model: &Model) -> Self {
        #[allow(clippy::let_unit_value)]
        let () = Self::SHAPE_OK;
        let arm = PlanarArm::new(model);
        let lim = &model.limits;
        // Workspace box by sampling the joint range.
        let (mut r0, mut r1, mut z0, mut z1) =
            (f64::INFINITY, 0.0f64, f64::INFINITY, f64::NEG_INFINITY);
        let n = BOX_SAMPLES;
        for a in 0..=n {
            for b in 0..=n {
                for c in 0..=n {
                    let f = |j: usize, i: usize| {
                        lim[j].q_min + (lim[j].q_max - lim[j].q_min) * i as f64 / n as f64
                    };
                    let p = arm.pose(&[0.0, f(1, a), f(2, b), f(3, c)]).tip;
                    r0 = r0.min(p[0]);
                    r1 = r1.max(p[0]);
                    z0 = z0.min(p[1]);
                    z1 = z1.max(p[1]);
                }
            }
        }
        let mut map = Self {
            cells: [[0; NZ]; NR],
            r_min: (r0 - BOX_PAD).max(0.0),
            r_max: r1 + BOX_PAD,
            z_min: z0 - BOX_PAD,
            z_max: z1 + BOX_PAD,
        };
        if !(map.r_min.is_finite()
            && map.r_max.is_finite()
            && map.z_min.is_finite()
            && map.z_max.is_finite())
        {
            // A degenerate model: an empty map (every query false).
            map.r_min = 0.0;
            map.r_max = 0.0;
            map.z_min = 0.0;
            map.z_max = 0.0;
            return map;
        }
        let dr = (map.r_max - map.r_min) / NR as f64;
        let dz = (map.z_max - map.z_min) / NZ as f64;
        let dh = TAU / NH as f64;
        let ok = |r: f64, z: f64, h: f64| -> bool {
            match arm.solve([r, z], h) {
                Ok(q) => (0..3).all(|i| q[i] >= lim[i + 1].q_min && q[i] <= lim[i + 1].q_max),
                Err(_) => false,
            }
        };
        let top = if NH == 64 { u64::MAX } else { (1u64 << NH) - 1 };
        // Corners: vertex (i, j) with heading vertices k; sector k is marked
        // when vertex k or k + 1 (mod NH) is reachable.
        for i in 0..=NR {
            for j in 0..=NZ {
                let (r, z) = (map.r_min + i as f64 * dr, map.z_min + j as f64 * dz);
                let mut m = 0u64;
                for k in 0..NH {
                    if ok(r, z, HEADING_START + k as f64 * dh) {
                        m |= 1 << k;
                    }
                }
                let sectors = (m | (m >> 1) | ((m & 1) << (NH - 1))) & top;
                for (ci, cj) in [(i, j), (i, j + 1), (i + 1, j), (i + 1, j + 1)] {
                    if ci >= 1 && cj >= 1 && ci <= NR && cj <= NZ {
                        map.cells[ci - 1][cj - 1] |= sectors;
                    }
                }
            }
        }
        // Centres.
        for i in 0..NR {
            for j in 0..NZ {
                let (r, z) = (
                    map.r_min + (i as f64 + 0.5) * dr,
                    map.z_min + (j as f64 + 0.5) * dz,
                );
                for k in 0..NH {
                    if ok(r, z, HEADING_START + (k as f64 + 0.5) * dh) {
                        map.cells[i][j] |= 1 << k;
                    }
                }
            }
        }
        map
    }

    /// The workspace box `[r_min, r_max, z_min, z_max]`, m.
    pub fn bounds(&self) -> [f64; 4] {
        [self.r_min, self.r_max, self.z_min, self.z_max]
    }

    /// Cell of (r, z), if inside the box.
    fn cell(&self, r: f64, z: f64) -> Option<u64> {
        let u = (r - self.r_min) / (self.r_max - self.r_min);
        let v = (z - self.z_min) / (self.z_max - self.z_min);
        if !((0.0..1.0).contains(&u) && (0.0..1.0).contains(&v)) {
            return None;
        }
        let i = ((u * NR as f64) as usize).min(NR - 1);
        let j = ((v * NZ as f64) as usize).min(NZ - 1);
        Some(self.cells[i][j])
    }

    /// Heading sector of `h` (any multiple of 2 pi), if finite.
    fn sector(h: f64) -> Option<usize> {
        if !h.is_finite() {
            return None;
        }
        let x = libm::fmod(libm::fmod(h - HEADING_START, TAU) + TAU, TAU);
        Some(((x / TAU * NH as f64) as usize).min(NH - 1))
    }

    /// Whether the cell of (r, z, heading) is marked reachable (false for
    /// NaN or a point outside the box).
    pub fn reachable(&self, r: f64, z: f64, heading: f64) -> bool {
        match (self.cell(r, z), Self::sector(heading)) {
            (Some(m), Some(k)) => m & (1 << k) != 0,
            _ => false,
        }
    }

    /// Whether any heading is marked at (r, z).
    pub fn reachable_any(&self, r: f64, z: f64) -> bool {
        self.cell(r, z).is_some_and(|m| m != 0)
    }

    /// The longest run of reachable heading sectors at (r, z) (circular),
    /// as an interval of sector edges; `None` if nothing is reachable there.
    pub fn heading_range(&self, r: f64, z: f64) -> Option<HeadingRange> {
        let m = self.cell(r, z)?;
        if m == 0 {
            return None;
        }
        let dh = TAU / NH as f64;
        let bit = |k: usize| m & (1 << (k % NH)) != 0;
        if (0..NH).all(bit) {
            return Some(HeadingRange {
                lo: HEADING_START,
                hi: HEADING_START + TAU,
            });
        }
        // Runs start after a clear bit; scan every start once.
        let (mut best_start, mut best_len) = (0, 0);
        for s in 0..NH {
            if bit(s) && !bit(s + NH - 1) {
                let mut len = 0;
                while len < NH && bit(s + len) {
                    len += 1;
                }
                if len > best_len {
                    best_start = s;
                    best_len = len;
                }
            }
        }
        let lo = HEADING_START + best_start as f64 * dh;
        Some(HeadingRange {
            lo,
            hi: lo + best_len as f64 * dh,
        })
    }
}
