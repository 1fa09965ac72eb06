//! Why each intervention happened: the stage of the pipeline that failed, decided from the ground
//! truth only the bench knows, at the moment the operator takes over.
//!
//! The bench keeps, for the batch behind the plan the robot follows (the last one the controller
//! executed a candidate of), each candidate's centre line mapped into the world through the
//! robot's true egocentric frame at the observation, the world's obstacles as they stood then,
//! and the visual memory's obstacle points at the heights the robot's body spans (a glass pane's
//! floor rail is no sign of the pane to a body that stands above it). At a takeover:
//!
//! - `other`: the operator's cause is not a contact (stuck, left the area, stairs), or no plan was
//!   ever executed;
//! - `dynamic`: a person, cart or door was hit that the executed plan did not meet where that body
//!   stood when the batch was observed;
//! - `tracking`: the executed plan, up to [`LOOKAHEAD_S`] past the takeover, kept the robot's
//!   footprint off what was hit, but the robot met it;
//! - otherwise the plan itself led into what was hit, and: `perception` when the visual memory
//!   held no more than [`SEEN_MAX_POINTS`] obstacle points on it near where the plan met it
//!   (glass, out of view, stale keyframes); `prediction` when no candidate of the batch was free by
//!   ground truth; `selection` when free candidates existed but the executed one was not.
//!
//! "Free by ground truth" means the robot's footprint disc (the world's `robot_radius`, the one
//! the operator checks) centred on the candidate's centre line overlaps no static solid, door leaf
//! (as it stood) or cart, over the controller's collision horizon. People are left out of it:
//! where they are after the observation is not the prediction's to know.
//!
//! Invariant: observes only; an episode's course is the same with it, and it draws no random
//! number.

use std::collections::BTreeMap;
use std::rc::Rc;

use egonav_core::math::Real;
use egonav_core::{ClassSet, EgocentricFrame};
use egonav_rhc::RhcParams;
use egonav_score::Stage;
use egonav_sim::geometry::Solid;
use egonav_sim::world::{Body, World};
use egonav_stack::{DeliveredBatch, Stack, Tick};
use egonav_vm::{VisualMemory, VmPointCloud};
use serde::{Deserialize, Serialize};

/// How far past the takeover the executed plan is checked against what was hit, s: where the plan
/// was leading the robot next.
pub const LOOKAHEAD_S: f64 = 1.0;
/// What was hit counts as seen by the visual memory when more than this many of its obstacle points
/// lie on it (within [`ON_SURFACE_M`] of its footprint, and [`OWNER_MARGIN_M`] nearer to it than to
/// any other body at their height)
/// within [`NEAR_MEETING_M`] of where the plan met it: the density the paper's collision query
/// needs (more than 10 of 20 neighbours).
pub const SEEN_MAX_POINTS: usize = 10;
/// How close to a body's footprint a visual-memory point must be to lie on it, m.
pub const ON_SURFACE_M: Real = 0.10;
/// A visual-memory point lies on what was hit only when every other body at its height is this
/// much farther from it, m: the panorama's bins smear a post's edge a few centimetres onto the
/// pane beside it.
pub const OWNER_MARGIN_M: Real = 0.05;
/// How far above or below a solid's extent a visual-memory point may still lie on it, m: the
/// panorama's 1° elevation bins place a point at 4 m up to 3.5 cm off.
pub const Z_TOLERANCE_M: Real = 0.05;
/// How near the plan's meeting point the visual memory's points on the hit body are counted, m.
pub const NEAR_MEETING_M: Real = 1.0;
/// Margin bins of [`PlanStats::executed_margin`]: the executed centre line's ground-truth clearance
/// beyond the footprint radius, m; below the first edge the footprint overlaps something.
pub const MARGIN_EDGES_M: [Real; 5] = [0.0, 0.05, 0.15, 0.30, 0.50];

/// What the bench found at one takeover: the stage and the figures it was decided from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Attribution {
    /// The takeover's start, s (the takeover it explains).
    pub t: f64,
    /// The stage put down as the cause.
    pub stage: Stage,
    /// One line on why.
    pub why: String,
    /// Age of the executed plan's observation at the takeover, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plan_age_s: Option<f64>,
    /// The executed centre line's clearance by ground truth (distance to the nearest obstacle
    /// surface over the collision horizon, before the footprint radius), m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clearance_gt_m: Option<f64>,
    /// The same clearance to the nearest obstacle point of the visual memory at the body's heights,
    /// in the plane, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clearance_vm_m: Option<f64>,
    /// Candidates in the executed batch.
    pub candidates: usize,
    /// Of which free by ground truth.
    pub free_gt: usize,
    /// Of which the controller's filter on the visual memory kept.
    pub free_vm: usize,
    /// Obstacle points of the visual memory on what was hit, near where the plan met it (or the
    /// robot, when it did not).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hit_points_in_vm: Option<usize>,
    /// Distance of the robot from where the executed plan had it at the takeover, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub off_plan_m: Option<f64>,
}

