//! The localizer: one query in, one pose out, with every buffer allocated up front.

use std::marker::PhantomData;
use std::ops::Deref;
use std::sync::Arc;
use std::time::Instant;

use glam::DVec2;

use crate::geometry::Pose;
use crate::map::Map;
use crate::matching::{DescriptorProjector, Kernel, PreparedQuery};
use crate::pipeline::candidates::{CandidateInputs, CandidateStage};
use crate::pipeline::config::{LocalizerConfig, Mode, SECOND_MODE_MAX_FIRST_CONFIDENCE, SemanticWeighting};
use crate::pipeline::final_pose::{AssessInputs, FinalStage};
use crate::pipeline::integrity::{RejectReason, Status};
use crate::pipeline::pooling::Pool;
use crate::pipeline::prior::{Prior, PriorOptions, PriorOutcome};
use crate::pipeline::query::{Query, QueryError};
use crate::pipeline::result::{CandidateResult, Localization, MAX_REPORTED_CANDIDATES, micros};
use crate::pipeline::retrieve::{Candidates, RetrievalStage};
use crate::sys::workers::Workers;

/// Why a localizer could not be set up for a map and a configuration.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SetupError {
    /// The map's descriptor dimension is not supported.
    #[error("the map's descriptor dimension {0} is not supported")]
    DescriptorDim(usize),
    /// A configuration value is out of range.
    #[error("invalid localizer configuration: {0}")]
    Config(&'static str),
    /// The worker threads could not be started.
    #[error("could not start the localizer's worker threads: {0}")]
    ThreadPool(String),
}

/// Localizes queries against one map. Build once, call [`Localizer::localize`] per frame.
///
/// The localizer holds its map through `M`: by default an `Arc<Map<D>>`, so that it owns
/// (or shares) the map, is `Send` and lives in a struct of the caller's without a
/// lifetime; any other handle that dereferences to the map works too, `&Map<D>` among
/// them (the benches use it).
///
/// Memory: everything is allocated in [`Localizer::new`] from the configured capacities
/// ([`Localizer::workspace_bytes`] tells how much); `localize` does not allocate.
/// Threads: the calling thread and `config.threads - 1` worker threads started in `new`
/// (an allocation-free team, `sys::workers`). Results do not depend on the thread count:
/// every candidate has its own random stream derived from the seed and its rank.
///
/// ```
/// use std::sync::Arc;
/// use semloc::map::ExampleMap;
/// use semloc::{Localizer, LocalizerConfig, Map, Mode, Query};
///
/// # fn main() -> Result<(), Box<dyn std::error::Error>> {
/// // A small map in memory; `Map::open("city.semloc")` maps a file the same way.
/// let (bytes, _) = ExampleMap::new(7).to_bytes()?;
/// let map = Arc::new(Map::from_bytes(bytes)?);
/// let mut config = LocalizerConfig::default();
/// config.mode = Mode::Plain; // the query below has no label image
/// let mut localizer = Localizer::new(Arc::clone(&map), config)?;
///
/// // A query made of database image 0's own keypoints and descriptors, with image 0 as the
/// // candidate (instead of retrieval by a global descriptor).
/// let image = &map.images()[0];
/// let camera = map.cameras()[image.camera.get() as usize].to_camera()?;
/// let (observations, descriptors) = map.image_observations(0).ok_or("image 0")?;
/// let keypoints: Vec<[f32; 2]> = observations.iter().map(|o| o.xy.map(|v| v.get())).collect();
/// let descriptors = descriptors.to_vec();
///
/// // The localizer owns its share of the map: it moves into the thread that runs it, and
/// // `localize` allocates nothing there.
/// let worker = std::thread::spawn(move || {
///     let query = Query {
///         camera,
///         keypoints: &keypoints,
///         descriptors: &descriptors,
///         global: None,
///         candidates: Some(&[0]),
///         labels: None,
///         prior: None,
///     };
///     localizer.localize(&query).map(|result| (result.candidates[0].image, result.candidates[0].matches))
/// });
/// let (candidate, matches) = worker.join().expect("the localizing thread")?;
/// assert_eq!(candidate, 0);
/// assert_eq!(matches as usize, observations.len(), "each keypoint matches its own descriptor");
/// # Ok(())
/// # }
/// ```
pub struct Localizer<D: AsRef<[u8]>, M: Deref<Target = Map<D>> = Arc<Map<D>>> {
    map: M,
    config: LocalizerConfig,
    /// The worker team (the caller is member 0); `None` with one thread.
    pool: Option<Workers>,
    /// Bytes of one query descriptor (the map's encoding, or the source encoding of a
    /// map with compressed descriptors).
    row_bytes: usize,
    /// A map with compressed descriptors: the projection of query descriptors into its
    /// code.
    projector: Option<DescriptorProjector>,
    retrieval: RetrievalStage,
    /// The current query's candidates, best first.
    candidates: Candidates,
    /// The current query's descriptors in the matching kernel's layout.
    prepared: PreparedQuery,
    /// The current query's keypoints on the normalised image plane.
    normalized: Vec<DVec2>,
    per_candidate: CandidateStage,
    pool_stage: Pool,
    final_stage: FinalStage,
    /// The current query's temporary poses (local frame), for the second mode.
    temporary_poses: heapless::Vec<(Pose, u32), MAX_REPORTED_CANDIDATES>,
    _storage: PhantomData<fn() -> D>,
}

