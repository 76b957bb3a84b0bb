//! Uniform-grid broad phase: all pairs of overlapping axis-aligned boxes.
//!
//! Each box is entered into every cell it touches (cells are keyed, sorted, and scanned in
//! runs); a pair is reported only from the cell that holds the minimum corner of the two
//! boxes' intersection, so it is found exactly once. Boxes spanning more than
//! [`MAX_CELLS_PER_BOX`] cells are tested against every box instead. The output is sorted, so
//! it does not depend on the thread count.

use rayon::prelude::*;

use crate::math::{Real, Vec3};

/// Boxes touching more cells than this are handled by brute force.
pub const MAX_CELLS_PER_BOX: u64 = 4096;

/// An axis-aligned box (closed: boxes that touch overlap).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Minimum corner.
    pub min: Vec3,
    /// Maximum corner.
    pub max: Vec3,
}

impl Aabb {
    /// The smallest box holding `points` (an empty slice gives an inverted box).
    pub fn of_points(points: &[Vec3]) -> Self {
        points.iter().fold(
            Self {
                min: Vec3::splat(Real::INFINITY),
                max: Vec3::splat(Real::NEG_INFINITY),
            },
            |b, &p| Self {
                min: b.min.min(p),
                max: b.max.max(p),
            },
        )
    }

    /// The box grown by `r` on every side.
    pub fn inflated(self, r: Real) -> Self {
        Self {
            min: self.min - Vec3::splat(r),
            max: self.max + Vec3::splat(r),
        }
    }

    /// Whether the two closed boxes share a point.
    pub fn overlaps(&self, other: &Self) -> bool {
        self.min.cmple(other.max).all() && other.min.cmple(self.max).all()
    }

    /// Whether the closed box holds `p`.
    #[inline]
    pub fn contains(&self, p: Vec3) -> bool {
        self.min.cmple(p).all() && p.cmple(self.max).all()
    }

    /// The smallest box holding both.
    #[inline]
    pub fn union(self, other: Self) -> Self {
        Self {
            min: self.min.min(other.min),
            max: self.max.max(other.max),
        }
    }

    /// The Euclidean distance between the two boxes (0 when they overlap): a lower bound of
    /// the distance between any point of one and any point of the other.
    #[inline]
    pub fn distance(&self, other: &Self) -> Real {
        let gap = (self.min - other.max)
            .max(other.min - self.max)
            .max(Vec3::ZERO);
        gap.length()
    }

    /// The largest distance between a point of one box and a point of the other.
    #[inline]
    pub fn farthest(&self, other: &Self) -> Real {
        (self.max - other.min)
            .abs()
            .max((other.max - self.min).abs())
            .length()
    }

    /// The largest side length.
    pub fn extent(&self) -> Real {
        (self.max - self.min).max_element()
    }

    /// The centre.
    #[inline]
    pub fn centre(&self) -> Vec3 {
        (self.min + self.max) * 0.5
    }
}

/// A cell size suited to `boxes`: their mean largest side (at least a tiny positive value).
pub fn default_cell_size(boxes: &[Aabb]) -> Real {
    if boxes.is_empty() {
        return 1.0;
    }
    let mean = boxes.iter().map(Aabb::extent).sum::<Real>() / boxes.len() as Real;
    if mean > 0.0 && mean.is_finite() {
        mean
    } else {
        1.0
    }
}

/// All pairs `(i, j)`, `i < j`, of overlapping boxes, sorted.
///
/// # Arguments
/// `boxes` — the boxes (finite); `cell` — the grid's cell size (> 0; see
/// [`default_cell_size`]); it is enlarged when the grid would need more than 2²⁰ cells per axis.
pub fn overlapping_pairs(boxes: &[Aabb], cell: Real) -> Vec<(u32, u32)> {
    pairs_where(boxes, cell, |_, _| true)
}

/// All pairs `(i, j)` of a box `a[i]` overlapping a box `b[j]`, sorted.
pub fn overlapping_pairs_between(a: &[Aabb], b: &[Aabb], cell: Real) -> Vec<(u32, u32)> {
    let na = a.len() as u32;
    let all: Vec<Aabb> = a.iter().chain(b).copied().collect();
    let mut pairs: Vec<(u32, u32)> = pairs_where(&all, cell, |i, j| i < na && j >= na)
        .into_iter()
        .map(|(i, j)| (i, j - na))
        .collect();
    pairs.sort_unstable();
    pairs
}

const AXIS_BITS: u32 = 20;

