//! Stages 2 and 3 of the paper, per retrieved image: 2D-2D matching lifted to 2D-3D, a
//! temporary pose by PnP RANSAC, and the temporary pose's semantic score (Eq. 1). The
//! candidates run on the worker team, each with its own random stream, so the results do
//! not depend on the thread count.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use glam::{DVec2, DVec3};

use crate::geometry::{Camera, Pose};
use crate::map::Map;
use crate::matching::{MatchScratch, PreparedQuery, RatioMatch};
use crate::pipeline::config::LocalizerConfig;
use crate::pipeline::result::{CandidateResult, MAX_REPORTED_CANDIDATES, micros};
use crate::pipeline::retrieve::Candidates;
use crate::ransac::{AbsolutePoseRansac, RansacOptions};
use crate::rng::SplitMix64;
use crate::semantics::{LabelView, score_pose};
use crate::sys::workers::Workers;

/// A 2D-3D match: a query keypoint and the map point it was matched to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub(super) struct Match2D3D {
    /// Index of the query keypoint.
    pub keypoint: u32,
    /// Index of the map point.
    pub point: u32,
}

/// Microseconds one candidate spent in each of its stages (CPU time on one worker).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct CandidateTimings {
    /// Descriptor matching and lifting to 2D-3D.
    pub matching_us: u64,
    /// The temporary pose's RANSAC.
    pub temporary_pose_us: u64,
    /// The semantic score.
    pub semantic_us: u64,
}

/// A candidate to process: its retrieval rank and its map image.
#[derive(Clone, Copy, Debug)]
struct Scheduled {
    rank: u32,
    image: u32,
}

/// Per-thread buffers: the matcher scratch, a RANSAC workspace and the lifted points.
struct Worker {
    scratch: MatchScratch,
    ransac: AbsolutePoseRansac,
    matches: Vec<RatioMatch>,
    image_points: Vec<DVec2>,
    world_points: Vec<DVec3>,
}

/// One candidate's inputs and outputs, written by whichever worker processes it.
pub(super) struct Slot {
    image: u32,
    retrieval_score: f32,
    /// Its 2D-3D matches; after the temporary pose, the pose's inliers first (in their
    /// order), then the other matches.
    pub matches: Vec<Match2D3D>,
    /// How many of `matches` are inliers of the temporary pose (0 without one).
    pub temporary_inliers: usize,
    pub result: CandidateResult,
    /// Temporary pose in the map's local frame.
    pose_local: Option<Pose>,
    pub timings: CandidateTimings,
    /// Not processed: the deadline had passed, or the query's matching budget was spent on
    /// higher-ranked candidates.
    pub skipped: bool,
    /// Iteration cap of this candidate's RANSAC: the configured one, or less under the
    /// query's iteration budget (see [`LocalizerConfig::candidate_ransac_budget`]).
    ransac_iterations: u32,
    /// Skipped by the matching budget (decided before the parallel phase).
    over_budget: bool,
}

/// What every candidate of one query reads.
pub(super) struct CandidateInputs<'a, D: AsRef<[u8]>> {
    pub map: &'a Map<D>,
    pub config: &'a LocalizerConfig,
    pub prepared: &'a PreparedQuery,
    /// The query's keypoints on the normalised image plane (NaN where unprojectable).
    pub normalized: &'a [DVec2],
    pub camera: &'a Camera,
    /// The query's labels, in semantic mode only.
    pub labels: Option<LabelView<'a>>,
    pub deadline: Option<Instant>,
}

/// The per-candidate stage's workspace: one worker per thread, one slot per candidate.
pub(super) struct CandidateStage {
    workers: Vec<Mutex<Worker>>,
    slots: Vec<Mutex<Slot>>,
    /// The candidates to process, largest image first.
    schedule: Vec<Scheduled>,
}