impl<D: AsRef<[u8]> + Sync, M: Deref<Target = Map<D>>> Localizer<D, M> {
    /// Allocates the workspace for `map` and starts the worker threads.
    pub fn new(map: M, mut config: LocalizerConfig) -> Result<Self, SetupError> {
        validate_config(&mut config)?;
        let caps = config.capacities;
        let meta = map.meta();
        let kind = map.descriptor_kind();
        let dim = meta.descriptor_dim.get() as usize;
        if dim == 0 || dim > crate::matching::MAX_DIM {
            return Err(SetupError::DescriptorDim(dim));
        }
        let kernel = Kernel::detect();
        let prepared = PreparedQuery::new(caps.max_query_features, dim, kind, kernel);
        let pool = if config.threads > 1 {
            Some(Workers::new(config.threads, "semloc").map_err(|e| SetupError::ThreadPool(e.to_string()))?)
        } else {
            None
        };
        let global_dim = meta.global_dim.get() as usize;
        let retrieval = RetrievalStage::new(
            caps.max_candidates,
            kernel,
            global_dim,
            config.threads,
            config.parallel_retrieval_min_images,
        );
        Ok(Self {
            row_bytes: map.query_descriptor_row_bytes(),
            projector: map.descriptor_projection().map(|p| {
                let scale = meta.descriptor_scale.get();
                DescriptorProjector::new(p.source_kind, p.mean, p.components, scale, caps.max_query_features, kernel)
            }),
            retrieval,
            candidates: Candidates::new(),
            per_candidate: CandidateStage::new(&config, &prepared),
            prepared,
            normalized: vec![DVec2::ZERO; caps.max_query_features],
            pool_stage: Pool::with_capacity(caps.max_pooled_matches),
            final_stage: FinalStage::with_capacity(caps.max_pooled_matches),
            temporary_poses: heapless::Vec::new(),
            pool,
            config,
            map,
            _storage: PhantomData,
        })
    }

    /// The map this localizer reads.
    pub fn map(&self) -> &Map<D> {
        &self.map
    }

    /// The configuration in force (capacities as clamped at construction).
    pub fn config(&self) -> &LocalizerConfig {
        &self.config
    }

    /// Changes the final-pose mode for later queries (no reallocation).
    pub fn set_mode(&mut self, mode: Mode) {
        self.config.mode = mode;
    }

    /// Changes k for later queries, clamped to the candidate capacity.
    pub fn set_k(&mut self, k: usize) {
        self.config.k = k.clamp(1, self.config.capacities.max_candidates);
    }

    /// Changes the acceptance threshold for later queries (see
    /// [`LocalizerConfig::min_confidence`]), as [`Self::set_k`] changes k: for example
    /// [`crate::pipeline::config::DEFAULT_NIGHT_MIN_CONFIDENCE`] for a night query. An error,
    /// and no change, unless `min_confidence` is in [0, 1].
    pub fn set_min_confidence(&mut self, min_confidence: f64) -> Result<(), SetupError> {
        check_min_confidence(min_confidence)?;
        self.config.min_confidence = min_confidence;
        Ok(())
    }

    /// The matching kernel in use (SIMD or scalar).
    pub fn kernel(&self) -> Kernel {
        self.prepared.kernel()
    }

