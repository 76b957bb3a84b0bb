//! Time-of-impact clamping (Algorithm 2, lines 4–18), iterated until the move is certified.
//!
//! Given an intersection-free configuration `start` and a proposed `end`, every candidate pair
//! is swept with Additive CCD; each vertex of a colliding pair is pulled back along its own
//! segment to the earliest time of impact of its pairs, `x ← start + t (end − start)`.
//! Clamping one vertex changes the trajectories of its other pairs, so the sweep repeats over
//! the pairs that still collide; after [`MAX_ROUNDS`] rounds the vertices of pairs that still
//! collide are put back at `start` (where they are known to be safe). The result is a
//! configuration reached from `start` without any primitive pair coming closer than its
//! separation — the guarantee does not depend on how many rounds ran.
//!
//! The separation asked of a pair ([`separation_for`]) is ξ/2 normally; a pair that earlier
//! clamps left closer than ξ may approach to half its distance `d₀` at `start`, but not below
//! the floor ξ/20. A pair already below the floor (only input or the rest-fitted thickness of
//! a crumpling membrane put it there) may move apart — its path may dip to `d₀/2` — but not
//! end closer than `d₀`; otherwise its vertices stay at `start`. So repeated clamps cannot
//! squeeze a pair to nothing (halving at every clamp did: 1e-11 m in a six-layer pile; a tenth
//! per clamp below the floor still gave 6e-9 m).

use crate::contact::ccd::AccdOptions;
use crate::contact::pairs::ContactPair;
use crate::math::{Real, Vec3};
use rayon::prelude::*;

/// Rounds of re-sweeping before colliding vertices are put back at `start`.
pub const MAX_ROUNDS: usize = 6;

/// What a clamp did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ClampOutcome {
    /// Vertices moved back (counted once per round they were moved).
    pub clamped: usize,
    /// Whether `end` is now certified (false only when `threshold` deferred some vertex, or a
    /// pair of only kinematic vertices collides).
    pub certified: bool,
    /// Pairs that could not be resolved (all their free vertices already at `start`, or a
    /// start distance of zero).
    pub unresolved: usize,
    /// Sweeps run.
    pub rounds: usize,
}

/// Clamps `end` so that the move from `start` is collision-free for `pairs` (module docs).
///
/// # Arguments
/// - `pairs` — candidate pairs valid for every position on the segments (broad phase);
///   `live` — the indices of those that may collide (a conservative filter, e.g.
///   [`all_pairs`] or the solver's distance bounds).
/// - `start` — an intersection-free configuration; `end` — the proposal, clamped in place.
/// - `kinematic` — vertices whose motion is prescribed (never clamped).
/// - `threshold` — Algorithm 2's line 14: a vertex whose time of impact is at or below it is
///   left where it is (the barrier is left to separate it) and the result is not certified;
///   0 always clamps.
pub fn clamp_to_time_of_impact(
    pairs: &[ContactPair],
    live: Vec<u32>,
    start: &[Vec3],
    end: &mut [Vec3],
    kinematic: &[bool],
    threshold: Real,
) -> ClampOutcome {
    let options = AccdOptions::default();
    let short_search = AccdOptions {
        max_iterations: 1000,
        ..options
    };
    let mut outcome = ClampOutcome {
        certified: true,
        ..Default::default()
    };
    let mut live = live;
    let mut deferred: Vec<bool> = Vec::new();
    let mut toi: Vec<Real> = Vec::new();
    while !live.is_empty() {
        let end_ref: &[Vec3] = end;
        let hits: Vec<(u32, Real)> = live
            .par_iter()
            .filter_map(|&i| {
                let p = &pairs[i as usize];
                let d0 = p.distance(start);
                if d0 <= 0.0 {
                    return Some((i, Real::NAN));
                }
                let floor = SEPARATION_FLOOR * p.barrier.thickness;
                if d0 < floor {
                    // below the floor a pair may move apart but not end closer (module docs)
                    // (a short search: an unresolved one counts as a dip)
                    let dips = p
                        .time_of_impact(start, end_ref, 0.5 * d0, &short_search)
                        .is_some();
                    return (dips || p.distance(end_ref) < d0).then_some((i, 0.0));
                }
                let xi = separation_for(p.barrier.thickness, d0);
                p.time_of_impact(start, end_ref, xi, &options)
                    .map(|t| (i, t))
            })
            .collect();
        if hits.is_empty() {
            break;
        }
        outcome.rounds += 1;
        if toi.is_empty() {
            toi = vec![1.0; start.len()];
            deferred = vec![false; start.len()];
        }
        let give_up = outcome.rounds > MAX_ROUNDS;
        let mut next = Vec::with_capacity(hits.len());
        for &(i, t) in &hits {
            let p = &pairs[i as usize];
            let free: Vec<usize> = p
                .vertices
                .iter()
                .map(|&v| v as usize)
                .filter(|&v| !kinematic[v] && end[v] != start[v])
                .collect();
            if t.is_nan() || free.is_empty() {
                // touching at the start, or only prescribed motion left: nothing to clamp
                outcome.unresolved += 1;
                outcome.certified = false;
                continue;
            }
            let t = if give_up { 0.0 } else { t };
            for v in free {
                toi[v] = toi[v].min(t);
            }
            next.push(i);
        }
        // apply the clamps (each touched vertex once)
        for &i in &next {
            for &v in &pairs[i as usize].vertices {
                let v = v as usize;
                let t = toi[v];
                if t >= 1.0 {
                    continue;
                }
                toi[v] = 1.0;
                if threshold > 0.0 && t <= threshold && !give_up {
                    deferred[v] = true;
                    continue;
                }
                end[v] = start[v] + (end[v] - start[v]) * t;
                outcome.clamped += 1;
            }
        }
        // pairs with a deferred vertex are left to the barrier
        next.retain(|&i| {
            let skip = pairs[i as usize]
                .vertices
                .iter()
                .any(|&v| deferred[v as usize]);
            if skip {
                outcome.certified = false;
            }
            !skip
        });
        // the clamped vertices' other pairs may now collide: sweep all live pairs touching
        // a vertex clamped in this round (a superset: simply keep the live list)
        if next.is_empty() {
            break;
        }
        live.retain(|&i| {
            !pairs[i as usize]
                .vertices
                .iter()
                .any(|&v| deferred[v as usize])
        });
    }
    outcome
}

