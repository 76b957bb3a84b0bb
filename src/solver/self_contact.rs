//! Self-contact in the time step: the local step of Algorithm 2 around the global iterations,
//! its broad phase, lagged friction, and the final CCD pass.
//!
//! Invariant: `safe` is always an intersection-free configuration reached from the step's start
//! by certified moves. Each local step
//! 1. clamps the global iterate to its time of impact from `safe` (Alg. 2 lines 4–18) — so the
//!    barrier never sees a pair that has already passed through each other;
//! 2. runs the barrier descent (Eq. 47–53) from there, on the pairs that can come within reach;
//! 3. clamps the result again from the configuration of 1 and records it as `safe`.
//!
//! The final pass clamps the step's result from the last `safe` configuration with no threshold,
//! so every frame is intersection-free whatever the iteration count, frequency or threshold.
//!
//! **Distance bounds.** Sweeping every candidate pair after every iteration would cost more
//! than the global step. Each pair keeps its distance measured at some earlier `safe`
//! configuration; each vertex keeps its `drift`, the path length `safe` has travelled, net of
//! each move's mean translation (distances do not change under a common translation). A
//! pair's distance anywhere on the segments from `safe` to a proposal `y` is then at least
//! `measured − (Σ drift now − Σ drift then) − Σ_k |y_k − safe_k − shift|` over its four
//! vertices; only pairs whose bound falls below the distance that matters (ξ/2 for the clamp,
//! the barrier's reach for the descent) are measured again, and only those are swept. A single
//! number `G` (the smallest margin over all pairs at the last full pass) skips even that pass
//! while no vertex has moved enough to use it up. All of it is conservative: a pair is never
//! skipped unless it provably cannot be within that distance.

use crate::contact::barrier::log_barrier_derivative;
use crate::contact::clamp::{clamp_to_time_of_impact, ClampOutcome};
use crate::contact::grid::Aabb;
use crate::contact::local_step::{barrier_descent, DescentScratch};
use crate::contact::pairs::{ContactPair, ContactTopology, PairGeometry};
use crate::contact::ContactParams;
use crate::math::{Real, Vec3};
use crate::model::Model;
use rayon::prelude::*;
use std::time::Instant;

mod newton;
pub use newton::{ContactBarrier, PairFriction};

use super::local::obstacle_clear_position;
use super::residual::STANDARD_GRAVITY;
use super::StepTimings;

/// State of self-contact across a step (module docs).
#[derive(Clone)]
pub struct SelfContact {
    params: ContactParams,
    topology: ContactTopology,
    /// Per-vertex query boxes of the current candidate list, and per membrane the mean
    /// position its boxes are relative to (see [`SelfContact::query`]).
    boxes: Vec<Aabb>,
    query_mean: Vec<Vec3>,
    /// How far a membrane's mean motion since the query may stray from the average of all
    /// membranes' before the list is renewed [m] (0 with one membrane).
    frame_budget: Real,
    /// First vertex of each membrane, and the vertex count.
    membrane_offsets: Vec<u32>,
    /// Candidate pairs (valid while every vertex stays in its box).
    pairs: Vec<ContactPair>,
    /// The last certified configuration.
    safe: Vec<Vec3>,
    /// Distance bounds (module docs): per pair, its distance at `safe` when last measured and
    /// the sum of its vertices' `drift` then; per vertex, the path length `safe` has moved.
    clearance: Vec<Real>,
    drift_at_clearance: Vec<Real>,
    drift: Vec<Real>,
    /// Per pair, the `safe_epoch` at which `clearance` was measured ([`STALE`]: before it
    /// changed, or unknown). A pair measured at the current `safe` need not be measured again:
    /// the filters would get the same bits.
    measured_epoch: Vec<u64>,
    /// Counts the changes of `safe` ([`SelfContact::certify`]).
    safe_epoch: u64,
    /// `newton-pcg`'s last line-search trial: its pairs within reach and their distances, which
    /// become measured clearances when the trial is accepted (`newton_accept`).
    trial_distances: Option<Vec<(u32, Real)>>,
    /// Per vertex: `drift` + distance from `safe` to the proposal being filtered.
    reach_bound: Vec<Real>,
    /// `G`: at the last full filter, the smallest `bound − (reach + slack)` over all pairs;
    /// and the largest path length of any vertex of `safe` since then. While
    /// `G > 2 (since + max motion)` no pair can be within reach: the filters are skipped.
    global_slack: Real,
    drift_since_slack: Real,
    /// `newton-pcg`'s inner barrier: where its Taylor continuation starts beyond ξ/2, as a
    /// fraction of ξ ([`newton::INNER_GAP`], halved between steps where a pair ended in it).
    inner_gap: Real,
    /// The pairs whose margin (`G`'s term) was within the cap at the last refresh of `G`, and
    /// the cap: while `2 (since + max motion)` stays below it no other pair can be within
    /// reach, so `pairs_within` scans only these (a cache: the same result as a full scan).
    close: Option<(Real, Vec<u32>)>,
    /// How far the local step's descent can move a pair's primitives towards each other [m]
    /// (0 when the solver has no local step: `newton-pcg`).
    slack: Real,
    /// Per vertex: the margin its query box is grown by [m] (see [`vertex_margins`]).
    margin: Vec<Real>,
    /// The solver's time step h [s].
    time_step: Real,
    /// The global iterate before the local step (the quadratic term's centre).
    target: Vec<Vec3>,
    near: Vec<ContactPair>,
    descent: DescentScratch,
    /// Phase times of the current step.
    pub timings: StepTimings,
    /// Pairs within reach after the last local step.
    pub active_pairs: usize,
    /// `newton_barrier`'s per-pair terms: a buffer kept across iterations at the largest size
    /// it reached (one term per pair within reach).
    barrier_terms: Vec<newton::BarrierTerm>,
    /// Whether the last local step's descent moved any vertex.
    pub descent_moved: bool,
}