/// Per episode: how the delivered batches and the executed plans stood by ground truth.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanStats {
    /// Batches with candidates the controller received.
    pub batches: u64,
    /// Of which no candidate was free by ground truth.
    pub none_free_gt: u64,
    /// Of which the controller's filter kept none.
    pub none_free_vm: u64,
    /// Batches the controller executed a candidate of.
    pub executed: u64,
    /// The executed candidates by their ground-truth margin beyond the footprint, counted in the
    /// bins of [`MARGIN_EDGES_M`]: overlapping, 0–5 cm, 5–15 cm, 15–30 cm, 30–50 cm, 50 cm or more.
    pub executed_margin: [u64; 6],
    /// Of the executed batches, those whose winning cluster lay more than
    /// [`egonav_rhc::CLUSTER_SWITCH_M`] from the previous intention point: switches of the executed
    /// cluster, what the momentum term keeps down (absent in reports before it was counted).
    #[serde(default)]
    pub cluster_switches: u64,
    /// Tracking: at [`TRACKING_AFTER_S`] (0.5 s and 1 s) after each executed plan arrived, the
    /// distance of the rig from where that plan had it then, summed in mm (no check across a
    /// takeover, which moves the robot; nor past the plan's end).
    #[serde(default)]
    pub tracking_mm: [u64; 2],
    /// The number of those checks.
    #[serde(default)]
    pub tracking_checks: [u64; 2],
    /// At the same checks, the rig's distance from the executed plan's *path* (its polyline,
    /// whatever its timing), summed in mm: how far the robot left the way it was sent, which a
    /// plan's timing (latency compensation re-times plans) does not change.
    #[serde(default)]
    pub path_off_mm: [u64; 2],
    /// The latency estimate the executed plans were compensated with, against the latency each
    /// batch really had (its arrival minus its observation), absolute error summed over the
    /// executed batches, ms.
    #[serde(default)]
    pub latency_error_ms: u64,
    /// Smoothness of what was commanded: the absolute jerk of the commanded forward speed
    /// (its second difference over the control ticks), summed in mm/s³ over
    /// `command_jerk_ticks` ticks under the stack's control (none across a takeover).
    #[serde(default)]
    pub command_jerk_mm_s3: u64,
    /// The ticks of `command_jerk_mm_s3`.
    #[serde(default)]
    pub command_jerk_ticks: u64,
    /// Reversals of the commanded yaw rate: its sign flipping between two commands of at least
    /// [`YAW_REVERSAL_RAD_S`] each (smaller ones in between do not count), the oscillation the
    /// momentum term is meant to prevent.
    #[serde(default)]
    pub yaw_reversals: u64,
}

/// When tracking is checked after a plan arrives, s.
pub const TRACKING_AFTER_S: [f64; 2] = [0.5, 1.0];

/// The smallest commanded yaw rate whose sign counts for [`PlanStats::yaw_reversals`], rad/s.
pub const YAW_REVERSAL_RAD_S: f32 = 0.1;

impl PlanStats {
    /// Sums episodes' figures.
    pub fn add(&mut self, other: &Self) {
        self.batches += other.batches;
        self.none_free_gt += other.none_free_gt;
        self.none_free_vm += other.none_free_vm;
        self.executed += other.executed;
        self.cluster_switches += other.cluster_switches;
        for k in 0..2 {
            self.tracking_mm[k] += other.tracking_mm[k];
            self.tracking_checks[k] += other.tracking_checks[k];
            self.path_off_mm[k] += other.path_off_mm[k];
        }
        self.latency_error_ms += other.latency_error_ms;
        self.command_jerk_mm_s3 += other.command_jerk_mm_s3;
        self.command_jerk_ticks += other.command_jerk_ticks;
        self.yaw_reversals += other.yaw_reversals;
        for (a, b) in self.executed_margin.iter_mut().zip(&other.executed_margin) {
            *a += b;
        }
    }

    /// The sum over `episodes`, and their minutes.
    pub fn of_episodes<'a>(episodes: impl IntoIterator<Item = &'a crate::EpisodeResult>) -> (Self, f64) {
        let (mut stats, mut minutes) = (Self::default(), 0.0);
        for e in episodes {
            stats.add(&e.plans);
            minutes += e.score.duration_s / 60.0;
        }
        (stats, minutes)
    }

    /// Cluster switches per minute over `minutes` (`None` without time).
    pub fn cluster_switches_per_min(&self, minutes: f64) -> Option<f64> {
        (minutes > 0.0).then(|| self.cluster_switches as f64 / minutes)
    }

    /// Mean error of the latency estimate over the executed batches, ms (`None` without any).
    pub fn latency_error_mean_ms(&self) -> Option<f64> {
        (self.executed > 0).then(|| self.latency_error_ms as f64 / self.executed as f64)
    }

    /// Mean tracking error at each of [`TRACKING_AFTER_S`], m (`None` without checks).
    pub fn tracking_m(&self) -> [Option<f64>; 2] {
        std::array::from_fn(|k| {
            (self.tracking_checks[k] > 0)
                .then(|| self.tracking_mm[k] as f64 / self.tracking_checks[k] as f64 / 1e3)
        })
    }

    /// Mean absolute jerk of the commanded forward speed, m/s³ (`None` without ticks).
    pub fn command_jerk_m_s3(&self) -> Option<f64> {
        (self.command_jerk_ticks > 0)
            .then(|| self.command_jerk_mm_s3 as f64 / self.command_jerk_ticks as f64 / 1e3)
    }

    /// Reversals of the commanded yaw rate per minute over `minutes` (`None` without time).
    pub fn yaw_reversals_per_min(&self, minutes: f64) -> Option<f64> {
        (minutes > 0.0).then(|| self.yaw_reversals as f64 / minutes)
    }

    /// Mean distance from the executed plan's path at each of [`TRACKING_AFTER_S`], m (`None`
    /// without checks).
    pub fn path_off_m(&self) -> [Option<f64>; 2] {
        std::array::from_fn(|k| {
            (self.tracking_checks[k] > 0)
                .then(|| self.path_off_mm[k] as f64 / self.tracking_checks[k] as f64 / 1e3)
        })
    }

    /// The bin of a margin.
    pub fn margin_bin(margin: Real) -> usize {
        MARGIN_EDGES_M.iter().filter(|e| margin >= **e).count()
    }
}