impl CandidateStage {
    pub(super) fn new(config: &LocalizerConfig, prepared: &PreparedQuery) -> Self {
        let caps = config.capacities;
        let workers = (0..config.threads)
            .map(|_| {
                Mutex::new(Worker {
                    scratch: MatchScratch::for_query(prepared),
                    ransac: AbsolutePoseRansac::with_capacity(caps.max_matches_per_candidate),
                    matches: vec![RatioMatch::default(); caps.max_matches_per_candidate],
                    image_points: Vec::with_capacity(caps.max_matches_per_candidate),
                    world_points: Vec::with_capacity(caps.max_matches_per_candidate),
                })
            })
            .collect();
        let slots = (0..caps.max_candidates)
            .map(|_| {
                Mutex::new(Slot {
                    image: 0,
                    retrieval_score: f32::NAN,
                    matches: Vec::with_capacity(caps.max_matches_per_candidate),
                    temporary_inliers: 0,
                    result: CandidateResult::empty(0, f32::NAN),
                    pose_local: None,
                    timings: CandidateTimings::default(),
                    skipped: false,
                    ransac_iterations: 0,
                    over_budget: false,
                })
            })
            .collect();
        Self { workers, slots, schedule: Vec::with_capacity(caps.max_candidates) }
    }

    pub(super) fn workspace_bytes(&self) -> usize {
        let workers: usize = self
            .workers
            .iter()
            .filter_map(|w| w.lock().ok())
            .map(|w| {
                w.scratch.workspace_bytes()
                    + w.ransac.workspace_bytes()
                    + w.matches.capacity() * size_of::<RatioMatch>()
                    + w.image_points.capacity() * size_of::<DVec2>()
                    + w.world_points.capacity() * size_of::<DVec3>()
            })
            .sum();
        let slots: usize = self
            .slots
            .iter()
            .filter_map(|s| s.lock().ok())
            .map(|s| s.matches.capacity() * size_of::<Match2D3D>() + size_of::<Slot>())
            .sum();
        workers + slots + self.schedule.capacity() * size_of::<Scheduled>()
    }

    /// The slots of the current query's candidates, in retrieval order.
    pub(super) fn slots(&self, count: usize) -> &[Mutex<Slot>] {
        &self.slots[..count]
    }

    /// The temporary poses (local frame) of the first `count` candidates and their inlier
    /// counts, into `out` (cleared first), most inliers first.
    pub(super) fn temporary_poses(&self, count: usize, out: &mut heapless::Vec<(Pose, u32), MAX_REPORTED_CANDIDATES>) {
        out.clear();
        for slot in &self.slots[..count] {
            if let Ok(slot) = slot.lock()
                && let Some(pose) = slot.pose_local
            {
                let _ = out.push((pose, slot.result.inliers));
            }
        }
        out.sort_unstable_by_key(|&(_, inliers)| std::cmp::Reverse(inliers));
    }

    /// Decides, from sizes alone (so that every thread count does the same work), which
    /// candidates run and with how many RANSAC iterations: candidates in rank order until
    /// the matching budget is spent (the first always runs), and the candidate-RANSAC
    /// iteration budget split evenly over those. Then orders them largest image first.
    pub(super) fn plan<D: AsRef<[u8]>>(
        &mut self,
        map: &Map<D>,
        config: &LocalizerConfig,
        candidates: &Candidates,
        features: usize,
    ) {
        let images = map.images();
        let observations = |image: u32| images.get(image as usize).map_or(0, |r| r.obs_count.get());
        let mut pairs_left = config.matching_budget_pairs;
        self.schedule.clear();
        for (rank, candidate) in candidates.iter().enumerate() {
            let pairs = (features as u64).saturating_mul(u64::from(observations(candidate.image)));
            let over_budget = rank > 0 && pairs > pairs_left;
            if !over_budget {
                pairs_left = pairs_left.saturating_sub(pairs);
                self.schedule.push(Scheduled { rank: rank as u32, image: candidate.image });
            }
            if let Ok(mut slot) = self.slots[rank].lock() {
                slot.image = candidate.image;
                slot.retrieval_score = candidate.score;
                slot.over_budget = over_budget;
            }
        }
        let matched = self.schedule.len() as u32;
        let per_candidate = (config.candidate_ransac_budget / matched.max(1)).max(1);
        let ransac_iterations = config.candidate_ransac.max_iterations.min(per_candidate);
        for slot in &self.slots[..candidates.len()] {
            if let Ok(mut slot) = slot.lock() {
                slot.ransac_iterations = ransac_iterations;
                // Budget-skipped candidates get their empty result here.
                if slot.over_budget {
                    slot.reset();
                    slot.skipped = true;
                }
            }
        }
        // Largest images first (ties by rank), claimed one at a time by whichever worker is
        // free: the longest tasks do not end up last on one worker.
        self.schedule.sort_unstable_by_key(|s| (std::cmp::Reverse(observations(s.image)), s.rank));
    }