/// Below `SEPARATION_FLOOR × ξ` a pair may not end closer than it started.
pub const SEPARATION_FLOOR: Real = 0.05;

/// The separation the clamp keeps for a pair of thickness `xi` at distance `d0 ≥ ξ/20`
/// (module docs): `min(ξ/2, max(d₀/2, ξ/20))`, never above `d₀`.
#[inline]
pub fn separation_for(xi: Real, d0: Real) -> Real {
    (0.5 * xi).min((0.5 * d0).max(SEPARATION_FLOOR * xi))
}

/// Every index of `pairs` (no filtering).
pub fn all_pairs(pairs: &[ContactPair]) -> Vec<u32> {
    (0..pairs.len() as u32).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contact::barrier::Barrier;
    use crate::contact::certify::triangles_intersect;
    use crate::contact::pairs::PairKind;

    fn pair(kind: PairKind, vertices: [u32; 4]) -> ContactPair {
        ContactPair {
            kind,
            vertices,
            barrier: Barrier {
                thickness: 0.01,
                support: 0.04,
                separation: 0.1,
            },
            friction: 0.0,
            weight: 1.0,
        }
    }

    #[test]
    fn the_separation_is_below_the_start_distance_and_has_a_floor() {
        let xi = 1.0;
        assert_eq!(separation_for(xi, 3.0), 0.5);
        assert_eq!(separation_for(xi, 0.6), 0.3);
        assert_eq!(separation_for(xi, 0.08), 0.05);
        for k in 50..1000 {
            let d0 = k as Real * 1e-3;
            let s = separation_for(xi, d0);
            assert!(s >= 0.05 && s <= d0, "{d0}: {s}");
        }
    }

    #[test]
    fn below_the_floor_a_pair_may_separate_but_not_approach() {
        // vertex 1e-4 above a triangle of thickness 0.01 (floor 5e-4)
        let start = vec![
            Vec3::new(0.2, 1e-4, 0.2),
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 0.0, 1.0),
        ];
        let pairs = [pair(PairKind::VertexTriangle, [0, 1, 2, 3])];
        let mut closer = start.clone();
        closer[0].y = 0.5e-4;
        clamp_to_time_of_impact(
            &pairs,
            all_pairs(&pairs),
            &start,
            &mut closer,
            &[false; 4],
            0.0,
        );
        assert_eq!(closer[0], start[0], "approached below the floor");
        let mut apart = start.clone();
        apart[0] += Vec3::new(0.01, 0.002, 0.0);
        let wanted = apart.clone();
        clamp_to_time_of_impact(
            &pairs,
            all_pairs(&pairs),
            &start,
            &mut apart,
            &[false; 4],
            0.0,
        );
        assert_eq!(apart, wanted, "a separating move was clamped");
    }

    #[test]
    fn a_vertex_shot_through_a_triangle_stops_in_front_of_it() {
        // triangle in the plane y = 0, vertex from y = 1 to y = −1 through its middle
        let start = vec![
            Vec3::new(0.2, 1.0, 0.2),
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 0.0, 1.0),
        ];
        let mut end = start.clone();
        end[0].y = -1.0;
        let pairs = [pair(PairKind::VertexTriangle, [0, 1, 2, 3])];
        let out = clamp_to_time_of_impact(
            &pairs,
            all_pairs(&pairs),
            &start,
            &mut end,
            &[false; 4],
            0.0,
        );
        assert!(out.certified && out.clamped >= 1, "{out:?}");
        // stopped above the separation ξ/2 = 5 mm, below the start
        assert!(end[0].y >= 0.005 && end[0].y < 1.0, "{:?}", end[0]);
        let tri = [end[1], end[2], end[3]];
        assert!(!triangles_intersect(&tri, &[end[0], end[0], end[0]]));
    }

    #[test]
    fn a_kinematic_triangle_pushes_nothing_and_a_free_one_is_clamped_too() {
        let start = vec![
            Vec3::new(0.2, 0.0, 0.2),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
            Vec3::new(0.0, 1.0, 1.0),
        ];
        // triangle moves down through the resting vertex
        let mut end = start.clone();
        for p in &mut end[1..] {
            p.y = -1.0;
        }
        let pairs = [pair(PairKind::VertexTriangle, [0, 1, 2, 3])];
        let mut free = end.clone();
        let out = clamp_to_time_of_impact(
            &pairs,
            all_pairs(&pairs),
            &start,
            &mut free,
            &[false; 4],
            0.0,
        );
        assert!(out.certified);
        assert!(free[1].y > 0.0 && free[0] == start[0]);
        // with the triangle prescribed, the vertex (not moving) cannot be clamped: reported
        let out = clamp_to_time_of_impact(
            &pairs,
            all_pairs(&pairs),
            &start,
            &mut end,
            &[false, true, true, true],
            0.0,
        );
        assert!(!out.certified && out.unresolved == 1, "{out:?}");
    }

    #[test]
    fn crossing_edges_are_stopped_and_a_threshold_defers() {
        let start = vec![
            Vec3::new(-1.0, 0.5, 0.0),
            Vec3::new(1.0, 0.5, 0.0),
            Vec3::new(0.0, 0.0, -1.0),
            Vec3::new(0.0, 0.0, 1.0),
        ];
        let mut end = start.clone();
        end[0].y = -0.5;
        end[1].y = -0.5;
        let pairs = [pair(PairKind::EdgeEdge, [0, 1, 2, 3])];
        let mut deferred = end.clone();
        let out = clamp_to_time_of_impact(
            &pairs,
            all_pairs(&pairs),
            &start,
            &mut end,
            &[false; 4],
            0.0,
        );
        assert!(out.certified);
        assert!(end[0].y > 0.0 && end[0].y < 0.5);
        // impact near t = 0.5 ≤ threshold 0.9: left to the barrier, not certified
        let out = clamp_to_time_of_impact(
            &pairs,
            all_pairs(&pairs),
            &start,
            &mut deferred,
            &[false; 4],
            0.9,
        );
        assert!(!out.certified);
        assert_eq!(deferred[0].y, -0.5);
    }

    #[test]
    fn chains_of_clamps_terminate_safely() {
        // a column of vertices falling through a stack of triangles: every clamp changes the
        // next pair's trajectory
        let mut start = Vec::new();
        let mut pairs = Vec::new();
        for k in 0..5 {
            let y = k as Real * 0.1;
            let base = start.len() as u32;
            start.extend([
                Vec3::new(0.0, y, 0.0),
                Vec3::new(1.0, y, 0.0),
                Vec3::new(0.0, y, 1.0),
            ]);
            pairs.push((base, [base, base + 1, base + 2]));
        }
        let p = start.len() as u32;
        start.push(Vec3::new(0.2, 1.0, 0.2));
        let mut all = Vec::new();
        for &(_, t) in &pairs {
            all.push(pair(PairKind::VertexTriangle, [p, t[0], t[1], t[2]]));
        }
        let mut end = start.clone();
        end[p as usize].y = -1.0;
        let out = clamp_to_time_of_impact(
            &all,
            all_pairs(&all),
            &start,
            &mut end,
            &vec![false; start.len()],
            0.0,
        );
        assert!(out.certified);
        assert!(end[p as usize].y > 0.4 + 0.004, "{:?}", end[p as usize]);
    }
}