/// What [`SelfContact`] carries from one step to the next (a checkpoint's share of it): the
/// broad phase (query boxes, their mean, the candidate pairs with their weights), the certified
/// configuration `safe` and the distance bounds. The rest of [`SelfContact`] is rebuilt within
/// every step or derived from the model and the settings.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SelfContactState {
    /// Per-vertex query boxes of the candidate list.
    pub boxes: Vec<Aabb>,
    /// Per membrane, the mean position its boxes are relative to.
    pub query_mean: Vec<Vec3>,
    /// How far the membranes' frames may move apart ([`SelfContact`]).
    pub frame_budget: Real,
    /// The candidate pairs.
    pub pairs: Vec<ContactPair>,
    /// The last certified configuration.
    pub safe: Vec<Vec3>,
    /// Per pair: its distance when last measured, and its vertices' summed drift then.
    pub clearance: Vec<Real>,
    /// See `clearance`.
    pub drift_at_clearance: Vec<Real>,
    /// Per vertex: the path length `safe` has moved.
    pub drift: Vec<Real>,
    /// `G` and the largest path length since it was measured (module docs).
    pub global_slack: Real,
    /// See `global_slack`.
    pub drift_since_slack: Real,
    /// `newton-pcg`'s inner barrier: where its Taylor continuation starts beyond ξ/2, as a
    /// fraction of ξ (halved between steps under load: `newton::INNER_GAP`).
    pub inner_gap: Real,
}

/// How many steps of predicted motion the query boxes cover.
const LOOK_AHEAD_STEPS: Real = 3.0;

/// The largest fraction of vertices that may have left their boxes for an incremental
/// re-query ([`SelfContact::query`]); beyond it every box is renewed.
const INCREMENTAL_FRACTION: Real = 0.25;

/// Vertices per parallel work item of the per-vertex passes.
const CHUNK: usize = 1024;

/// The largest membrane thickness [m].
fn max_thickness(model: &Model) -> Real {
    model
        .membranes
        .iter()
        .map(|m| m.thickness)
        .fold(0.0, Real::max)
}

/// For every vertex v, `update(v, slot_v, |b_v − a_v − shift|)`, in parallel chunks; returns
/// the largest of those motions.
fn apply_motion(
    slots: &mut [Real],
    a: &[Vec3],
    b: &[Vec3],
    shift: Vec3,
    update: impl Fn(usize, &mut Real, Real) + Sync,
) -> Real {
    slots
        .par_chunks_mut(CHUNK)
        .enumerate()
        .map(|(c, out)| {
            let mut largest: Real = 0.0;
            for (k, slot) in out.iter_mut().enumerate() {
                let v = c * CHUNK + k;
                let motion = (b[v] - a[v] - shift).length();
                update(v, slot, motion);
                largest = largest.max(motion);
            }
            largest
        })
        .reduce(|| 0.0, Real::max)
}

/// The mean of `x`, summed per fixed chunk and then in chunk order (the same bits on any
/// thread count).
fn mean_position(x: &[Vec3]) -> Vec3 {
    if x.is_empty() {
        return Vec3::ZERO;
    }
    let partial: Vec<Vec3> = x
        .par_chunks(CHUNK)
        .map(|c| c.iter().copied().sum())
        .collect();
    partial.iter().copied().sum::<Vec3>() / x.len() as Real
}

/// The largest distance of a membrane's frame shift from the mean of all of them.
fn frame_spread(shifts: &[Vec3]) -> Real {
    let mean = shifts.iter().copied().sum::<Vec3>() / shifts.len().max(1) as Real;
    shifts
        .iter()
        .map(|&s| (s - mean).length())
        .fold(0.0, Real::max)
}

