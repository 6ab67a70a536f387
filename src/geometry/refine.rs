//! Levenberg-Marquardt refinement of an absolute pose on 2D-3D correspondences.
//!
//! Residuals are reprojection errors in the **normalized image plane**:
//! `r_i = (p_x / p_z - x_i, p_y / p_z - y_i)` with `p = R X_i + t` the camera-frame point
//! and `x_i` undistorted normalized image coordinates (pixels / focal length). The cost is
//! `sum_i w_i loss(|r_i|^2)` with an optional per-correspondence weight `w_i` and a
//! [`RobustLoss`], minimised by iteratively reweighted Gauss-Newton steps with
//! Marquardt damping.
//!
//! Pose update (on SO(3) x R^3, **left perturbation in the camera frame**): a step
//! `delta = (omega, dt)` maps every camera-frame point `p` to `exp([omega]x) p + dt`, i.e.
//! `R <- exp([omega]x) R` and `t <- exp([omega]x) t + dt`. Perturbing in the camera frame
//! keeps the rotation and translation columns of the Jacobian decoupled even when the map's
//! origin is kilometres away. The 6x6 normal equations live on the stack (nalgebra
//! `Matrix6` and its Cholesky): no allocation.

use glam::{DMat3, DQuat, DVec2, DVec3};
use nalgebra::{Matrix6, Vector6};

use super::loss::RobustLoss;
use super::pose::Pose;
use crate::sys::workers::{Workers, both_halves};

/// Options of [`refine_pose`].
#[derive(Clone, Copy, Debug)]
#[non_exhaustive]
pub struct RefineOptions {
    /// Maximum number of Levenberg-Marquardt iterations (accepted or rejected steps).
    /// Default: 30.
    pub max_iterations: u32,
    /// Initial Marquardt damping (relative to the normal equations' diagonal). Default: 1e-3.
    pub initial_lambda: f64,
    /// Stop once a step's norm (radians and map units) falls below this. Default: 1e-10.
    pub step_tolerance: f64,
    /// Stop once the gradient's largest component falls below this. Default: 1e-14.
    pub gradient_tolerance: f64,
}

impl Default for RefineOptions {
    fn default() -> Self {
        Self { max_iterations: 30, initial_lambda: 1e-3, step_tolerance: 1e-10, gradient_tolerance: 1e-14 }
    }
}

impl RefineOptions {
    /// Sets [`RefineOptions::max_iterations`].
    pub fn max_iterations(mut self, value: u32) -> Self {
        self.max_iterations = value;
        self
    }
    /// Sets [`RefineOptions::initial_lambda`].
    pub fn initial_lambda(mut self, value: f64) -> Self {
        self.initial_lambda = value;
        self
    }
    /// Sets [`RefineOptions::step_tolerance`].
    pub fn step_tolerance(mut self, value: f64) -> Self {
        self.step_tolerance = value;
        self
    }
    /// Sets [`RefineOptions::gradient_tolerance`].
    pub fn gradient_tolerance(mut self, value: f64) -> Self {
        self.gradient_tolerance = value;
        self
    }
}

/// What a refinement did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RefineSummary {
    /// Iterations run (accepted and rejected steps).
    pub iterations: u32,
    /// Robust cost of the initial pose (normalized-plane units squared).
    pub initial_cost: f64,
    /// Robust cost of the returned pose (never above `initial_cost`).
    pub final_cost: f64,
    /// Whether a tolerance was met (rather than the iteration cap or a stalled damping).
    pub converged: bool,
    /// Correspondences that contributed (finite, in front of the initial camera).
    pub num_used: u32,
}

/// Applies a step `delta = (omega_x, omega_y, omega_z, dt_x, dt_y, dt_z)` as a left
/// perturbation in the camera frame: `R <- exp([omega]x) R`, `t <- exp([omega]x) t + dt`.
pub fn apply_update(pose: &Pose, delta: &[f64; 6]) -> Pose {
    let dq = DQuat::from_scaled_axis(DVec3::new(delta[0], delta[1], delta[2]));
    Pose {
        rotation: (dq * pose.rotation).normalize(),
        translation: dq * pose.translation + DVec3::new(delta[3], delta[4], delta[5]),
    }
}