    /// Heap bytes held by the workspace (excluding the memory-mapped map).
    pub fn workspace_bytes(&self) -> usize {
        self.prepared.workspace_bytes()
            + self.projector.as_ref().map_or(0, DescriptorProjector::workspace_bytes)
            + self.retrieval.workspace_bytes()
            + self.normalized.capacity() * size_of::<DVec2>()
            + self.per_candidate.workspace_bytes()
            + self.pool_stage.workspace_bytes()
            + self.final_stage.workspace_bytes()
    }

    /// Localizes one query, in the stages of the paper: retrieval, then per candidate
    /// matching lifted to 2D-3D, a temporary pose and its semantic score, then the pooled
    /// matches weighted by the scores, the final weighted RANSAC and a refinement. Does not
    /// allocate; runs the candidates on the worker team.
    pub fn localize(&mut self, query: &Query<'_>) -> Result<Localization, QueryError> {
        let started = Instant::now();
        let deadline = self.config.deadline.map(|d| started + d);
        let features = self.validate(query)?;
        let mut out = match &query.prior {
            None => self.run(query, features, deadline, None)?,
            Some(prior) => self.localize_with_prior(query, prior, features, deadline)?,
        };
        out.timings.total_us = micros(started);
        Ok(out)
    }

    /// With a prior: the query in the prior's gate; if that finds no pose agreeing with
    /// the prior, and the options allow it, again with global retrieval. A pose that
    /// disagrees with the prior is reported only after the fallback and with at least
    /// `override_confidence`.
    fn localize_with_prior(
        &mut self,
        query: &Query<'_>,
        prior: &Prior,
        features: usize,
        deadline: Option<Instant>,
    ) -> Result<Localization, QueryError> {
        let options = self.config.prior;
        let mut gated = self.run(query, features, deadline, Some(prior))?;
        judge_prior(&mut gated, prior, &options, false);
        let can_retrieve_globally =
            query.candidates.is_some() || (query.global.is_some() && self.map.global_descriptors().is_some());
        if gated.status == Status::Localized || !options.fallback || !can_retrieve_globally {
            return Ok(gated);
        }
        let gated_images = gated.prior.map_or(0, |p| p.gated_images);
        let mut global = self.run(query, features, deadline, None)?;
        global.prior = Some(PriorOutcome { gated_images, fell_back: true, ..PriorOutcome::default() });
        judge_prior(&mut global, prior, &options, true);
        global.timings.retrieval_us += gated.timings.retrieval_us;
        global.timings.candidates_wall_us += gated.timings.candidates_wall_us;
        global.timings.projection_us += gated.timings.projection_us;
        Ok(global)
    }

    /// One pass of the paper's stages, with retrieval gated by `gate` when given.
    fn run(
        &mut self,
        query: &Query<'_>,
        features: usize,
        deadline: Option<Instant>,
        gate: Option<&Prior>,
    ) -> Result<Localization, QueryError> {
        let mut out = Localization::empty();
        out.features_truncated = (query.keypoints.len() - features) as u32;

        let t = Instant::now();
        let k = self.config.k;
        let gate_options = gate.map(|prior| (prior, &self.config.prior));
        let gated =
            self.retrieval.retrieve(&self.map, query, k, gate_options, self.pool.as_mut(), &mut self.candidates)?;
        if gate.is_some() {
            out.prior = Some(PriorOutcome { gated_images: gated, ..PriorOutcome::default() });
        }
        out.timings.retrieval_us = micros(t);
        if self.config.mode == Mode::Retrieval {
            self.pose_of_best_candidate(&mut out);
            return Ok(out);
        }

        let t = Instant::now();
        out.timings.projection_us = self.prepare_query(query, features)?;
        let count = self.candidates.len();
        self.per_candidate.plan(&self.map, &self.config, &self.candidates, features);
        let inputs = CandidateInputs {
            map: &self.map,
            config: &self.config,
            prepared: &self.prepared,
            normalized: &self.normalized[..features],
            camera: &query.camera,
            labels: if self.config.mode == Mode::Semantic { query.labels } else { None },
            deadline,
        };
        self.per_candidate.run(&inputs, self.pool.as_mut());
        out.timings.candidates_wall_us = micros(t);

        let t = Instant::now();
        let slots = self.per_candidate.slots(count);
        self.pool_stage.gather(&self.map, &self.config, slots, &self.normalized, &mut out);
        out.timings.pooling_us = micros(t);

        let focal = query.camera.mean_focal();
        if let Some(refined) =
            self.final_stage.estimate(&self.config, &self.pool_stage, focal, deadline, &mut out, self.pool.as_mut())
        {
            let t = Instant::now();
            self.per_candidate.temporary_poses(count, &mut self.temporary_poses);
            let inputs = AssessInputs {
                map: &self.map,
                config: &self.config,
                pool: &self.pool_stage,
                keypoints: &query.keypoints[..features],
                camera: &query.camera,
                labels: if self.config.mode == Mode::Semantic { query.labels } else { None },
                temporary_poses: &self.temporary_poses,
                prior: query.prior.as_ref(),
            };
            let second_mode = self.final_stage.assess(&inputs, &refined, &mut out);
            // A rejected pose may have lost the final RANSAC's vote to an aliased copy: its
            // second mode gets the same judgement (`LocalizerConfig::second_mode_retry`),
            // unless the rejected pose itself is more likely right than wrong.
            if self.config.second_mode_retry.applies_to(self.config.mode)
                && matches!(out.status, Status::Rejected(_))
                && out.confidence < SECOND_MODE_MAX_FIRST_CONFIDENCE
                && let Some(second_mode) = second_mode
                && let Some((second, inliers)) = self.final_stage.refine_second_mode(
                    &self.config,
                    &self.pool_stage,
                    focal,
                    &second_mode,
                    self.pool.as_mut(),
                )
            {
                let mut retried = out.clone();
                retried.inliers = inliers;
                self.final_stage.assess(&inputs, &second, &mut retried);
                if retried.status == Status::Localized {
                    retried.from_second_mode = true;
                    out = retried;
                }
            }
            out.timings.integrity_us = micros(t);
        }
        Ok(out)
    }