/// `measured_epoch` of a pair not measured at the current `safe`.
const STALE: u64 = u64::MAX;

/// Keeps the elements `i` of `v` with `kept[i]`, in order.
fn retain_kept<T>(v: &mut Vec<T>, kept: &[bool]) {
    let mut k = kept.iter();
    v.retain(|_| *k.next().unwrap_or(&false));
}

/// `Σ_k values[v_k]` over the pair's four vertices.
#[inline]
fn drift_of(p: &ContactPair, values: &[Real]) -> Real {
    p.vertices.iter().map(|&v| values[v as usize]).sum()
}

/// The largest query-box margin as a fraction of the longest rest edge at a vertex.
const EDGE_MARGIN: Real = 0.1;

/// Per vertex, the margin of its query box: `min(margin × R, EDGE_MARGIN × ℓ_v)`, with `R`
/// the largest barrier reach and `ℓ_v` the longest rest edge at the vertex.
///
/// Every pair within `reach + 2 × (box motion)` of each other stays a candidate, and a pair of
/// one membrane that is close at rest has its reach cut to half its rest distance
/// (`ContactTopology::candidates`). On a mesh finer than the reach a margin of the reach would
/// keep every pair within several reaches — dozens of rest neighbours per vertex, all of them
/// scanned in every iteration (the 20K-vertex twisting cylinder: 5M candidates, none within
/// reach). Tied to the edge length, the margin keeps those out; the boxes are then left (and
/// re-queried, incrementally) more often. The margin only sets how often the list is renewed,
/// never which pairs are in reach: `boxes_hold` guards the list.
fn vertex_margins(model: &Model, topology: &ContactTopology, margin: Real) -> Vec<Real> {
    let reach = topology.max_reach;
    let mut longest = vec![0.0 as Real; model.vertex_count()];
    for &[a, b] in &topology.edges {
        let l = (model.rest_positions[a as usize] - model.rest_positions[b as usize]).length();
        for v in [a, b] {
            longest[v as usize] = longest[v as usize].max(l);
        }
    }
    longest
        .into_iter()
        .map(|l| {
            let m = margin * reach;
            if l > 0.0 {
                m.min(EDGE_MARGIN * l)
            } else {
                m
            }
        })
        .collect()
}

impl SelfContact {
    /// Self-contact for `model`, or `None` when disabled or there are no triangles.
    /// `local_step`: whether the solver runs the paper's local step (its descent moves
    /// vertices after the clamp, so the broad phase keeps pairs within the reach plus the
    /// descent's travel).
    pub fn new(
        model: &Model,
        params: &ContactParams,
        time_step: Real,
        local_step: bool,
    ) -> Option<Self> {
        if !params.enabled || model.triangles.is_empty() {
            return None;
        }
        let n = model.vertex_count();
        let topology = ContactTopology::new(model, params.barrier_support, params.separation);
        let slack = if local_step {
            2.0 * params.iterations as Real * params.separation * max_thickness(model)
        } else {
            0.0
        };
        Some(SelfContact {
            params: *params,
            margin: vertex_margins(model, &topology, params.margin),
            topology,
            boxes: vec![
                Aabb {
                    min: Vec3::ZERO,
                    max: Vec3::ZERO
                };
                n
            ],
            query_mean: vec![Vec3::ZERO; model.membranes.len()],
            frame_budget: 0.0,
            membrane_offsets: model.membrane_offsets.clone(),
            pairs: Vec::new(),
            safe: vec![Vec3::ZERO; n],
            clearance: Vec::new(),
            drift_at_clearance: Vec::new(),
            drift: vec![0.0; n],
            measured_epoch: Vec::new(),
            safe_epoch: 0,
            trial_distances: None,
            reach_bound: vec![0.0; n],
            global_slack: Real::NEG_INFINITY,
            drift_since_slack: 0.0,
            inner_gap: newton::INNER_GAP,
            close: None,
            time_step,
            slack,
            target: vec![Vec3::ZERO; n],
            near: Vec::new(),
            descent: DescentScratch::default(),
            timings: StepTimings::default(),
            active_pairs: 0,
            barrier_terms: Vec::new(),
            descent_moved: false,
        })
    }

    /// The candidate pairs of the current broad phase.
    pub fn candidates(&self) -> &[ContactPair] {
        &self.pairs
    }

    /// The state the next step starts from ([`SelfContactState`]).
    pub fn persistent_state(&self) -> SelfContactState {
        let mut state = SelfContactState::default();
        self.save_persistent_state(&mut state);
        state
    }