/// The normalized-plane residual of one correspondence and its 2x6 Jacobian with respect
/// to the step of [`apply_update`] (rows: x, y; columns: omega, dt). `None` when the point
/// is not in front of the camera (`z <= 1e-12`) or anything is not finite.
#[inline]
pub fn residual_and_jacobian(
    rotation: &DMat3,
    translation: DVec3,
    image_point: DVec2,
    world_point: DVec3,
) -> Option<(DVec2, [[f64; 6]; 2])> {
    camera_point_residual_and_jacobian(*rotation * world_point + translation, image_point)
}

/// [`residual_and_jacobian`] of the camera-frame point `p = R X + t`.
#[inline]
fn camera_point_residual_and_jacobian(p: DVec3, image_point: DVec2) -> Option<(DVec2, [[f64; 6]; 2])> {
    if !(p.z > 1e-12) {
        return None;
    }
    let inv_z = 1.0 / p.z;
    let u = p.x * inv_z;
    let v = p.y * inv_z;
    let r = DVec2::new(u - image_point.x, v - image_point.y);
    if !r.is_finite() {
        return None;
    }
    // d(u, v)/dp = (1/z) [[1, 0, -u], [0, 1, -v]]; dp/domega = -[p]x; dp/dt = I.
    let (px, py, pz) = (p.x, p.y, p.z);
    let jx = [inv_z * (-u * py), inv_z * (pz + u * px), inv_z * (-py), inv_z, 0.0, -u * inv_z];
    let jy = [inv_z * (-pz - v * py), inv_z * (v * px), inv_z * px, 0.0, inv_z, -v * inv_z];
    Some((r, [jx, jy]))
}

/// Refines `pose` (world-to-camera) on all correspondences: `image_points` are undistorted
/// normalized image coordinates `(x/z, y/z)`, `world_points` their 3D points, `weights`
/// optional non-negative per-correspondence weights (others count as zero). Only the first
/// `min(len)` entries of the slices are used. Returns the refined pose (never of higher
/// cost than the input) and a summary. Allocation-free.
pub fn refine_pose<L: RobustLoss>(
    pose: &Pose,
    image_points: &[DVec2],
    world_points: &[DVec3],
    weights: Option<&[f64]>,
    loss: &L,
    opts: &RefineOptions,
) -> (Pose, RefineSummary) {
    refine_pose_on(pose, image_points, world_points, weights, None, loss, opts)
}

/// [`refine_pose`] on the subset `indices` of the correspondences (all when `None`);
/// out-of-range indices are ignored.
pub fn refine_pose_on<L: RobustLoss>(
    pose: &Pose,
    image_points: &[DVec2],
    world_points: &[DVec3],
    weights: Option<&[f64]>,
    indices: Option<&[u32]>,
    loss: &L,
    opts: &RefineOptions,
) -> (Pose, RefineSummary) {
    refine_pose_summed(pose, image_points, world_points, weights, indices, loss, opts, &mut Summation::Whole)
}

/// How a refinement takes its sums over the correspondences.
pub(crate) enum Summation<'w> {
    /// One pass in index order (the public functions).
    Whole,
    /// Two fixed halves of the correspondences, added first + second: the same numbers
    /// whether `workers` runs the halves at the same time or this thread runs them in turn,
    /// so results do not depend on the thread count.
    Halves(Option<&'w mut Workers>),
}

/// [`refine_pose_on`] with its sums taken as `summation` says.
#[allow(clippy::too_many_arguments)] // `refine_pose_on`'s arguments and the summation
pub(crate) fn refine_pose_summed<L: RobustLoss>(
    pose: &Pose,
    image_points: &[DVec2],
    world_points: &[DVec3],
    weights: Option<&[f64]>,
    indices: Option<&[u32]>,
    loss: &L,
    opts: &RefineOptions,
    summation: &mut Summation<'_>,
) -> (Pose, RefineSummary) {
    let n = image_points.len().min(world_points.len());
    let problem = Problem { image_points: &image_points[..n], world_points: &world_points[..n], weights, indices };
    levenberg_marquardt(pose, &problem, loss, opts, summation)
}