fn pairs_where(
    boxes: &[Aabb],
    cell: Real,
    keep: impl Fn(u32, u32) -> bool + Sync,
) -> Vec<(u32, u32)> {
    if boxes.len() < 2 {
        return Vec::new();
    }
    let world = boxes.iter().fold(boxes[0], |w, b| w.union(*b));
    let max_cells = (1u64 << AXIS_BITS) as Real - 2.0;
    let cell = if cell > 0.0 && cell.is_finite() {
        cell
    } else {
        1.0
    }
    .max(world.extent() / max_cells);
    let origin = world.min;
    let index = |x: Real, o: Real| (((x - o) / cell).floor().max(0.0) as u64).min(max_cells as u64);
    let cell_of = |p: Vec3| {
        [
            index(p.x, origin.x),
            index(p.y, origin.y),
            index(p.z, origin.z),
        ]
    };
    let key = |c: [u64; 3]| (c[0] << (2 * AXIS_BITS)) | (c[1] << AXIS_BITS) | c[2];

    let mut big = Vec::new();
    let mut entries: Vec<(u64, u32)> = Vec::new();
    for (i, b) in boxes.iter().enumerate() {
        let (lo, hi) = (cell_of(b.min), cell_of(b.max));
        let count = (hi[0] - lo[0] + 1) * (hi[1] - lo[1] + 1) * (hi[2] - lo[2] + 1);
        if count > MAX_CELLS_PER_BOX {
            big.push(i as u32);
            continue;
        }
        for x in lo[0]..=hi[0] {
            for y in lo[1]..=hi[1] {
                for z in lo[2]..=hi[2] {
                    entries.push((key([x, y, z]), i as u32));
                }
            }
        }
    }
    entries.par_sort_unstable();
    let mut runs = Vec::new();
    let mut start = 0;
    for k in 1..=entries.len() {
        if k == entries.len() || entries[k].0 != entries[start].0 {
            if k - start > 1 {
                runs.push(start..k);
            }
            start = k;
        }
    }
    let mut pairs: Vec<(u32, u32)> = runs
        .into_par_iter()
        .flat_map_iter(|run| {
            let run = &entries[run];
            let here = run[0].0;
            let mut found = Vec::new();
            for (a, &(_, i)) in run.iter().enumerate() {
                for &(_, j) in &run[a + 1..] {
                    let (i, j) = (i.min(j), i.max(j));
                    if !keep(i, j) {
                        continue;
                    }
                    let (bi, bj) = (&boxes[i as usize], &boxes[j as usize]);
                    if bi.overlaps(bj) && key(cell_of(bi.min.max(bj.min))) == here {
                        found.push((i, j));
                    }
                }
            }
            found
        })
        .collect();
    // Boxes too big for the grid: against everything (pairs of two big boxes once).
    let is_big = {
        let mut flags = vec![false; boxes.len()];
        for &i in &big {
            flags[i as usize] = true;
        }
        flags
    };
    let extra: Vec<(u32, u32)> = big
        .par_iter()
        .flat_map_iter(|&i| {
            let bi = boxes[i as usize];
            let is_big = &is_big;
            let keep = &keep;
            (0..boxes.len() as u32).filter_map(move |j| {
                if j == i || (is_big[j as usize] && j < i) || !bi.overlaps(&boxes[j as usize]) {
                    return None;
                }
                let (a, b) = (i.min(j), i.max(j));
                keep(a, b).then_some((a, b))
            })
        })
        .collect();
    pairs.extend(extra);
    pairs.par_sort_unstable();
    pairs
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::distance::test_support::Rng;

    fn brute(boxes: &[Aabb]) -> Vec<(u32, u32)> {
        let mut p = Vec::new();
        for i in 0..boxes.len() {
            for j in i + 1..boxes.len() {
                if boxes[i].overlaps(&boxes[j]) {
                    p.push((i as u32, j as u32));
                }
            }
        }
        p
    }

    #[test]
    fn matches_brute_force_with_big_and_touching_boxes() {
        let mut rng = Rng(17);
        let mut boxes: Vec<Aabb> = (0..400)
            .map(|_| {
                let c = 5.0 * rng.vec();
                Aabb::of_points(&[c, c + 0.3 * rng.vec()])
            })
            .collect();
        // One huge box, two boxes touching at a face, a degenerate (point) box.
        boxes.push(Aabb::of_points(&[Vec3::splat(-6.0), Vec3::splat(6.0)]));
        boxes.push(Aabb::of_points(&[
            Vec3::new(10.0, 0.0, 0.0),
            Vec3::new(11.0, 1.0, 1.0),
        ]));
        boxes.push(Aabb::of_points(&[
            Vec3::new(11.0, 0.5, 0.5),
            Vec3::new(12.0, 1.0, 1.0),
        ]));
        boxes.push(Aabb::of_points(&[Vec3::new(12.0, 1.0, 1.0)]));
        for cell in [0.05, 0.3, default_cell_size(&boxes), 100.0] {
            assert_eq!(
                overlapping_pairs(&boxes, cell),
                brute(&boxes),
                "cell {cell}"
            );
        }
        let (a, b) = boxes.split_at(150);
        let mut expected = Vec::new();
        for (i, x) in a.iter().enumerate() {
            for (j, y) in b.iter().enumerate() {
                if x.overlaps(y) {
                    expected.push((i as u32, j as u32));
                }
            }
        }
        assert_eq!(overlapping_pairs_between(a, b, 0.3), expected);
    }
}