    /// [`Self::persistent_state`] into `out`, reusing its buffers.
    pub fn save_persistent_state(&self, out: &mut SelfContactState) {
        out.boxes.clone_from(&self.boxes);
        out.query_mean.clone_from(&self.query_mean);
        out.frame_budget = self.frame_budget;
        out.pairs.clone_from(&self.pairs);
        out.safe.clone_from(&self.safe);
        out.clearance.clone_from(&self.clearance);
        out.drift_at_clearance.clone_from(&self.drift_at_clearance);
        out.drift.clone_from(&self.drift);
        out.global_slack = self.global_slack;
        out.drift_since_slack = self.drift_since_slack;
        out.inner_gap = self.inner_gap;
    }

    /// Continues from a saved [`SelfContactState`] of the same model; refuses (keeping the
    /// current state) one whose sizes or vertex indices do not fit it.
    pub fn restore_persistent_state(&mut self, s: SelfContactState) -> Result<(), String> {
        let n = self.safe.len();
        for (name, len) in [
            ("query boxes", s.boxes.len()),
            ("certified positions", s.safe.len()),
            ("drift", s.drift.len()),
        ] {
            if len != n {
                return Err(format!(
                    "self-contact {name} for {len} vertices, the model has {n}"
                ));
            }
        }
        if s.query_mean.len() != self.query_mean.len() {
            return Err(format!(
                "self-contact query means for {} membranes, the model has {}",
                s.query_mean.len(),
                self.query_mean.len()
            ));
        }
        if s.clearance.len() != s.pairs.len() || s.drift_at_clearance.len() != s.pairs.len() {
            return Err(format!(
                "self-contact distance bounds for {} and {} pairs, the candidate list has {}",
                s.clearance.len(),
                s.drift_at_clearance.len(),
                s.pairs.len()
            ));
        }
        if let Some((i, p)) = s
            .pairs
            .iter()
            .enumerate()
            .find(|(_, p)| p.vertices.iter().any(|&v| v as usize >= n))
        {
            return Err(format!(
                "self-contact pair {i} has vertices {:?}, the model has {n}",
                p.vertices
            ));
        }
        if !(s.inner_gap >= newton::MIN_INNER_GAP && s.inner_gap <= newton::INNER_GAP) {
            return Err(format!(
                "self-contact inner barrier gap {} ξ, outside [{}, {}] ξ",
                s.inner_gap,
                newton::MIN_INNER_GAP,
                newton::INNER_GAP
            ));
        }
        self.boxes = s.boxes;
        self.query_mean = s.query_mean;
        self.frame_budget = s.frame_budget;
        self.pairs = s.pairs;
        self.safe = s.safe;
        self.clearance = s.clearance;
        self.drift_at_clearance = s.drift_at_clearance;
        self.drift = s.drift;
        self.measured_epoch = vec![STALE; self.pairs.len()];
        self.trial_distances = None;
        self.global_slack = s.global_slack;
        self.close = None;
        self.drift_since_slack = s.drift_since_slack;
        self.inner_gap = s.inner_gap;
        Ok(())
    }

    /// Starts a step from the intersection-free `start`. The candidate list is kept when the
    /// step start and the predictor lie in the boxes it was queried with (otherwise new boxes
    /// cover both).
    pub fn begin_step(&mut self, model: &Model, start: &[Vec3], predicted: &[Vec3]) {
        self.timings = StepTimings::default();
        self.certify(start);
        let clock = Instant::now();
        let hold = !self.pairs.is_empty() && self.boxes_hold(start) && self.boxes_hold(predicted);
        self.timings.broad_phase += clock.elapsed().as_secs_f64();
        if !hold {
            // boxes reaching a few steps ahead along the predicted motion, so that a moving
            // cloth is not re-queried every step
            let ahead: Vec<Vec3> = start
                .par_iter()
                .zip(predicted)
                .map(|(&x, &p)| x + (p - x) * LOOK_AHEAD_STEPS)
                .collect();
            self.query(model, &[start, predicted, &ahead]);
        }
    }

    /// Re-queries the candidates if a position of `x` (or of `safe`) left its box.
    fn ensure_boxes(&mut self, model: &Model, x: &[Vec3]) {
        let clock = Instant::now();
        let hold = self.boxes_hold(x);
        self.timings.broad_phase += clock.elapsed().as_secs_f64();
        if !hold {
            let safe = self.safe.clone(); // rare: only when a vertex left its box
            self.query(model, &[&safe, x]);
        }
    }

    /// Whether `x`, each membrane less its mean translation since the query, lies in the
    /// boxes, with the membranes' translations within the frame budget of each other.
    fn boxes_hold(&self, x: &[Vec3]) -> bool {
        let shifts = self.frame_shifts(x, &self.query_mean);
        if frame_spread(&shifts) > self.frame_budget {
            return false;
        }
        self.topology.boxes_hold(&self.boxes, x, &shifts)
    }