    /// The retrieval mode's answer: the pose of the best candidate's database image,
    /// reported as localized (the baseline has no integrity model: confidence stays 0
    /// and `min_confidence` does not apply).
    fn pose_of_best_candidate(&self, out: &mut Localization) {
        if let Some(best) = self.candidates.first() {
            let meta = self.map.meta();
            out.pose =
                self.map.images().get(best.image as usize).and_then(|r| r.pose()).map(|p| meta.pose_to_world(&p));
            out.estimate = out.pose;
            if out.pose.is_some() {
                out.status = Status::Localized;
            }
            let _ = out.candidates.push(CandidateResult::empty(best.image, best.score));
        }
    }

    /// The query's first `features` descriptors in the kernel's layout, and its keypoints
    /// on the normalised image plane (NaN where the camera cannot unproject them). Returns
    /// the microseconds the projection into a compressed map's code took (0 without one).
    fn prepare_query(&mut self, query: &Query<'_>, features: usize) -> Result<u64, QueryError> {
        let bytes = features * self.row_bytes;
        let refused = || QueryError::DescriptorBytes {
            got: query.descriptors.len(),
            expected: bytes,
            features,
            row_bytes: self.row_bytes,
        };
        let t = Instant::now();
        let (stored, projection_us) = match self.projector.as_mut() {
            Some(projector) => {
                let codes = projector
                    .project_on(&query.descriptors[..bytes], features, self.pool.as_mut())
                    .map_err(|_| refused())?;
                (codes, micros(t))
            }
            None => (&query.descriptors[..bytes], 0),
        };
        self.prepared.set(stored, features).map_err(|_| refused())?;
        for (dst, kp) in self.normalized.iter_mut().zip(&query.keypoints[..features]) {
            *dst = query
                .camera
                .unproject(DVec2::new(kp[0] as f64, kp[1] as f64))
                .filter(|b| b.z > 1e-9)
                .map_or(DVec2::NAN, |b| DVec2::new(b.x / b.z, b.y / b.z));
        }
        Ok(projection_us)
    }