    /// Processes the planned candidates on the worker team (or this thread alone).
    pub(super) fn run<D: AsRef<[u8]> + Sync>(&self, inputs: &CandidateInputs<'_, D>, pool: Option<&mut Workers>) {
        let (workers, slots, schedule) = (&self.workers, &self.slots, &self.schedule[..]);
        let next = AtomicUsize::new(0);
        let worker_loop = |member: usize| {
            let Some(Ok(mut worker)) = workers.get(member).map(|w| w.lock()) else { return };
            loop {
                let at = next.fetch_add(1, Ordering::Relaxed);
                let Some(scheduled) = schedule.get(at) else { break };
                // The candidate most likely matched next: its first descriptors are pulled
                // into the cache while this one's last tile runs (a hint only).
                let upcoming = schedule
                    .get(next.load(Ordering::Relaxed))
                    .and_then(|s| inputs.map.image_observations(s.image as usize))
                    .map_or(&[][..], |(_, descriptors)| descriptors);
                if let Some(Ok(mut slot)) = slots.get(scheduled.rank as usize).map(|s| s.lock()) {
                    process_candidate(inputs, scheduled.rank, &mut worker, &mut slot, upcoming);
                }
            }
        };
        match pool {
            Some(pool) => pool.run(&worker_loop),
            None => worker_loop(0),
        }
    }
}

/// Matching, lifting, temporary pose and semantic score of the candidate of rank `rank`.
/// `upcoming` is the descriptors of the candidate likely matched next (a cache hint).
fn process_candidate<D: AsRef<[u8]>>(
    inputs: &CandidateInputs<'_, D>,
    rank: u32,
    worker: &mut Worker,
    slot: &mut Slot,
    upcoming: &[u8],
) {
    slot.reset();
    slot.skipped = inputs.deadline.is_some_and(|d| Instant::now() > d);
    if slot.skipped {
        return;
    }
    let t = Instant::now();
    match_and_lift(inputs, worker, slot, upcoming);
    slot.timings.matching_us = micros(t);

    let t = Instant::now();
    temporary_pose(inputs, rank, worker, slot);
    slot.timings.temporary_pose_us = micros(t);

    let t = Instant::now();
    if let (Some(labels), Some(pose)) = (inputs.labels, slot.pose_local) {
        semantic_score(inputs, &labels, &pose, &mut slot.result);
    }
    slot.timings.semantic_us = micros(t);
}

/// 2-NN matching of the query against the candidate's descriptors with Lowe's ratio test,
/// lifted to 2D-3D through the observations' map points: `slot.matches`, and the
/// normalised image points and world points in `worker` for the temporary pose.
fn match_and_lift<D: AsRef<[u8]>>(
    inputs: &CandidateInputs<'_, D>,
    worker: &mut Worker,
    slot: &mut Slot,
    upcoming: &[u8],
) {
    let Some((observations, descriptors)) = inputs.map.image_observations(slot.image as usize) else { return };
    let Ok(summary) = worker.scratch.match_image_prefetching(
        inputs.prepared,
        descriptors,
        observations.len(),
        inputs.config.ratio,
        &mut worker.matches,
        upcoming,
    ) else {
        return;
    };
    let points = inputs.map.points();
    worker.image_points.clear();
    worker.world_points.clear();
    for m in &worker.matches[..summary.written] {
        let Some(obs) = observations.get(m.db as usize) else { continue };
        let point_index = obs.point.get();
        let (Some(point), Some(xy)) = (points.get(point_index as usize), inputs.normalized.get(m.query as usize))
        else {
            continue;
        };
        if !xy.is_finite() {
            continue;
        }
        slot.matches.push(Match2D3D { keypoint: m.query, point: point_index });
        worker.image_points.push(*xy);
        worker.world_points.push(point.position().as_dvec3());
    }
    slot.result.matches = slot.matches.len() as u32;
    slot.result.matches_dropped = summary.dropped as u32;
}