/// The damped Gauss-Newton loop of every refinement.
fn levenberg_marquardt<L: RobustLoss>(
    pose: &Pose,
    problem: &Problem<'_>,
    loss: &L,
    opts: &RefineOptions,
    summation: &mut Summation<'_>,
) -> (Pose, RefineSummary) {
    let mut summary = RefineSummary::default();
    if !pose.is_finite() {
        return (*pose, summary);
    }
    let mut current = *pose;
    let initial = problem.summed_evaluation(&current, loss, summation, true);
    let mut cost = initial.cost;
    summary.initial_cost = cost;
    summary.final_cost = cost;
    summary.num_used = initial.used;
    if initial.used == 0 {
        return (current, summary);
    }
    let mut lambda = opts.initial_lambda;
    let mut normal = initial.normal;
    while summary.iterations < opts.max_iterations {
        summary.iterations += 1;
        let (h, g) = normal;
        if g.amax() < opts.gradient_tolerance {
            summary.converged = true;
            break;
        }
        let mut damped = h;
        for k in 0..6 {
            damped[(k, k)] += lambda * h[(k, k)].max(1e-12);
        }
        let Some(chol) = damped.cholesky() else {
            lambda *= 10.0;
            if lambda > 1e12 {
                break;
            }
            continue;
        };
        let step = -chol.solve(&g);
        let delta = [step[0], step[1], step[2], step[3], step[4], step[5]];
        let candidate = apply_update(&current, &delta);
        // The candidate's normal equations serve only a next step from it: none after the
        // last iteration or once accepting it meets the step tolerance. Where they may
        // serve, one pass over the correspondences gives them with the cost.
        let converges = step.norm() < opts.step_tolerance * (1.0 + candidate.translation.length());
        let wanted = summary.iterations < opts.max_iterations && !converges;
        let evaluation = problem.summed_evaluation(&candidate, loss, summation, wanted);
        if evaluation.cost.is_finite() && evaluation.cost < cost {
            current = candidate;
            cost = evaluation.cost;
            lambda = (lambda * 0.1).max(1e-12);
            if converges {
                summary.converged = true;
                break;
            }
            normal = evaluation.normal;
        } else {
            lambda *= 10.0;
            if lambda > 1e12 || step.norm() < opts.step_tolerance {
                summary.converged = step.norm() < opts.step_tolerance;
                break;
            }
        }
    }
    summary.final_cost = cost;
    (current, summary)
}

#[derive(Clone, Copy)]
struct Problem<'a> {
    image_points: &'a [DVec2],
    world_points: &'a [DVec3],
    weights: Option<&'a [f64]>,
    indices: Option<&'a [u32]>,
}

/// Problems of at least this many correspondences have their halves summed on two
/// workers. A job costs the caller a round trip to the other worker (about 1 us while it
/// polls, as it does between the final stage's jobs; 100-200 us once it sleeps, see
/// `sys::workers`); a half of 512 correspondences takes about 25 us. Smaller problems sum
/// both halves on the calling thread (the same numbers). On the city world 1,024 and 4,096
/// gave the same p99 (`map-tools bench`, back to back) and 1,024 a lower p50.
const PARALLEL_MIN_CORRESPONDENCES: usize = 1024;

impl<'a> Problem<'a> {
    /// Correspondences the problem iterates over (before skipping unusable ones).
    fn len(&self) -> usize {
        self.indices.map_or(self.image_points.len(), <[u32]>::len)
    }

    /// The problem's correspondences in two halves (of its index list, or of its points).
    fn halves(&self) -> [Problem<'a>; 2] {
        match self.indices {
            Some(indices) => {
                let (first, second) = indices.split_at(indices.len() / 2);
                [Problem { indices: Some(first), ..*self }, Problem { indices: Some(second), ..*self }]
            }
            None => {
                let mid = self.image_points.len() / 2;
                let (images, worlds) = (self.image_points.split_at(mid), self.world_points.split_at(mid));
                // Weights shorter than the points weigh the rest zero, in either half.
                let weights = self.weights.map(|w| w.split_at(mid.min(w.len())));
                [
                    Problem {
                        image_points: images.0,
                        world_points: worlds.0,
                        weights: weights.map(|w| w.0),
                        indices: None,
                    },
                    Problem {
                        image_points: images.1,
                        world_points: worlds.1,
                        weights: weights.map(|w| w.1),
                        indices: None,
                    },
                ]
            }
        }
    }

