//! The controller's state machine: batches in, selections and commands out.

use egonav_core::math::{Isometry3, Point3, wrap_angle, yaw_of};
use egonav_core::{Trajectory, VelocityCommand};
use egonav_vm::ObstacleIndex;

use crate::{Clustering, LatencyEstimator, ParamError, Plan, PlanPoint, RhcParams, follow, kmeans};

/// One batch of predicted futures.
#[derive(Clone, Copy, Debug)]
pub struct PredictionBatch<'a> {
    /// Time of the observation the batch was predicted from, s.
    pub observed_at: f64,
    /// The egocentric frame of that observation (the candidates are expressed in it).
    pub world_from_ego: Isometry3,
    /// The candidates, `[100, 9]` each.
    pub candidates: &'a [Trajectory],
}

/// Why the controller has no command: the caller commands a safe stop and logs the reason.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum StopReason {
    /// The batch was empty.
    #[error("the predictor returned no candidates")]
    EmptyBatch,
    /// A candidate held NaN or infinity: the predictor is not to be trusted for this batch.
    #[error("candidate {candidate} of the batch is not finite")]
    NonFinitePrediction {
        /// Index of the first bad candidate.
        candidate: usize,
    },
    /// Every candidate collides with the visual memory.
    #[error("all {candidates} candidates collide with the visual memory")]
    NoCollisionFreeCandidate {
        /// How many there were.
        candidates: usize,
        /// With a turning recovery: the most open bearing, rad in the batch's egocentric frame
        /// (left positive).
        open_bearing: Option<f32>,
    },
    /// No plan yet (or it was reset).
    #[error("no plan yet")]
    NoPlan,
    /// The plan ended before the next batch arrived.
    #[error("the plan ended at t = {end} s (now {now} s)")]
    PlanExhausted {
        /// The plan's last time stamp.
        end: f64,
        /// The present.
        now: f64,
    },
}

/// The score of one cluster.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClusterScore {
    /// Centre at the cluster horizon, egocentric frame of the batch.
    pub centre: [f32; 2],
    /// Members.
    pub size: usize,
    /// Share of the kept candidates.
    pub popularity: f32,
    /// Distance of the centre to the previous intention point, m (0 without one).
    pub momentum_penalty: f32,
    /// popularity − momentum_weight × momentum_penalty.
    pub score: f32,
}

/// What the controller did with a batch: everything a recording or a plot needs.
#[derive(Clone, Debug, PartialEq)]
pub struct Selection {
    /// Indices (into the batch) of the collision-free candidates.
    pub kept: Vec<usize>,
    /// The clustering of the kept candidates (assignment in `kept` order).
    pub clustering: Clustering,
    /// One score per cluster.
    pub scores: Vec<ClusterScore>,
    /// The winning cluster.
    pub chosen_cluster: usize,
    /// Index into the batch of the executed candidate (the winner's medoid).
    pub chosen_candidate: usize,
    /// The new intention point (the winner's centre), world frame.
    pub intention_in_world: [f32; 2],
    /// The latency estimate after this batch, s.
    pub latency_s: f64,
    /// Steps of the medoid discarded as already past.
    pub discarded_steps: usize,
    /// Whether the previous batch was selected from too (no stop between the two).
    pub consecutive: bool,
}

/// A selection whose winning cluster's centre lies farther than this from the previous
/// intention point switched to another cluster, m. Walking on along the same mode moves the
/// intention point (2 s ahead) by one batch period's walk, ≈ 0.5 m at 1 m/s and the paper's ≈ 2 Hz;
/// the two branches of a junction or the two sides of an obstacle lie 1.5 m or more apart there.
pub const CLUSTER_SWITCH_M: f32 = 1.0;

impl Selection {
    /// Whether the executed cluster switched between consecutive replanning steps: the batch
    /// before this one was selected from too, and the winner's centre is more than
    /// [`CLUSTER_SWITCH_M`] from that selection's intention point. What the momentum term is for
    /// (the paper's "consistency across consecutive replanning steps"); a new choice after a stop
    /// (nothing free, a recovery turn, a takeover) is no switch.
    pub fn is_cluster_switch(&self) -> bool {
        self.consecutive && self.scores[self.chosen_cluster].momentum_penalty > CLUSTER_SWITCH_M
    }