    /// Per membrane, the mean of `x` less `origin`.
    fn frame_shifts(&self, x: &[Vec3], origin: &[Vec3]) -> Vec<Vec3> {
        let offsets = &self.membrane_offsets;
        origin
            .iter()
            .enumerate()
            .map(|(m, &o)| mean_position(&x[offsets[m] as usize..offsets[m + 1] as usize]) - o)
            .collect()
    }

    /// New boxes around `sets` grown by the margin, and their candidate pairs. The boxes of a
    /// membrane live in the frame of its query mean (that of `sets[0]` = `safe` at the last
    /// full query): every set is moved by the difference of the membrane's mean first, so a
    /// membrane's own translation (a falling cloth, a shell shot at a target) never leaves
    /// them. Distances within a membrane do not change with it; between two membranes they
    /// change by at most the difference of their translations, which the frame budget bounds
    /// (`boxes_hold` renews the list beyond it) and the pairs of two membranes are kept with.
    ///
    /// Incremental: when only some vertices left their boxes (at most
    /// [`INCREMENTAL_FRACTION`] of them), only those get new boxes, the pairs touching them are
    /// dropped and queried again, and every other pair keeps its place and its distance bound
    /// — a re-query costs the pairs that change, not all pairs.
    fn query(&mut self, model: &Model, sets: &[&[Vec3]]) {
        let clock = Instant::now();
        let n = self.boxes.len();
        let zero = vec![Vec3::ZERO; self.query_mean.len()];
        // per set, per membrane: the mean
        let means: Vec<Vec<Vec3>> = sets.iter().map(|s| self.frame_shifts(s, &zero)).collect();
        let shifts_from = |origin: &[Vec3]| -> Vec<Vec<Vec3>> {
            means
                .iter()
                .map(|m| m.iter().zip(origin).map(|(&a, &o)| a - o).collect())
                .collect()
        };
        let mut shifts = shifts_from(&self.query_mean);
        let membrane_of = &model.membrane_of;
        let mut renewed: Option<Vec<bool>> = None;
        let frames_hold = shifts.iter().all(|s| frame_spread(s) <= self.frame_budget);
        if !self.pairs.is_empty() && frames_hold {
            let boxes = &self.boxes;
            let outside: Vec<bool> = (0..n)
                .into_par_iter()
                .map(|v| {
                    let (b, m) = (&boxes[v], membrane_of[v] as usize);
                    sets.iter()
                        .zip(&shifts)
                        .any(|(s, shift)| !b.contains(s[v] - shift[m]))
                })
                .collect();
            let count = outside.iter().filter(|&&o| o).count();
            if (count as Real) <= INCREMENTAL_FRACTION * n as Real {
                renewed = Some(outside);
            }
        }
        if renewed.is_none() {
            self.query_mean = means[0].clone();
            shifts = shifts_from(&self.query_mean);
            // the membranes' frames may stray from each other by what the sets show, and by
            // the smallest box margin on top
            let spread = shifts.iter().map(|s| frame_spread(s)).fold(0.0, Real::max);
            let margin = self.margin.iter().copied().fold(Real::INFINITY, Real::min);
            self.frame_budget = if self.query_mean.len() > 1 {
                spread + margin
            } else {
                0.0
            };
        }
        let fresh = |v: usize| renewed.as_ref().is_none_or(|r| r[v]);
        self.boxes.par_iter_mut().enumerate().for_each(|(v, b)| {
            if !fresh(v) {
                return;
            }
            let m = membrane_of[v] as usize;
            let mut min = sets[0][v] - shifts[0][m];
            let mut max = min;
            for (s, shift) in sets[1..].iter().zip(&shifts[1..]) {
                min = min.min(s[v] - shift[m]);
                max = max.max(s[v] - shift[m]);
            }
            *b = Aabb { min, max }.inflated(self.margin[v]);
        });
        // prune pairs that cannot come within reach while their vertices stay in their boxes:
        // the distance changes by at most the largest move inside a box of either primitive,
        // and for two membranes by the change of their frames' difference (at most twice the
        // budget from their difference at `safe`)
        let (safe, boxes, slack, shift) = (sets[0], &self.boxes, self.slack, &shifts[0]);
        let cross_slack = 2.0 * self.frame_budget;
        let largest_move = |v: u32| {
            let m = membrane_of[v as usize] as usize;
            let (p, b) = (safe[v as usize] - shift[m], &boxes[v as usize]);
            (p - b.min).max(b.max - p).length()
        };
        let keep = |p: &ContactPair| {
            let (a, b) = p.vertices.split_at(p.kind.first_len());
            let reach_a = a.iter().map(|&v| largest_move(v)).fold(0.0, Real::max);
            let reach_b = b.iter().map(|&v| largest_move(v)).fold(0.0, Real::max);
            let d = p.distance(safe);
            let (ma, mb) = (membrane_of[a[0] as usize], membrane_of[b[0] as usize]);
            let frames = if ma == mb {
                0.0
            } else {
                cross_slack + (shift[ma as usize] - shift[mb as usize]).length()
            };
            (d, d - reach_a - reach_b - slack - frames)
        };
        let rest = &model.rest_positions;
        let mut pairs = match &renewed {
            None => self
                .topology
                .candidates_where(boxes, rest, cross_slack, keep),
            Some(r) => self
                .topology
                .candidates_touching(boxes, rest, r, cross_slack, keep),
        };
        // Eq. 47's weight per pair (ContactParams::stiffness)
        let scale = self.params.stiffness * self.time_step.powi(2) * STANDARD_GRAVITY;
        for (p, _) in &mut pairs {
            let b = p.barrier;
            p.weight = scale / -log_barrier_derivative(b.reference_gap(), b.support);
        }
        let drift = &self.drift;
        let (new_pairs, new_clearance): (Vec<ContactPair>, Vec<Real>) = pairs.into_iter().unzip();
        let new_at: Vec<Real> = new_pairs.par_iter().map(|p| drift_of(p, drift)).collect();
        match &renewed {
            None => {
                self.measured_epoch = vec![STALE; new_pairs.len()];
                self.pairs = new_pairs;
                self.clearance = new_clearance;
                self.drift_at_clearance = new_at;
            }
            Some(r) => {
                // keep the pairs without a renewed vertex, in their order, then the new ones
                let kept: Vec<bool> = self
                    .pairs
                    .par_iter()
                    .map(|p| !p.vertices.iter().any(|&v| r[v as usize]))
                    .collect();
                retain_kept(&mut self.pairs, &kept);
                retain_kept(&mut self.clearance, &kept);
                retain_kept(&mut self.drift_at_clearance, &kept);
                retain_kept(&mut self.measured_epoch, &kept);
                self.measured_epoch
                    .extend(std::iter::repeat_n(STALE, new_pairs.len()));
                self.pairs.extend(new_pairs);
                self.clearance.extend(new_clearance);
                self.drift_at_clearance.extend(new_at);
            }
        }
        self.trial_distances = None;
        self.global_slack = Real::NEG_INFINITY;
        self.close = None;
        self.timings.broad_phase += clock.elapsed().as_secs_f64();
    }