    /// Checks the query; returns the number of features used (capacity-truncated).
    fn validate(&self, query: &Query<'_>) -> Result<usize, QueryError> {
        let total = query.keypoints.len();
        if total == 0 {
            return Err(QueryError::NoFeatures);
        }
        let expected = total.saturating_mul(self.row_bytes);
        if query.descriptors.len() != expected {
            return Err(QueryError::DescriptorBytes {
                got: query.descriptors.len(),
                expected,
                features: total,
                row_bytes: self.row_bytes,
            });
        }
        let (w, h) = (query.camera.width as f32, query.camera.height as f32);
        for (index, kp) in query.keypoints.iter().enumerate() {
            if !(kp[0] >= 0.0 && kp[1] >= 0.0 && kp[0] <= w && kp[1] <= h) {
                return Err(QueryError::InvalidKeypoint {
                    index,
                    width: query.camera.width,
                    height: query.camera.height,
                });
            }
        }
        let meta = self.map.meta();
        let map_has_global = self.map.global_descriptors().is_some();
        if let (None, Some(g)) = (query.candidates, query.global) {
            // With a prior, retrieval works without global descriptors (nearest images).
            if !map_has_global && query.prior.is_none() {
                return Err(QueryError::NoRetrieval);
            }
            let expected = meta.global_source_dim.get() as usize;
            if map_has_global && g.len() != expected {
                return Err(QueryError::GlobalDimension { got: g.len(), expected });
            }
            if map_has_global && (!g.iter().all(|v| v.is_finite()) || g.iter().all(|v| *v == 0.0)) {
                return Err(QueryError::GlobalNotFinite);
            }
        }
        if let Some(c) = query.candidates {
            let images = self.map.images().len();
            if let Some(&bad) = c.iter().find(|&&c| c as usize >= images) {
                return Err(QueryError::InvalidCandidate(bad));
            }
        }
        if query.prior.is_some_and(|p| !p.is_valid()) {
            return Err(QueryError::InvalidPrior);
        }
        if self.config.mode == Mode::Semantic && (query.labels.is_none() || meta.has_labels.get() == 0) {
            return Err(QueryError::NoSemantics);
        }
        Ok(total.min(self.config.capacities.max_query_features))
    }
}

/// Checks the final estimate of `out` against the prior: records the distance, and turns a
/// disagreeing pose into `Rejected(PriorDisagreement)`, unless this is the fallback run and
/// the confidence reaches `override_confidence`.
fn judge_prior(out: &mut Localization, prior: &Prior, options: &PriorOptions, fell_back: bool) {
    let outcome = out.prior.get_or_insert_with(PriorOutcome::default);
    outcome.fell_back = fell_back;
    let Some(estimate) = out.estimate else {
        outcome.distance = None;
        outcome.agrees = false;
        return;
    };
    // The final stage has measured it, except for retrieval mode's estimate.
    let distance = out.evidence.prior_distance.unwrap_or_else(|| prior.check_distance(estimate.center(), options));
    outcome.distance = Some(distance);
    outcome.agrees = distance <= options.gate_sigmas;
    let overruled = fell_back && out.confidence >= options.override_confidence;
    if !outcome.agrees && !overruled && out.status == Status::Localized {
        out.status = Status::Rejected(RejectReason::PriorDisagreement);
        out.pose = None;
    }
}

/// Clamps the capacities and k, and refuses values no localizer can run with.
fn validate_config(config: &mut LocalizerConfig) -> Result<(), SetupError> {
    let caps = &mut config.capacities;
    caps.max_candidates = caps.max_candidates.clamp(1, MAX_REPORTED_CANDIDATES);
    if caps.max_query_features == 0 || caps.max_matches_per_candidate == 0 || caps.max_pooled_matches == 0 {
        return Err(SetupError::Config("capacities must be positive"));
    }
    if config.threads == 0 {
        return Err(SetupError::Config("threads must be at least 1"));
    }
    if !(config.ratio > 0.0 && config.ratio <= 1.0) {
        return Err(SetupError::Config("ratio must be in (0, 1]"));
    }
    if let SemanticWeighting::RelativeAgreement { full_weight_at, .. } = config.semantic_weighting
        && !(full_weight_at > 0.0 && full_weight_at <= 1.0)
    {
        return Err(SetupError::Config("semantic_weighting.full_weight_at must be in (0, 1]"));
    }
    check_min_confidence(config.min_confidence)?;
    if !(0.0..=1.0).contains(&config.prior.min_confidence) {
        return Err(SetupError::Config("prior.min_confidence must be in [0, 1]"));
    }
    config.k = config.k.clamp(1, config.capacities.max_candidates);
    Ok(())
}

fn check_min_confidence(min_confidence: f64) -> Result<(), SetupError> {
    if (0.0..=1.0).contains(&min_confidence) {
        Ok(())
    } else {
        Err(SetupError::Config("min_confidence must be in [0, 1]"))
    }
}