/// A tracking check to make: when, which of [`TRACKING_AFTER_S`], where the plan had the rig
/// then, and the plan's path (shared by the plan's checks).
type TrackingCheck = (f64, usize, [Real; 2], Rc<Vec<[Real; 2]>>);

/// The distance from `p` to the polyline `path` (to its point when it has one; infinite when
/// empty).
fn distance_to_path(p: [Real; 2], path: &[[Real; 2]]) -> Real {
    if let [only] = path {
        return (p[0] - only[0]).hypot(p[1] - only[1]);
    }
    path.windows(2)
        .map(|w| {
            let (a, b) = (w[0], w[1]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let len2 = dx * dx + dy * dy;
            let s = if len2 > 0.0 {
                (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (p[0] - (a[0] + s * dx)).hypot(p[1] - (a[1] + s * dy))
        })
        .fold(Real::INFINITY, Real::min)
}

/// The command history the smoothness figures need.
#[derive(Clone, Debug, Default)]
struct Commands {
    /// The last two (time, forward speed), newest last.
    speeds: Vec<(f64, f64)>,
    /// The sign of the last yaw rate of at least [`YAW_REVERSAL_RAD_S`].
    yaw_sign: Option<bool>,
}

impl Commands {
    fn on_tick(&mut self, now: f64, tick: &Tick, stats: &mut PlanStats) {
        if matches!(tick.stop, Some(egonav_stack::StopCause::OperatorOverride)) {
            // The operator has the robot: what the stack commands is not sent, and the history
            // starts again at the hand-back.
            *self = Self::default();
            return;
        }
        let v = f64::from(tick.command.vx);
        if let [(t0, v0), (t1, v1)] = self.speeds[..]
            && now > t1
            && t1 > t0
        {
            let a1 = (v1 - v0) / (t1 - t0);
            let a2 = (v - v1) / (now - t1);
            let jerk = (a2 - a1) / (0.5 * (now - t0));
            stats.command_jerk_mm_s3 += (jerk.abs() * 1e3).round() as u64;
            stats.command_jerk_ticks += 1;
        }
        self.speeds.push((now, v));
        if self.speeds.len() > 2 {
            self.speeds.remove(0);
        }
        let w = tick.command.wz;
        if w.abs() >= YAW_REVERSAL_RAD_S {
            let sign = w > 0.0;
            if self.yaw_sign.is_some_and(|s| s != sign) {
                stats.yaw_reversals += 1;
            }
            self.yaw_sign = Some(sign);
        }
    }
}

/// What stands in the world at one instant, in the plane, each body with its footprint.
#[derive(Clone, Debug, Default)]
pub struct Obstacles {
    /// The bodies and their footprints.
    pub solids: Vec<(Body, Solid)>,
}

impl Obstacles {
    /// The static solids the robot collides with.
    pub fn fixed(world: &World) -> Self {
        Self { solids: world.robot_blocking_solids().map(|(i, s)| (Body::Static(i), *s)).collect() }
    }

    /// What moves, as it stands now: door leaves, active people, carts.
    pub fn moving(world: &World) -> Self {
        Self { solids: world.dynamic_bodies() }
    }

    /// The footprint of `body`, if it is here.
    pub fn get(&self, body: Body) -> Option<&Solid> {
        self.solids.iter().find(|(b, _)| *b == body).map(|(_, s)| s)
    }

    /// The smallest distance from a point of `path` to a footprint (negative inside one);
    /// infinite when there is nothing.
    pub fn clearance(&self, path: &[[Real; 2]]) -> Real {
        let Some(bounds) = Bounds::of(path) else { return Real::INFINITY };
        // Nearest first by a lower bound, so far solids are never measured.
        let mut near: Vec<(Real, &Solid)> =
            self.solids.iter().map(|(_, s)| (s.distance_2d(bounds.centre) - bounds.radius, s)).collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut best = Real::INFINITY;
        for (bound, solid) in near {
            if bound >= best {
                break;
            }
            for p in path {
                best = best.min(solid.distance_2d(*p));
            }
        }
        best
    }
}

/// A circle around a set of points.
struct Bounds {
    centre: [Real; 2],
    radius: Real,
}

impl Bounds {
    fn of(points: &[[Real; 2]]) -> Option<Self> {
        let first = points.first()?;
        let (mut lo, mut hi) = (*first, *first);
        for p in points {
            lo = [lo[0].min(p[0]), lo[1].min(p[1])];
            hi = [hi[0].max(p[0]), hi[1].max(p[1])];
        }
        let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
        Some(Self { centre, radius: (hi[0] - lo[0]).hypot(hi[1] - lo[1]) / 2.0 })
    }
}

/// A delivered batch as the ground truth saw it.
#[derive(Clone, Debug, Default)]
pub struct PlannedBatch {
    /// Observation time, s.
    pub observed_at: f64,
    /// Period of the candidates' steps, s.
    pub step_dt: f64,
    /// Each candidate's centre line in the world over the collision horizon.
    pub paths: Vec<Vec<[Real; 2]>>,
    /// Each candidate's ground-truth clearance (fixed solids, and doors and carts as they stood).
    pub clearance_gt: Vec<Real>,
    /// The executed candidate.
    pub chosen: Option<usize>,
    /// Candidates the controller's filter kept.
    pub free_vm: usize,
    /// What moved, as it stood at the observation.
    pub moving: Obstacles,
    /// The visual memory's obstacle points at the heights of the robot's body, world x, y, z.
    pub vm_points: Vec<[Real; 3]>,
}

impl PlannedBatch {
    /// Candidates free by ground truth for a footprint of `radius`.
    pub fn free_gt(&self, radius: Real) -> usize {
        self.clearance_gt.iter().filter(|c| **c > radius).count()
    }

    /// The executed candidate's centre line.
    pub fn executed(&self) -> Option<&[[Real; 2]]> {
        self.chosen.and_then(|c| self.paths.get(c)).map(Vec::as_slice)
    }
}

/// What the operator saw at a takeover.
#[derive(Clone, Debug)]
pub struct Takeover<'a> {
    /// Time, s.
    pub t: f64,
    /// The operator's cause (`contact`, `imminent_contact`, `stuck`, …).
    pub cause: &'a str,
    /// What was (nearly) hit, with its footprint now.
    pub hit: Option<(Body, Solid)>,
    /// The robot's ground-truth position.
    pub robot: [Real; 2],
    /// The robot's footprint radius, m.
    pub radius: Real,
}

/// Decides the stage of a takeover from the executed batch (`None`: no plan was executed yet)
/// and the scene's static solids (all of them, rails and floors too: a point of the visual memory
/// belongs to the nearest solid at its height).
pub fn attribute(takeover: &Takeover<'_>, executed: Option<&PlannedBatch>, fixed: &Obstacles) -> Attribution {
    let mut out = Attribution {
        t: takeover.t,
        stage: Stage::Other,
        why: String::new(),
        plan_age_s: None,
        clearance_gt_m: None,
        clearance_vm_m: None,
        candidates: 0,
        free_gt: 0,
        free_vm: 0,
        hit_points_in_vm: None,
        off_plan_m: None,
    };
    let contact = matches!(takeover.cause, "contact" | "imminent_contact");
    let Some((hit, hit_now)) = takeover.hit.as_ref().filter(|_| contact) else {
        out.why = format!("the operator took over for `{}`, not a contact", takeover.cause);
        return out;
    };
    let moving = !matches!(hit, Body::Static(_));
    let Some((batch, path)) = executed.and_then(|b| b.executed().map(|p| (b, p))) else {
        out.stage = if moving { Stage::Dynamic } else { Stage::Other };
        out.why = "no plan had been executed yet".into();
        return out;
    };
    let r = takeover.radius;
    out.plan_age_s = Some(takeover.t - batch.observed_at);
    out.candidates = batch.paths.len();
    out.free_gt = batch.free_gt(r);
    out.free_vm = batch.free_vm;
    out.clearance_gt_m = batch.chosen.and_then(|c| batch.clearance_gt.get(c)).map(|c| f64::from(*c));
    out.clearance_vm_m = nearest_point(path, &batch.vm_points).map(f64::from);
    let k_now = ((takeover.t - batch.observed_at) / batch.step_dt).round().max(0.0) as usize;
    if let Some(p) = path.get(k_now.min(path.len().saturating_sub(1))) {
        out.off_plan_m = Some(f64::from((p[0] - takeover.robot[0]).hypot(p[1] - takeover.robot[1])));
    }
    // What was hit as it stood when the batch was observed (fixed solids do not move).
    let hit_then = if moving { batch.moving.get(*hit) } else { fixed.get(*hit).or(Some(hit_now)) };
    let window = (k_now + (LOOKAHEAD_S / batch.step_dt).round() as usize + 1).min(path.len());
    let meeting = hit_then.and_then(|s| path[..window].iter().find(|p| s.distance_2d(**p) < r).copied());
    let near = meeting.unwrap_or(takeover.robot);
    // The body as the visual memory could have seen it: where it stood at the observation.
    let seen_body = hit_then.unwrap_or(hit_now);
    // Points on what was hit: on its footprint at a height it spans, and clearly nearer to it than
    // to anything else at that height (a pane's frame and the walls it meets are not the pane).
    let spans = |s: &Solid, z: Real| {
        let (lo, hi) = s.z_range();
        (lo - Z_TOLERANCE_M..=hi + Z_TOLERANCE_M).contains(&z)
    };
    let others: Vec<&Solid> =
        fixed.solids.iter().chain(&batch.moving.solids).filter(|(b, _)| b != hit).map(|(_, s)| s).collect();
    let seen = batch
        .vm_points
        .iter()
        .filter(|q| (q[0] - near[0]).hypot(q[1] - near[1]) < NEAR_MEETING_M && spans(seen_body, q[2]))
        .filter(|q| {
            let d = seen_body.distance_2d([q[0], q[1]]);
            d < ON_SURFACE_M
                && others.iter().all(|o| !spans(o, q[2]) || o.distance_2d([q[0], q[1]]) > d + OWNER_MARGIN_M)
        })
        .count();
    out.hit_points_in_vm = Some(seen);
    let (stage, why) = match meeting {
        None if moving => {
            (Stage::Dynamic, "a moving body entered a path that was free of it when planned".into())
        }
        None => (
            Stage::Tracking,
            format!(
                "the executed plan kept clear of it; the robot was {:.2} m off the plan",
                out.off_plan_m.unwrap_or(0.0)
            ),
        ),
        Some(_) if seen <= SEEN_MAX_POINTS => (
            Stage::Perception,
            format!("the plan led into it and the visual memory held {seen} points on it there"),
        ),
        Some(_) if out.free_gt == 0 => {
            (Stage::Prediction, format!("none of the {} candidates was free by ground truth", out.candidates))
        }
        Some(_) => (
            Stage::Selection,
            format!(
                "{} of {} candidates were free by ground truth; the executed one was not (the filter kept {})",
                out.free_gt, out.candidates, out.free_vm
            ),
        ),
    };
    out.stage = stage;
    out.why = why;
    out
}

/// The smallest distance in the plane from a point of `path` to one of `points`.
fn nearest_point(path: &[[Real; 2]], points: &[[Real; 3]]) -> Option<Real> {
    let mut best: Option<Real> = None;
    for p in path {
        for q in points {
            let d = (p[0] - q[0]).hypot(p[1] - q[1]);
            best = Some(best.map_or(d, |b| b.min(d)));
        }
    }
    best
}

/// Watches an episode's stack and world and attributes each takeover (the bench's own observer,
/// apart from [`crate::EpisodeObserver`]s).
#[derive(Debug)]
pub struct Analyst {
    radius: Real,
    /// Heights the robot's body spans, world z, m.
    body: [Real; 2],
    step_dt: f64,
    horizon: usize,
    classes: ClassSet,
    /// The static solids the robot collides with (ground-truth clearance).
    blocking: Obstacles,
    /// Every static solid of the scene (which body a visual-memory point lies on).
    statics: Obstacles,
    /// At each prediction's start: the true egocentric frame and what moved, by observation time.
    observed: BTreeMap<u64, (egonav_core::math::Isometry3, Obstacles)>,
    executed: Option<PlannedBatch>,
    /// Tracking checks to make.
    tracking: Vec<TrackingCheck>,
    /// The commands so far under the stack's control: the last two (time, forward speed), and
    /// the sign of the last yaw rate of at least [`YAW_REVERSAL_RAD_S`].
    commands: Commands,
    stats: PlanStats,
    attributions: Vec<Attribution>,
}

impl Analyst {
    /// An analyst for `world` and the controller's `rhc` parameters.
    pub fn new(world: &World, rhc: &RhcParams) -> Self {
        let c = world.config();
        Self {
            radius: c.robot_radius,
            body: [c.robot_clearance, c.robot_clearance + 2.0 * (c.robot_half_height + c.robot_radius)],
            step_dt: rhc.step_dt,
            horizon: rhc.collision_steps,
            classes: rhc.collision_classes,
            blocking: Obstacles::fixed(world),
            statics: Obstacles {
                solids: world.scene().solids.iter().enumerate().map(|(i, s)| (Body::Static(i), *s)).collect(),
            },
            observed: BTreeMap::new(),
            executed: None,
            tracking: Vec::new(),
            commands: Commands::default(),
            stats: PlanStats::default(),
            attributions: Vec::new(),
        }
    }

    /// After every control tick, with the world at the tick's time.
    pub fn on_tick(&mut self, now: f64, tick: &Tick, stack: &Stack, world: &World) {
        if tick.started_prediction {
            let frame = EgocentricFrame::of_rig(&world.rig_pose()).world_from_ego;
            self.observed.insert(now.to_bits(), (frame, Obstacles::moving(world)));
        }
        if let Some(batch) = &tick.batch {
            let selection = tick.selection.as_ref();
            if let Some((frame, moving)) = self.observed.remove(&batch.observed_at.to_bits()) {
                let planned = self.planned(batch, frame, moving, stack.visual_memory(), selection);
                self.count(&planned);
                self.stats.cluster_switches += u64::from(selection.is_some_and(|s| s.is_cluster_switch()));
                if planned.chosen.is_some() {
                    self.executed = Some(planned);
                }
            }
            // Observations older than the delivered one will never be delivered.
            self.observed.retain(|t, _| f64::from_bits(*t) > batch.observed_at);
            if let Some(s) = selection {
                let error_s = (s.latency_s - (now - batch.observed_at)).abs();
                self.stats.latency_error_ms += (error_s * 1e3).round() as u64;
            }
        }
        self.check_tracking(now, tick, stack, world);
        self.commands.on_tick(now, tick, &mut self.stats);
    }

    fn check_tracking(&mut self, now: f64, tick: &Tick, stack: &Stack, world: &World) {
        let rig = world.rig_pose().translation;
        let stats = &mut self.stats;
        self.tracking.retain(|(t, k, at, path)| {
            if *t > now + 1e-9 {
                return true;
            }
            let error = (rig.x - at[0]).hypot(rig.y - at[1]);
            stats.tracking_mm[*k] += (f64::from(error) * 1e3).round() as u64;
            stats.path_off_mm[*k] += (f64::from(distance_to_path([rig.x, rig.y], path)) * 1e3).round() as u64;
            stats.tracking_checks[*k] += 1;
            false
        });
        if tick.selection.is_some()
            && let Some(plan) = stack.controller().plan()
        {
            let path = Rc::new(plan.points.iter().map(|p| [p.x, p.y]).collect::<Vec<_>>());
            for (k, after) in TRACKING_AFTER_S.iter().enumerate() {
                if let Some(p) = plan.at(now + after) {
                    self.tracking.push((now + after, k, [p.x, p.y], Rc::clone(&path)));
                }
            }
        }
    }

    fn planned(
        &self,
        batch: &DeliveredBatch,
        world_from_ego: egonav_core::math::Isometry3,
        moving: Obstacles,
        vm: &VisualMemory,
        selection: Option<&egonav_rhc::Selection>,
    ) -> PlannedBatch {
        let paths: Vec<Vec<[Real; 2]>> = batch
            .candidates
            .iter()
            .map(|c| {
                c.positions()
                    .take(self.horizon)
                    .map(|p| {
                        let w = world_from_ego.transform_point(&p);
                        [w.x, w.y]
                    })
                    .collect()
            })
            .collect();
        // Doors and carts as they stood; people are not the prediction's to know.
        let objects = Obstacles {
            solids: moving
                .solids
                .iter()
                .filter(|(b, _)| !matches!(b, Body::Pedestrian(_)))
                .copied()
                .collect(),
        };
        let clearance_gt =
            paths.iter().map(|p| self.blocking.clearance(p).min(objects.clearance(p))).collect();
        let cloud = VmPointCloud::from_vm(vm);
        let vm_points = cloud
            .points
            .iter()
            .zip(&cloud.classes)
            .filter(|(_, c)| self.classes.contains_index(**c))
            .map(|(p, _)| world_from_ego.transform_point(&egonav_core::math::Point3::new(p[0], p[1], p[2])))
            .filter(|w| (self.body[0]..=self.body[1]).contains(&w.z))
            .map(|w| [w.x, w.y, w.z])
            .collect();
        PlannedBatch {
            observed_at: batch.observed_at,
            step_dt: self.step_dt,
            paths,
            clearance_gt,
            chosen: selection.map(|s| s.chosen_candidate),
            free_vm: selection.map_or(0, |s| s.kept.len()),
            moving,
            vm_points,
        }
    }

    fn count(&mut self, planned: &PlannedBatch) {
        let s = &mut self.stats;
        s.batches += 1;
        s.none_free_gt += u64::from(planned.free_gt(self.radius) == 0);
        s.none_free_vm += u64::from(planned.free_vm == 0);
        if let Some(c) = planned.chosen.and_then(|c| planned.clearance_gt.get(c)) {
            s.executed += 1;
            if let Some(bin) = s.executed_margin.get_mut(PlanStats::margin_bin(c - self.radius)) {
                *bin += 1;
            }
        }
    }

    /// Attributes a takeover beginning now, with what the operator found.
    pub fn on_takeover(&mut self, world: &World, t: f64, cause: &str, hit: Option<Body>) -> Stage {
        self.tracking.clear();
        let hit = hit.and_then(|body| {
            let solid = match body {
                Body::Static(i) => world.scene().solids.get(i).copied(),
                _ => Obstacles::moving(world).get(body).copied(),
            };
            solid.map(|s| (body, s))
        });
        let [x, y, _] = world.robot_planar();
        let takeover = Takeover { t, cause, hit, robot: [x, y], radius: self.radius };
        let attribution = attribute(&takeover, self.executed.as_ref(), &self.statics);
        tracing::info!(t, stage = %attribution.stage, why = %attribution.why, "intervention attributed");
        let stage = attribution.stage;
        self.attributions.push(attribution);
        stage
    }

    /// The episode's attributions, one per takeover in order, and its plan figures.
    pub fn finish(self) -> (Vec<Attribution>, PlanStats) {
        (self.attributions, self.stats)
    }
}

#[cfg(test)]
mod tests {
    use egonav_core::SemanticClass;
    use egonav_sim::geometry::Material;

    use super::*;

    const R: Real = 0.25;

    /// A 1 m square box centred at `(x, y)`.
    fn block(x: Real, y: Real) -> Solid {
        Solid::box_on(x, y, 0.0, [1.0, 1.0, 1.0], 0.0, SemanticClass::Obstacle, Material::plain([90, 90, 90]))
    }

    /// A straight centre line along +x from the origin at 1 m/s, 20 Hz, 5 s.
    fn straight(y: Real) -> Vec<[Real; 2]> {
        (0..100).map(|i| [0.05 * i as Real, y]).collect()
    }

    /// Points on the box's face towards −x (x = 2.5), every 2 cm over its width.
    fn face_points(y: Real) -> Vec<[Real; 3]> {
        (0..50).map(|i| [2.5, y - 0.5 + 0.02 * i as Real, 0.5]).collect()
    }

    /// A batch whose candidates are the given centre lines, against `fixed`, with `chosen`
    /// executed and the VM's points given.
    fn batch(
        paths: Vec<Vec<[Real; 2]>>,
        chosen: usize,
        fixed: &Obstacles,
        moving: Obstacles,
        vm: Vec<[Real; 3]>,
    ) -> PlannedBatch {
        let clearance_gt = paths.iter().map(|p| fixed.clearance(p)).collect();
        PlannedBatch {
            observed_at: 0.0,
            step_dt: 0.05,
            free_vm: paths.len(),
            paths,
            clearance_gt,
            chosen: Some(chosen),
            moving,
            vm_points: vm,
        }
    }

    fn fixed_block() -> Obstacles {
        Obstacles { solids: vec![(Body::Static(0), block(3.0, 0.0))] }
    }

    fn takeover(cause: &str, hit: Option<(Body, Solid)>, robot: [Real; 2], t: f64) -> Takeover<'_> {
        Takeover { t, cause, hit, robot, radius: R }
    }

    #[test]
    fn clearance_is_the_distance_to_the_nearest_footprint() {
        let fixed = fixed_block();
        // The box spans x 2.5–3.5, y −0.5–0.5: a line at y = 1.2 passes 0.7 m from it.
        assert!((fixed.clearance(&straight(1.2)) - 0.7).abs() < 1e-5);
        assert!(fixed.clearance(&straight(0.0)) < 0.0);
        assert_eq!(Obstacles::default().clearance(&straight(0.0)), Real::INFINITY);
        assert_eq!(PlanStats::margin_bin(-0.01), 0);
        assert_eq!(PlanStats::margin_bin(0.02), 1);
        assert_eq!(PlanStats::margin_bin(0.6), 5);
    }

    /// The plan runs into a box the VM saw, and another candidate passed it: selection.
    #[test]
    fn a_free_alternative_left_unchosen_is_selection() {
        let fixed = fixed_block();
        let b = batch(vec![straight(0.0), straight(1.5)], 0, &fixed, Obstacles::default(), face_points(0.0));
        let hit = Some((Body::Static(0), block(3.0, 0.0)));
        let a = attribute(&takeover("imminent_contact", hit, [2.0, 0.0], 2.0), Some(&b), &fixed);
        assert_eq!(a.stage, Stage::Selection, "{a:?}");
        assert_eq!((a.candidates, a.free_gt), (2, 1));
        assert!(a.hit_points_in_vm.unwrap() > SEEN_MAX_POINTS);
        assert!(a.off_plan_m.unwrap() < 1e-5);
    }

    /// Every candidate runs into the box: prediction.
    #[test]
    fn no_free_candidate_is_prediction() {
        let fixed = fixed_block();
        let b = batch(vec![straight(0.0), straight(0.3)], 1, &fixed, Obstacles::default(), face_points(0.0));
        let hit = Some((Body::Static(0), block(3.0, 0.0)));
        let a = attribute(&takeover("contact", hit, [2.3, 0.3], 2.3), Some(&b), &fixed);
        assert_eq!(a.stage, Stage::Prediction, "{a:?}");
        assert_eq!(a.free_gt, 0);
    }

    /// The plan runs into a box the VM has no points on (glass, out of view): perception, even with
    /// a free alternative.
    #[test]
    fn an_unseen_obstacle_is_perception() {
        let fixed = fixed_block();
        let b = batch(
            vec![straight(0.0), straight(1.5)],
            0,
            &fixed,
            Obstacles::default(),
            vec![[2.5, 3.0, 0.5]; 50],
        );
        let hit = Some((Body::Static(0), block(3.0, 0.0)));
        let a = attribute(&takeover("contact", hit, [2.3, 0.0], 2.3), Some(&b), &fixed);
        assert_eq!(a.stage, Stage::Perception, "{a:?}");
        assert_eq!(a.hit_points_in_vm, Some(0));
    }

    /// A glass pane on a floor rail: the visual memory sees the rail (its points a little above the
    /// rail's top, as elevation bins place them), not the pane. The rail's points are not the pane's.
    #[test]
    fn a_pane_above_a_seen_rail_is_unseen() {
        let pane = Solid::box_on(3.0, 0.0, 0.1, [0.012, 2.4, 2.0], 0.0, SemanticClass::Wall, Material::GLASS);
        let rail = Solid::box_on(
            3.0,
            0.0,
            0.0,
            [0.06, 2.4, 0.1],
            0.0,
            SemanticClass::Wall,
            Material::plain([9, 9, 9]),
        );
        let fixed = Obstacles { solids: vec![(Body::Static(0), pane), (Body::Static(1), rail)] };
        let on_rail: Vec<[Real; 3]> = (0..60).map(|i| [2.97, -0.6 + 0.02 * i as Real, 0.13]).collect();
        let b = batch(vec![straight(0.0), straight(1.5)], 0, &fixed, Obstacles::default(), on_rail.clone());
        let a =
            attribute(&takeover("contact", Some((Body::Static(0), pane)), [2.7, 0.0], 2.7), Some(&b), &fixed);
        assert_eq!((a.stage, a.hit_points_in_vm), (Stage::Perception, Some(0)), "{a:?}");
        // Points at chest height on the pane's face are the pane's.
        let on_pane: Vec<[Real; 3]> = on_rail.iter().map(|p| [2.99, p[1], 1.0]).collect();
        let b = batch(vec![straight(0.0), straight(1.5)], 0, &fixed, Obstacles::default(), on_pane);
        let a =
            attribute(&takeover("contact", Some((Body::Static(0), pane)), [2.7, 0.0], 2.7), Some(&b), &fixed);
        assert_eq!(a.stage, Stage::Selection, "{a:?}");
    }

    /// The plan passes the box 0.5 m clear but the robot drifted into it: tracking.
    #[test]
    fn leaving_a_free_plan_is_tracking() {
        let fixed = fixed_block();
        let b = batch(vec![straight(1.25)], 0, &fixed, Obstacles::default(), face_points(0.0));
        let hit = Some((Body::Static(0), block(3.0, 0.0)));
        let a = attribute(&takeover("contact", hit, [2.8, 0.7], 2.8), Some(&b), &fixed);
        assert_eq!(a.stage, Stage::Tracking, "{a:?}");
        assert!((a.off_plan_m.unwrap() - 0.55).abs() < 1e-4, "{a:?}");
    }

    /// A person who stood 3 m aside at the observation walked into the plan: dynamic. The same
    /// person standing in the plan's way when it was observed is not.
    #[test]
    fn a_person_entering_a_free_path_is_dynamic() {
        let fixed = Obstacles::default();
        let person = |x: Real, y: Real| {
            Solid::cylinder_on(x, y, 0.0, 0.25, 1.7, SemanticClass::Movable, Material::plain([200, 0, 0]))
        };
        let then = Obstacles { solids: vec![(Body::Pedestrian(0), person(2.0, 3.0))] };
        let b = batch(vec![straight(0.0)], 0, &fixed, then, Vec::new());
        let hit = Some((Body::Pedestrian(0), person(2.0, 0.3)));
        let a = attribute(&takeover("contact", hit, [1.9, 0.0], 1.9), Some(&b), &fixed);
        assert_eq!(a.stage, Stage::Dynamic, "{a:?}");
        let in_the_way = Obstacles { solids: vec![(Body::Pedestrian(0), person(2.0, 0.3))] };
        let b = batch(vec![straight(0.0)], 0, &fixed, in_the_way, Vec::new());
        let a = attribute(&takeover("contact", hit, [1.9, 0.0], 1.9), Some(&b), &fixed);
        assert_eq!(a.stage, Stage::Perception, "{a:?}");
    }

    /// Stuck, out of the area, and contact before any plan: other.
    #[test]
    fn what_is_not_a_contact_is_other() {
        let fixed = fixed_block();
        let b = batch(vec![straight(0.0)], 0, &fixed, Obstacles::default(), Vec::new());
        for cause in ["stuck", "left_area", "stairs"] {
            let a = attribute(&takeover(cause, None, [0.0, 0.0], 10.0), Some(&b), &fixed);
            assert_eq!(a.stage, Stage::Other, "{cause}");
        }
        let hit = Some((Body::Static(0), block(3.0, 0.0)));
        let a = attribute(&takeover("contact", hit, [2.3, 0.0], 0.5), None, &fixed);
        assert_eq!(a.stage, Stage::Other);
    }

    /// Episodes' tuning figures add up, and the means are the sums over the checks; a report
    /// from before they were counted reads as none.
    #[test]
    fn plan_stats_sum_episodes_and_old_reports_read_as_none() {
        let a = PlanStats {
            executed: 4,
            cluster_switches: 1,
            tracking_mm: [400, 900],
            tracking_checks: [4, 3],
            ..Default::default()
        };
        let b = PlanStats {
            executed: 2,
            cluster_switches: 2,
            tracking_mm: [200, 0],
            tracking_checks: [2, 0],
            latency_error_ms: 30,
            ..Default::default()
        };
        let mut sum = a.clone();
        sum.add(&b);
        assert_eq!((sum.executed, sum.cluster_switches, sum.latency_error_ms), (6, 3, 30));
        assert_eq!(sum.tracking_m(), [Some(0.1), Some(0.3)]);
        assert_eq!(PlanStats::default().tracking_m(), [None, None]);
        let old =
            r#"{"batches":3,"none_free_gt":1,"none_free_vm":0,"executed":2,"executed_margin":[0,0,1,1,0,0]}"#;
        let old: PlanStats = serde_json::from_str(old).unwrap();
        assert_eq!((old.executed, old.cluster_switches, old.tracking_checks), (2, 0, [0, 0]));
    }

    fn tick(vx: f32, wz: f32, stop: Option<egonav_stack::StopCause>) -> Tick {
        Tick {
            command: egonav_core::VelocityCommand { vx, vy: 0.0, wz },
            stop,
            selection: None,
            started_prediction: false,
            delivered_batch: None,
            batch: None,
            guard_scale: None,
        }
    }

    /// The commands' smoothness by hand: a steady ramp has no jerk, a kink in it is one step of
    /// jerk; yaw-rate sign flips count once each, small rates in between neither count nor
    /// break a reversal, and a takeover starts the history again.
    #[test]
    fn jerk_and_yaw_reversals_of_the_commands_by_hand() {
        let mut c = Commands::default();
        let mut stats = PlanStats::default();
        // 0.05 s ticks: forward speed ramps by 0.05 m/s per tick (1 m/s²), then holds.
        let speeds = [0.0, 0.05, 0.1, 0.15, 0.15, 0.15];
        let yaw = [0.2, 0.05, -0.3, -0.3, 0.02, 0.4];
        for (k, (v, w)) in speeds.iter().zip(yaw).enumerate() {
            c.on_tick(k as f64 * 0.05, &tick(*v, w, None), &mut stats);
        }
        // Jerk at ticks 2 and 3 is 0, at 4 (1 m/s² → 0 over 0.05 s) 20 m/s³, at 5 it is 0.
        assert_eq!(stats.command_jerk_ticks, 4);
        assert!((stats.command_jerk_m_s3().unwrap() - 20.0 / 4.0).abs() < 1e-3, "{stats:?}");
        assert_eq!(stats.yaw_reversals, 2, "0.2 → -0.3 and -0.3 → 0.4");
        assert_eq!(stats.yaw_reversals_per_min(0.5), Some(4.0));
        // A takeover: nothing counts across it.
        c.on_tick(0.3, &tick(0.0, 0.0, Some(egonav_stack::StopCause::OperatorOverride)), &mut stats);
        c.on_tick(0.35, &tick(0.5, -0.5, None), &mut stats);
        c.on_tick(0.4, &tick(0.5, -0.5, None), &mut stats);
        assert_eq!((stats.command_jerk_ticks, stats.yaw_reversals), (4, 2));
    }

    /// The distance to a path by hand: perpendicular inside a segment, to the nearer end
    /// outside it, to the point of a one-point path.
    #[test]
    fn distance_to_a_path_by_hand() {
        let path = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]];
        assert!((distance_to_path([1.0, 0.5], &path) - 0.5).abs() < 1e-6);
        assert!((distance_to_path([3.0, 1.0], &path) - 1.0).abs() < 1e-6);
        assert!((distance_to_path([-3.0, -4.0], &path) - 5.0).abs() < 1e-6);
        assert!((distance_to_path([1.0, 1.0], &[[1.0, 4.0]]) - 3.0).abs() < 1e-6);
        assert!(distance_to_path([0.0, 0.0], &[]).is_infinite());
    }
}