    /// The pairs that may come within `distance(pair)` of each other anywhere on the segments
    /// from `safe` to `y`: those whose distance lower bound (module docs) is not above it. Pairs
    /// that fail on the bound alone are measured at `safe` (refreshing their bound) and tested
    /// again.
    ///
    /// `refresh_slack` recomputes `G` over all pairs; without it, while the motion since the
    /// last refresh is small next to the reach, only the pairs that were close then are
    /// scanned (`close`) and `G` stays a valid, looser bound.
    fn pairs_within(
        &mut self,
        y: &[Vec3],
        distance: impl Fn(&ContactPair) -> Real + Sync,
        refresh_slack: bool,
    ) -> Vec<u32> {
        let (safe, drift) = (&self.safe, &self.drift);
        // distances do not change under a common translation: bound the motion relative to
        // the mean displacement (a falling cloth keeps its bounds)
        let shift = mean_position(y) - mean_position(safe);
        let max_motion = apply_motion(&mut self.reach_bound, safe, y, shift, |v, r, motion| {
            *r = drift[v] + motion;
        });
        let budget = 2.0 * (self.drift_since_slack + max_motion);
        if self.global_slack > budget {
            return Vec::new(); // nothing within reach anywhere (see `global_slack`)
        }
        let use_close = !refresh_slack && self.close.as_ref().is_some_and(|(cap, _)| budget < *cap);
        let (pairs, bound) = (&self.pairs, &self.reach_bound);
        let (clearance, at) = (&self.clearance, &self.drift_at_clearance);
        let suspect = |i: u32| {
            let i = i as usize;
            clearance[i] + at[i] - drift_of(&pairs[i], bound) <= distance(&pairs[i])
        };
        let suspects: Vec<u32> = match (&self.close, use_close) {
            (Some((_, close)), true) => close.par_iter().copied().filter(|&i| suspect(i)).collect(),
            _ => (0..pairs.len() as u32)
                .into_par_iter()
                .filter(|&i| suspect(i))
                .collect(),
        };
        // measure the suspects at `safe`: a fresh, tighter bound (a suspect measured at this
        // `safe` already is live: its test is the suspect test, with the same numbers)
        let (epoch, measured_epoch) = (self.safe_epoch, &self.measured_epoch);
        let measured: Vec<Option<(Real, Real)>> = suspects
            .par_iter()
            .map(|&i| {
                let p = &pairs[i as usize];
                (measured_epoch[i as usize] != epoch)
                    .then(|| (p.distance(safe), drift_of(p, drift)))
            })
            .collect();
        let mut live = Vec::with_capacity(suspects.len());
        for (&i, m) in suspects.iter().zip(&measured) {
            let k = i as usize;
            let Some((d, at)) = *m else {
                live.push(i);
                continue;
            };
            self.set_clearance(k, d, at);
            if d + at - drift_of(&self.pairs[k], &self.reach_bound) <= distance(&self.pairs[k]) {
                live.push(i);
            }
        }
        if use_close {
            return live;
        }
        // G over all pairs at `safe` (no motion), for the largest threshold in use, and the
        // pairs within the cap of it
        let (pairs, drift, slack) = (&self.pairs, &self.drift, self.slack);
        let (clearance, at) = (&self.clearance, &self.drift_at_clearance);
        let margin = |i: usize| {
            clearance[i] + at[i] - drift_of(&pairs[i], drift) - pairs[i].barrier.reach() - slack
        };
        self.global_slack = (0..pairs.len())
            .into_par_iter()
            .map(margin)
            .reduce(|| Real::INFINITY, Real::min);
        let cap = 0.25 * self.topology.max_reach;
        let close: Vec<u32> = (0..pairs.len() as u32)
            .into_par_iter()
            .filter(|&i| margin(i as usize) <= cap)
            .collect();
        self.close = Some((cap, close));
        self.drift_since_slack = 0.0;
        live
    }