/// The candidate's temporary pose by PnP RANSAC on its 2D-3D matches (uniform weights),
/// with the candidate's own random stream. Reorders `slot.matches` so that the pose's
/// inliers come first (each part keeps its order); which of them are pooled is the
/// pooling stage's choice (see [`crate::pipeline::Pooling`]).
fn temporary_pose<D: AsRef<[u8]>>(inputs: &CandidateInputs<'_, D>, rank: u32, worker: &mut Worker, slot: &mut Slot) {
    let config = inputs.config;
    if slot.matches.len() >= config.min_candidate_matches.max(4) {
        let opts = RansacOptions {
            seed: SplitMix64::for_stream(config.seed, u64::from(rank)).next_u64(),
            deadline: inputs.deadline,
            max_iterations: slot.ransac_iterations,
            ..config.candidate_ransac
        };
        let focal = inputs.camera.mean_focal();
        if let Ok(est) = worker.ransac.estimate(&worker.image_points, &worker.world_points, None, focal, &opts) {
            slot.result.inliers = est.stats.num_inliers;
            slot.temporary_inliers = stable_partition(&mut slot.matches, worker.ransac.inliers(), &mut worker.matches);
            slot.pose_local = Some(est.pose);
            slot.result.temporary_pose = Some(inputs.map.meta().pose_to_world(&est.pose));
        }
    }
}

/// Moves the matches flagged in `inliers` to the front of `matches`, keeping the order
/// within both parts; returns how many there are. `spare` is scratch of at least
/// `matches.len()` entries (the worker's ratio-match buffer, free by now).
fn stable_partition(matches: &mut [Match2D3D], inliers: &[bool], spare: &mut [RatioMatch]) -> usize {
    let is_inlier = |i: usize| inliers.get(i).copied().unwrap_or(false);
    let mut front = 0;
    let mut back = 0;
    for i in 0..matches.len() {
        if is_inlier(i) {
            matches[front] = matches[i];
            front += 1;
        } else {
            // Park the outlier in the scratch buffer (as a ratio match: keypoint, point).
            spare[back] = RatioMatch { query: matches[i].keypoint, db: matches[i].point, dist_sq: 0.0 };
            back += 1;
        }
    }
    for (dst, parked) in matches[front..].iter_mut().zip(&spare[..back]) {
        *dst = Match2D3D { keypoint: parked.query, point: parked.db };
    }
    front
}

/// The paper's semantic score of a temporary pose (`pose`, local frame): the map points
/// passing Eq. (1) projected into the query's label image, and how many agree.
fn semantic_score<D: AsRef<[u8]>>(
    inputs: &CandidateInputs<'_, D>,
    labels: &LabelView<'_>,
    pose: &Pose,
    result: &mut CandidateResult,
) {
    let map = inputs.map;
    let meta = map.meta();
    let radius = meta.max_d_max.get().min(inputs.config.max_semantic_radius);
    let max_points = inputs.config.capacities.max_projected_points;
    let s = score_pose(meta, map.points(), map.grid_cells(), pose, inputs.camera, labels, radius, max_points);
    result.semantic_score = s.consistent;
    result.semantic_projected = s.projected;
    result.semantic_truncated = s.truncated;
}

impl Slot {
    /// Clears the outputs of a previous query (keeps image, score and budgets).
    fn reset(&mut self) {
        self.matches.clear();
        self.temporary_inliers = 0;
        self.pose_local = None;
        self.timings = CandidateTimings::default();
        self.result = CandidateResult::empty(self.image, self.retrieval_score);
        self.skipped = false;
    }
}