    /// The cluster of each of a batch's `candidates`, in batch order: `None` for those dropped as
    /// colliding.
    pub fn candidate_clusters(&self, candidates: usize) -> Vec<Option<usize>> {
        let mut cluster = vec![None; candidates];
        for (&i, &c) in self.kept.iter().zip(&self.clustering.assignment) {
            if let Some(slot) = cluster.get_mut(i) {
                *slot = Some(c);
            }
        }
        cluster
    }
}

/// The receding-horizon controller.
#[derive(Clone, Debug)]
pub struct RecedingHorizonController {
    params: RhcParams,
    latency: LatencyEstimator,
    intention_in_world: Option<[f32; 2]>,
    plan: Option<Plan>,
    previous: Option<Plan>,
    blend_start: f64,
    /// While recovering: the world heading the robot turns to in place.
    recovery_heading: Option<f32>,
    /// Whether the last batch was selected from (no stop since).
    selected_last: bool,
}

/// A recovery turn ends within this of its heading, rad (about 8.6°).
const RECOVERY_DONE_RAD: f32 = 0.15;

impl RecedingHorizonController {
    /// A controller with no plan and no intention yet.
    pub fn new(params: RhcParams) -> Result<Self, ParamError> {
        params.validate()?;
        Ok(Self {
            latency: LatencyEstimator::new(params.latency),
            params,
            intention_in_world: None,
            plan: None,
            previous: None,
            blend_start: f64::NEG_INFINITY,
            recovery_heading: None,
            selected_last: false,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &RhcParams {
        &self.params
    }

    /// The latency estimate, s.
    pub fn latency_s(&self) -> f64 {
        self.latency.estimate_s()
    }

    /// The current plan, if any.
    pub fn plan(&self) -> Option<&Plan> {
        self.plan.as_ref()
    }

    /// Forgets the plan and the intention (after a takeover, or when the data went stale); the
    /// latency estimate is kept.
    pub fn reset(&mut self) {
        self.plan = None;
        self.previous = None;
        self.intention_in_world = None;
        self.recovery_heading = None;
        self.selected_last = false;
    }

    /// Takes a batch that became available at `now`: filter, cluster, score, select, and replace
    /// the plan. On a [`StopReason`] the plan is dropped, so the robot stops until a good batch.
    /// The same as [`assess`] followed by [`Self::on_assessed`].
    pub fn on_prediction(
        &mut self,
        batch: &PredictionBatch<'_>,
        index: &ObstacleIndex,
        now: f64,
    ) -> Result<Selection, StopReason> {
        let assessment = assess(&self.params, batch.candidates, index);
        self.on_assessed(batch, assessment, now)
    }

    /// Takes a batch that became available at `now`, already [`assess`]ed (elsewhere, say on the
    /// thread that predicted it; the assessment must be of this batch): score the clusters,
    /// select, and replace the plan. On a [`StopReason`], the assessment's included, the plan is
    /// dropped.
    pub fn on_assessed(
        &mut self,
        batch: &PredictionBatch<'_>,
        assessment: Result<Assessment, StopReason>,
        now: f64,
    ) -> Result<Selection, StopReason> {
        let consecutive = std::mem::take(&mut self.selected_last);
        let result = assessment.and_then(|a| self.select(batch, a, now, consecutive));
        self.selected_last = result.is_ok();
        self.recovery_heading = None;
        if let Err(reason) = &result {
            self.plan = None;
            self.previous = None;
            if let StopReason::NoCollisionFreeCandidate { open_bearing: Some(b), .. } = reason
                && b.abs() > RECOVERY_DONE_RAD
            {
                self.recovery_heading = Some(wrap_angle(yaw_of(&batch.world_from_ego.rotation) + b));
            }
        }
        result
    }

    fn select(
        &mut self,
        batch: &PredictionBatch<'_>,
        assessment: Assessment,
        now: f64,
        consecutive: bool,
    ) -> Result<Selection, StopReason> {
        let p = self.params;
        debug_assert_eq!(assessment.candidates, batch.candidates.len(), "an assessment of another batch");
        let Assessment { kept, clustering, .. } = assessment;
        let latency_s = self.latency.observe(now - batch.observed_at);

        let sizes = clustering.sizes();
        let ego_from_world = batch.world_from_ego.inverse();
        let previous_intention = self.intention_in_world.map(|[x, y]| {
            let q = ego_from_world * Point3::new(x, y, batch.world_from_ego.translation.z);
            [q.x, q.y]
        });
        let scores: Vec<ClusterScore> = clustering
            .centres
            .iter()
            .zip(&sizes)
            .map(|(centre, &size)| {
                let popularity = size as f32 / kept.len() as f32;
                let momentum_penalty = previous_intention
                    .map_or(0.0, |q| ((centre[0] - q[0]).powi(2) + (centre[1] - q[1]).powi(2)).sqrt());
                ClusterScore {
                    centre: *centre,
                    size,
                    popularity,
                    momentum_penalty,
                    score: popularity - p.momentum_weight * momentum_penalty,
                }
            })
            .collect();
        // Best score; ties go to the larger, then the earlier cluster.
        let mut chosen_cluster = 0;
        for (i, s) in scores.iter().enumerate() {
            let best = &scores[chosen_cluster];
            if s.score > best.score || (s.score == best.score && s.size > best.size) {
                chosen_cluster = i;
            }
        }

        let members: Vec<usize> = kept
            .iter()
            .zip(&clustering.assignment)
            .filter(|(_, a)| **a == chosen_cluster)
            .map(|(i, _)| *i)
            .collect();
        let chosen_candidate = medoid(batch.candidates, &members);
        let centre = scores[chosen_cluster].centre;
        let centre_in_world = batch.world_from_ego * Point3::new(centre[0], centre[1], 0.0);
        self.intention_in_world = Some([centre_in_world.x, centre_in_world.y]);

        let medoid_traj = &batch.candidates[chosen_candidate];
        let (plan, discarded_steps) = if p.latency.compensate {
            let full =
                Plan::from_trajectory(medoid_traj, &batch.world_from_ego, batch.observed_at, p.step_dt);
            let before = full.points.len();
            let plan = full.after(batch.observed_at + latency_s);
            let discarded = before - plan.points.len();
            (plan, discarded)
        } else {
            // Uncompensated: the plan is executed as if it had been computed now.
            (Plan::from_trajectory(medoid_traj, &batch.world_from_ego, now, p.step_dt), 0)
        };
        self.previous = self.plan.take();
        self.plan = Some(plan);
        self.blend_start = now;

        Ok(Selection {
            kept,
            clustering,
            scores,
            chosen_cluster,
            chosen_candidate,
            intention_in_world: [centre_in_world.x, centre_in_world.y],
            latency_s,
            discarded_steps,
            consecutive,
        })
    }

    /// The blended reference at `t`: the new plan, faded in over the previous one for `blend_s`
    /// after it arrived.
    pub fn reference(&self, t: f64) -> Option<PlanPoint> {
        let current = self.plan.as_ref()?.at(t)?;
        let alpha = if self.params.blend_s > 0.0 {
            ((t - self.blend_start) / self.params.blend_s).clamp(0.0, 1.0)
        } else {
            1.0
        };
        match self.previous.as_ref().and_then(|prev| prev.at(t)) {
            Some(old) if alpha < 1.0 => Some(old.lerp(&current, alpha as f32)),
            _ => Some(current),
        }
    }

    /// The velocity command at `now` for a robot at `world_from_rig`.
    /// While a recovery turn is in progress (no plan): a turn in place toward its heading, then a
    /// stop once it is reached.
    pub fn command(&self, now: f64, world_from_rig: &Isometry3) -> Result<VelocityCommand, StopReason> {
        if self.plan.is_none()
            && let Some(heading) = self.recovery_heading
        {
            let error = wrap_angle(heading - yaw_of(&world_from_rig.rotation));
            if error.abs() <= RECOVERY_DONE_RAD {
                return Err(StopReason::NoPlan);
            }
            let f = &self.params.follower;
            let wz = (f.heading_gain * error).clamp(-f.max_yaw_rate, f.max_yaw_rate);
            return Ok(VelocityCommand::new(0.0, 0.0, wz));
        }
        let plan = self.plan.as_ref().ok_or(StopReason::NoPlan)?;
        let end = plan.end().ok_or(StopReason::NoPlan)?;
        let lookahead = self.params.follower.lookahead_s;
        let target_t = (now + lookahead).min(end);
        if target_t <= now {
            return Err(StopReason::PlanExhausted { end, now });
        }
        let target = self.reference(target_t).ok_or(StopReason::PlanExhausted { end, now })?;
        Ok(follow(&target, target_t - now, world_from_rig, &self.params.follower))
    }
}

/// The part of a batch's selection that needs no controller state: which candidates are free of
/// collision, and how they cluster. A pure function of the parameters and its inputs, so it can
/// run where the batch was predicted, off the control loop's thread. Opaque: what it found
/// reaches the caller as the [`Selection`] of [`RecedingHorizonController::on_assessed`].
#[derive(Clone, Debug, PartialEq)]
pub struct Assessment {
    /// Candidates in the batch assessed.
    candidates: usize,
    /// Indices (into the batch) of the collision-free candidates.
    kept: Vec<usize>,
    /// Their clustering at the cluster horizon (assignment in `kept` order).
    clustering: Clustering,
}

/// Steps 1 and 2 of a batch's selection (see the crate's documentation): refuses an empty or
/// non-finite batch and one with nothing collision-free, drops the candidates that collide with
/// `index` within `params.collision_steps`, and clusters the rest.
pub fn assess(
    params: &RhcParams,
    candidates: &[Trajectory],
    index: &ObstacleIndex,
) -> Result<Assessment, StopReason> {
    if candidates.is_empty() {
        return Err(StopReason::EmptyBatch);
    }
    if let Some(candidate) = candidates.iter().position(|c| c.as_tensor().iter().any(|v| !v.is_finite())) {
        return Err(StopReason::NonFinitePrediction { candidate });
    }
    // A robot already within the radius (its clearance at the batch's origin) may leave: a step
    // collides only where it is within the radius and nearer than the origin.
    let origin = index.clearance(&Point3::origin());
    let escaping = params.recovery.escape && origin <= index.query().radius;
    let collides =
        |p: &Point3| if escaping { crate::guard::approaches(index, p, origin) } else { index.collides(p) };
    let kept: Vec<usize> = (0..candidates.len())
        .filter(|&i| !candidates[i].positions().take(params.collision_steps).any(|p| collides(&p)))
        .collect();
    if kept.is_empty() {
        let open_bearing = params.recovery.turn.then(|| open_bearing(index, params));
        return Err(StopReason::NoCollisionFreeCandidate { candidates: candidates.len(), open_bearing });
    }
    let at_horizon: Vec<[f32; 2]> = kept
        .iter()
        .map(|&i| {
            let c = &candidates[i];
            let step = params.cluster_step.min(c.steps().saturating_sub(1));
            c.position(step).map_or([0.0, 0.0], |q| [q.x, q.y])
        })
        .collect();
    let clustering = kmeans(&at_horizon, params.clusters, params.kmeans_iterations);
    Ok(Assessment { candidates: candidates.len(), kept, clustering })
}

/// The most open bearing of `index` from the egocentric origin, rad (left positive): of
/// `recovery.bearings` evenly spaced ones, the one whose ray stays free of collision furthest (in
/// steps of 0.1 m up to `recovery.probe_m`), the smaller turn on a tie within 0.25 m.
pub fn open_bearing(index: &ObstacleIndex, params: &RhcParams) -> f32 {
    let r = &params.recovery;
    let n = r.bearings.max(1);
    let mut bearings: Vec<f32> =
        (0..n).map(|k| wrap_angle(k as f32 * std::f32::consts::TAU / n as f32)).collect();
    bearings.sort_by(|a, b| a.abs().total_cmp(&b.abs()));
    let free = |bearing: f32| {
        let (s, c) = bearing.sin_cos();
        let steps = (r.probe_m / 0.1).ceil() as usize;
        (1..=steps)
            .map(|k| k as f32 * 0.1)
            .find(|d| index.collides(&Point3::new(c * d, s * d, 0.0)))
            .unwrap_or(r.probe_m)
    };
    let mut best = (0.0, f32::NEG_INFINITY);
    for b in bearings {
        let d = free(b);
        if d > best.1 + 0.25 {
            best = (b, d);
        }
    }
    best.0
}

/// The member whose mean pointwise distance to the other members is smallest (ties: lower index).
fn medoid(candidates: &[Trajectory], members: &[usize]) -> usize {
    let distance = |a: &Trajectory, b: &Trajectory| -> f32 {
        let n = a.steps().min(b.steps()).max(1);
        a.positions().zip(b.positions()).map(|(p, q)| (p - q).xy().norm()).sum::<f32>() / n as f32
    };
    let mut best = (members.first().copied().unwrap_or(0), f32::INFINITY);
    for &i in members {
        let total: f32 = members.iter().map(|&j| distance(&candidates[i], &candidates[j])).sum();
        if total < best.1 {
            best = (i, total);
        }
    }
    best.0
}