    /// Records `y` as the new certified configuration.
    fn certify(&mut self, y: &[Vec3]) {
        let safe = &self.safe;
        let shift = mean_position(y) - mean_position(safe);
        let largest = apply_motion(&mut self.drift, safe, y, shift, |_, d, motion| *d += motion);
        self.drift_since_slack += largest;
        self.safe.copy_from_slice(y);
        self.safe_epoch += 1;
        self.trial_distances = None;
    }

    /// Records distances measured at the current `safe` (`(pair, distance)`) as its clearances.
    fn record_clearances(&mut self, measured: &[(u32, Real)]) {
        for &(i, d) in measured {
            let k = i as usize;
            self.set_clearance(k, d, drift_of(&self.pairs[k], &self.drift));
        }
    }

    /// Pair `k`'s distance `d` measured at the current `safe`, with its vertices' drift `at`.
    fn set_clearance(&mut self, k: usize, d: Real, at: Real) {
        self.clearance[k] = d;
        self.drift_at_clearance[k] = at;
        self.measured_epoch[k] = self.safe_epoch;
    }

    /// Clamps `y` from `safe`; a certified result becomes the new `safe`.
    fn clamp_from_safe(&mut self, model: &Model, y: &mut [Vec3], threshold: Real) -> ClampOutcome {
        let clock = Instant::now();
        // the clamp asks for a separation of at most ξ/2
        let live = self.pairs_within(y, |p| 0.5 * p.barrier.thickness, true);
        let out = clamp_to_time_of_impact(
            &self.pairs,
            live,
            &self.safe,
            y,
            &model.kinematic,
            threshold,
        );
        if out.certified {
            self.certify(y);
        }
        self.timings.ccd += clock.elapsed().as_secs_f64();
        out
    }

    /// Only the time-of-impact clamp of the local step (between barrier descents).
    pub fn clamp_iterate(&mut self, model: &Model, y: &mut [Vec3]) -> usize {
        self.ensure_boxes(model, y);
        self.clamp_from_safe(model, y, self.params.toi_threshold)
            .clamped
    }

    /// One local step on the global iterate `y` (module docs); returns the clamp outcomes.
    /// The descent keeps every vertex out of the rigid obstacles' clearance at `t1`, the end
    /// of the step (`local::obstacle_clear_position`).
    pub fn local_step(&mut self, model: &Model, y: &mut [Vec3], t1: Real) -> usize {
        self.ensure_boxes(model, y);
        self.target.copy_from_slice(y);
        let threshold = self.params.toi_threshold;
        let mut clamped = self.clamp_from_safe(model, y, threshold).clamped;

        let clock = Instant::now();
        let slack = self.slack;
        let near = self.pairs_within(y, |p| p.barrier.reach() + slack, true);
        let x: &[Vec3] = y;
        let pairs = &self.pairs;
        self.near = near
            .par_iter()
            .map(|&i| pairs[i as usize])
            .filter(|p| p.distance(x) < p.barrier.reach() + slack)
            .collect();
        let out = barrier_descent(
            &self.near,
            &self.target,
            y,
            &model.kinematic,
            1.0,
            self.params.iterations,
            &mut self.descent,
            &|v, p| obstacle_clear_position(model, v as usize, p, t1),
        );
        self.active_pairs = out.active_pairs;
        self.descent_moved = out.steps > 0;
        self.timings.local += clock.elapsed().as_secs_f64();

        if out.steps > 0 {
            self.ensure_boxes(model, y);
            clamped += self.clamp_from_safe(model, y, threshold).clamped;
        }
        clamped
    }