    /// `f` of both halves: on the two workers when there are (and the problem is large
    /// enough to gain), else one after the other.
    fn on_halves<T: Send>(&self, summation: &mut Summation<'_>, f: impl Fn(&Problem<'_>) -> T + Sync) -> [T; 2] {
        let halves = self.halves();
        let workers = match summation {
            Summation::Halves(Some(workers)) if self.len() >= PARALLEL_MIN_CORRESPONDENCES => Some(&mut **workers),
            _ => None,
        };
        both_halves(workers, |half| f(&halves[half]))
    }

    /// The cost at `pose` and, when `with_normal_equations`, the normal equations there,
    /// summed as `summation` says.
    fn summed_evaluation<L: RobustLoss>(
        &self,
        pose: &Pose,
        loss: &L,
        summation: &mut Summation<'_>,
        with_normal_equations: bool,
    ) -> Evaluation {
        if let Summation::Whole = summation {
            return self.evaluation(pose, loss, with_normal_equations);
        }
        let [a, b] = self.on_halves(summation, |half| half.evaluation(pose, loss, with_normal_equations));
        Evaluation {
            cost: a.cost + b.cost,
            used: a.used + b.used,
            normal: (a.normal.0 + b.normal.0, a.normal.1 + b.normal.1),
        }
    }

    /// Calls `f(index, weight)` for each usable correspondence.
    #[inline]
    fn for_each(&self, mut f: impl FnMut(usize, f64)) {
        let weight = |i: usize| -> f64 {
            match self.weights {
                None => 1.0,
                Some(w) => match w.get(i) {
                    Some(v) if *v > 0.0 && v.is_finite() => *v,
                    _ => 0.0,
                },
            }
        };
        match self.indices {
            None => {
                for i in 0..self.image_points.len() {
                    let w = weight(i);
                    if w > 0.0 {
                        f(i, w);
                    }
                }
            }
            Some(indices) => {
                for &i in indices {
                    let i = i as usize;
                    if i < self.image_points.len() {
                        let w = weight(i);
                        if w > 0.0 {
                            f(i, w);
                        }
                    }
                }
            }
        }
    }

    /// The robust cost at `pose` and the correspondences it counts, and, when
    /// `with_normal_equations`, the Gauss-Newton normal equations `(J^T W J, J^T W r)`
    /// there (zero otherwise), in one pass: the projections are shared, every sum is taken
    /// in index order as a pass of its own would.
    fn evaluation<L: RobustLoss>(&self, pose: &Pose, loss: &L, with_normal_equations: bool) -> Evaluation {
        let r = pose.rotation_matrix();
        let t = pose.translation;
        let mut cost = 0.0;
        let mut used = 0;
        // Plain arrays in the hot loop (no index checks); upper triangle only.
        let mut h = [[0.0f64; 6]; 6];
        let mut g = [0.0f64; 6];
        self.for_each(|i, w| {
            let p = r * self.world_points[i] + t;
            if !(p.z > 1e-12) {
                return;
            }
            let e = DVec2::new(p.x / p.z, p.y / p.z) - self.image_points[i];
            let r2 = e.length_squared();
            if r2.is_finite() {
                cost += w * loss.loss(r2);
                used += 1;
            }
            if !with_normal_equations {
                return;
            }
            if let Some((res, jac)) = camera_point_residual_and_jacobian(p, self.image_points[i]) {
                let weight = w * loss.weight(res.length_squared());
                for (row, rv) in jac.iter().zip([res.x, res.y]) {
                    for a in 0..6 {
                        let wa = weight * row[a];
                        g[a] += wa * rv;
                        for b in a..6 {
                            h[a][b] += wa * row[b];
                        }
                    }
                }
            }
        });
        let hm = Matrix6::from_fn(|a, b| if a <= b { h[a][b] } else { h[b][a] });
        Evaluation { cost, used, normal: (hm, Vector6::from_column_slice(&g)) }
    }
}

/// What one pass over a problem's correspondences gives: see [`Problem::evaluation`].
struct Evaluation {
    cost: f64,
    used: u32,
    normal: (Matrix6<f64>, Vector6<f64>),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::loss::{CauchyLoss, TrivialLoss};
    use crate::rng::SplitMix64;

    #[test]
    fn jacobian_matches_finite_differences() {
        let mut rng = SplitMix64::new(9);
        for _ in 0..50 {
            let pose = Pose::new(
                DQuat::from_scaled_axis(DVec3::new(rng.normal(), rng.normal(), rng.normal()) * 0.5),
                DVec3::new(rng.normal(), rng.normal(), 6.0 + rng.normal()),
            );
            let world = DVec3::new(rng.normal(), rng.normal(), rng.normal());
            let image = DVec2::new(rng.normal() * 0.1, rng.normal() * 0.1);
            let Some((r0, jac)) = residual_and_jacobian(&pose.rotation_matrix(), pose.translation, image, world) else {
                continue;
            };
            for k in 0..6 {
                let h = 1e-6;
                let mut plus = [0.0; 6];
                plus[k] = h;
                let mut minus = [0.0; 6];
                minus[k] = -h;
                let pp = apply_update(&pose, &plus);
                let pm = apply_update(&pose, &minus);
                let (rp, _) = residual_and_jacobian(&pp.rotation_matrix(), pp.translation, image, world).unwrap();
                let (rm, _) = residual_and_jacobian(&pm.rotation_matrix(), pm.translation, image, world).unwrap();
                let numeric = (rp - rm) / (2.0 * h);
                assert!(
                    (numeric.x - jac[0][k]).abs() < 1e-6 * (1.0 + numeric.x.abs()),
                    "col {k} x: {numeric} vs {jac:?} (r0 {r0})"
                );
                assert!(
                    (numeric.y - jac[1][k]).abs() < 1e-6 * (1.0 + numeric.y.abs()),
                    "col {k} y: {numeric} vs {jac:?}"
                );
            }
        }
    }

    #[test]
    fn refinement_recovers_a_perturbed_pose() {
        let mut rng = SplitMix64::new(21);
        let truth = Pose::new(DQuat::from_rotation_y(0.3), DVec3::new(0.2, -0.1, 1.0));
        let mut image = Vec::new();
        let mut world = Vec::new();
        for _ in 0..50 {
            let cam = DVec3::new(rng.normal() * 2.0, rng.normal(), 5.0 + 5.0 * rng.next_f64());
            world.push(truth.inverse().transform(cam));
            image.push(DVec2::new(cam.x / cam.z, cam.y / cam.z));
        }
        let start = apply_update(&truth, &[0.02, -0.03, 0.01, 0.1, -0.05, 0.2]);
        let (refined, summary) = refine_pose(&start, &image, &world, None, &TrivialLoss, &RefineOptions::default());
        assert!(summary.final_cost < 1e-20, "{summary:?}");
        assert!(refined.rotation_error_deg(&truth) < 1e-8 && refined.position_error(&truth) < 1e-8);
        let (refined, _) = refine_pose(&start, &image, &world, None, &CauchyLoss::new(0.01), &RefineOptions::default());
        assert!(refined.position_error(&truth) < 1e-8);
    }

    /// The cost and the normal equations as two passes of their own would sum them: the
    /// one-pass evaluation must give the same numbers, bit for bit.
    fn two_pass_reference(problem: &Problem<'_>, pose: &Pose, loss: &CauchyLoss) -> Evaluation {
        let (r, t) = (pose.rotation_matrix(), pose.translation);
        let (mut cost, mut used) = (0.0, 0);
        problem.for_each(|i, w| {
            let p = r * problem.world_points[i] + t;
            if p.z > 1e-12 {
                let r2 = (DVec2::new(p.x / p.z, p.y / p.z) - problem.image_points[i]).length_squared();
                if r2.is_finite() {
                    cost += w * loss.loss(r2);
                    used += 1;
                }
            }
        });
        let (mut h, mut g) = ([[0.0f64; 6]; 6], [0.0f64; 6]);
        problem.for_each(|i, w| {
            let Some((res, jac)) = residual_and_jacobian(&r, t, problem.image_points[i], problem.world_points[i])
            else {
                return;
            };
            let weight = w * loss.weight(res.length_squared());
            for (row, rv) in jac.iter().zip([res.x, res.y]) {
                for a in 0..6 {
                    g[a] += weight * row[a] * rv;
                    for b in a..6 {
                        h[a][b] += weight * row[a] * row[b];
                    }
                }
            }
        });
        let hm = Matrix6::from_fn(|a, b| if a <= b { h[a][b] } else { h[b][a] });
        Evaluation { cost, used, normal: (hm, Vector6::from_column_slice(&g)) }
    }