    /// Coulomb friction between membranes over the step from `start` to `y`, in the same
    /// position-level form as obstacle friction: for each pair within reach, the tangential
    /// relative displacement of its closest points is reduced by `μ_f δₙ` and removed entirely
    /// when smaller (stick). `δₙ ≥ 0` is how far the contact holds the pair apart against the
    /// inertial prediction `ỹ`: the larger of the two sides' `(y − ỹ)·(±n)` (h² × normal force
    /// / mass: for cloth resting on cloth, `h² g cos θ`). The corrections are spread by the
    /// closest-point coefficients and averaged per vertex.
    pub fn apply_friction(
        &mut self,
        model: &Model,
        start: &[Vec3],
        predicted: &[Vec3],
        y: &mut [Vec3],
    ) {
        let clock = Instant::now();
        let x: &[Vec3] = y;
        let corrections: Vec<(usize, [Vec3; 4])> = self
            .near
            .par_iter()
            .enumerate()
            .filter_map(|(i, p)| {
                if p.friction <= 0.0 {
                    return None;
                }
                let g = p.geometry(x);
                if g.distance >= p.barrier.reach() {
                    return None;
                }
                let (mut side_a, mut side_b) = (0.0, 0.0);
                for (&v, &c) in p.vertices.iter().zip(&g.coefficients) {
                    let held = (x[v as usize] - predicted[v as usize]).dot(g.normal);
                    if c > 0.0 {
                        side_a += c * held;
                    } else {
                        side_b += c * held; // −|c| held·n = |c| held·(−n)
                    }
                }
                let push = side_a.max(side_b);
                if push <= 0.0 {
                    return None;
                }
                let mut relative = Vec3::ZERO;
                let mut weight = 0.0;
                for (&v, &c) in p.vertices.iter().zip(&g.coefficients) {
                    let v = v as usize;
                    relative += (x[v] - start[v]) * c;
                    if !model.kinematic[v] {
                        weight += c * c;
                    }
                }
                let tangential = relative - g.normal * relative.dot(g.normal);
                let slip = tangential.length();
                if slip == 0.0 || weight == 0.0 {
                    return None;
                }
                let removed = tangential * ((p.friction * push).min(slip) / slip);
                let per: [Vec3; 4] = std::array::from_fn(|k| {
                    if model.kinematic[p.vertices[k] as usize] {
                        Vec3::ZERO
                    } else {
                        -removed * (g.coefficients[k] / weight)
                    }
                });
                Some((i, per))
            })
            .collect();
        if !corrections.is_empty() {
            let mut sum: std::collections::BTreeMap<u32, (Vec3, u32)> = Default::default();
            for (i, per) in &corrections {
                for (&v, c) in self.near[*i].vertices.iter().zip(per) {
                    let e = sum.entry(v).or_insert((Vec3::ZERO, 0));
                    e.0 += *c;
                    e.1 += 1;
                }
            }
            for (v, (c, count)) in sum {
                y[v as usize] += c / count as Real;
            }
        }
        self.timings.local += clock.elapsed().as_secs_f64();
    }

    /// Adds the barrier's push on the pairs of the last local step at `y` to `r`, per vertex
    /// in the units of the step's residual `m (ỹ − y) − h² ∇E`: `m_v` times the displacement
    /// `−μ ∂Ψ/∂y_v` that the local step's objective (Eq. 47) balances. Summed in pair order.
    pub fn add_barrier_forces(&self, model: &Model, y: &[Vec3], r: &mut [Vec3]) {
        let pushes: Vec<(usize, PairGeometry, Real)> = self
            .near
            .par_iter()
            .enumerate()
            .filter_map(|(i, p)| {
                let g = p.geometry(y);
                let push = p.weight * p.barrier.derivative(g.distance);
                (push != 0.0).then_some((i, g, push))
            })
            .collect();
        for (i, g, push) in pushes {
            for (&v, &c) in self.near[i].vertices.iter().zip(&g.coefficients) {
                let v = v as usize;
                if !model.kinematic[v] {
                    r[v] -= g.normal * (push * c * model.masses[v]);
                }
            }
        }
    }

    /// The final CCD pass: clamps `y` from the last certified configuration with no threshold.
    /// Returns the vertices moved back.
    pub fn finish_step(&mut self, model: &Model, y: &mut [Vec3]) -> usize {
        self.ensure_boxes(model, y);
        self.clamp_from_safe(model, y, 0.0).clamped
    }

    /// Clamps `y` again from the step's certified start `start` (after a strain-limit
    /// pull-back moved vertices back along their segments from it); returns the clamped count.
    pub fn recertify_from(&mut self, model: &Model, start: &[Vec3], y: &mut [Vec3]) -> usize {
        self.certify(start);
        self.finish_step(model, y)
    }
}