    #[test]
    fn one_pass_evaluation_sums_as_two_passes() {
        let mut rng = SplitMix64::new(5);
        let pose = Pose::new(DQuat::from_rotation_y(0.3), DVec3::new(0.2, -0.1, 1.5));
        let (mut image, mut world) = (Vec::new(), Vec::new());
        for k in 0..300 {
            // Every seventh point behind the camera, so that some are skipped.
            let z = if k % 7 == 0 { -2.0 } else { 2.0 + 5.0 * rng.next_f64() };
            world.push(pose.inverse().transform(DVec3::new(rng.normal(), rng.normal(), z)));
            image.push(DVec2::new(rng.normal() * 0.3, rng.normal() * 0.3));
        }
        let weights: Vec<f64> = (0..world.len()).map(|k| if k % 5 == 0 { 0.0 } else { rng.next_f64() }).collect();
        let indices: Vec<u32> = (0..world.len() as u32).rev().filter(|i| i % 3 != 0).collect();
        let loss = CauchyLoss::new(0.05);
        for (weights, indices) in [(None, None), (Some(&weights[..]), Some(&indices[..]))] {
            let problem = Problem { image_points: &image, world_points: &world, weights, indices };
            let reference = two_pass_reference(&problem, &pose, &loss);
            let both = problem.evaluation(&pose, &loss, true);
            let cost_only = problem.evaluation(&pose, &loss, false);
            assert!(reference.used > 0 && reference.used < world.len() as u32);
            assert_eq!((both.cost.to_bits(), both.used), (reference.cost.to_bits(), reference.used));
            assert_eq!((cost_only.cost.to_bits(), cost_only.used), (reference.cost.to_bits(), reference.used));
            assert_eq!(both.normal, reference.normal, "the normal equations, bit for bit");
        }
    }

    #[test]
    fn halves_give_one_result_at_any_thread_count() {
        let mut rng = SplitMix64::new(33);
        let truth = Pose::new(DQuat::from_rotation_x(-0.2), DVec3::new(-0.4, 0.3, 2.0));
        let (mut image, mut world) = (Vec::new(), Vec::new());
        // Both problems (all points, and two thirds of them by index) are large enough for
        // the two workers.
        for _ in 0..3 * PARALLEL_MIN_CORRESPONDENCES / 2 + 1 {
            let cam = DVec3::new(rng.normal() * 2.0, rng.normal(), 4.0 + 6.0 * rng.next_f64());
            world.push(truth.inverse().transform(cam));
            // Noise, so that the sums' rounding matters.
            image.push(DVec2::new(cam.x / cam.z + 1e-3 * rng.normal(), cam.y / cam.z + 1e-3 * rng.normal()));
        }
        let weights: Vec<f64> = (0..world.len()).map(|_| rng.next_f64()).collect();
        let indices: Vec<u32> = (0..world.len() as u32).filter(|i| i % 3 != 1).collect();
        assert!(indices.len() >= PARALLEL_MIN_CORRESPONDENCES);
        let start = apply_update(&truth, &[0.01, 0.02, -0.01, 0.05, 0.1, -0.1]);
        let loss = CauchyLoss::new(0.002);
        let options = RefineOptions::default();
        let mut workers = Workers::new(2, "refine-test").unwrap();
        for (weights, indices) in [(None, None), (Some(&weights[..]), Some(&indices[..]))] {
            let run = |summation: &mut Summation<'_>| {
                refine_pose_summed(&start, &image, &world, weights, indices, &loss, &options, summation)
            };
            let (serial, serial_summary) = run(&mut Summation::Halves(None));
            let (parallel, parallel_summary) = run(&mut Summation::Halves(Some(&mut workers)));
            assert_eq!(serial, parallel, "the halves on one thread and on two");
            assert_eq!(serial_summary, parallel_summary);
            let (whole, _) = run(&mut Summation::Whole);
            assert!(whole.position_error(&serial) < 1e-9 && whole.rotation_error_deg(&serial) < 1e-7);
            assert!(serial.position_error(&truth) < 0.05, "{}", serial.position_error(&truth));
        }
    }
}
