//! Every knob of the controller, with the paper's defaults where it gives them.

use egonav_core::ClassSet;
use egonav_vm::{CollisionQuery, Footprint, GroundContact};

use crate::ParamError;

/// Parameters of the receding-horizon controller. Plain data; one `Default`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RhcParams {
    /// Number of clusters of k-means (`3`, the paper's).
    pub clusters: usize,
    /// Future step whose position is clustered: index 39 is t + 2.0 s at 20 Hz (`39`).
    pub cluster_step: usize,
    /// k-means iterations at most (`25`).
    pub kmeans_iterations: usize,
    /// Momentum weight: score = popularity − weight × (distance of the cluster centre to the
    /// previous intention point, metres) (`0.5` per metre: a cluster 1 m off the previous
    /// intention needs half the candidates more to win). Not given by the paper; tuned with sweeps.
    pub momentum_weight: f32,
    /// The collision query against the VM point cloud: the paper's density test (20 nearest,
    /// more than 10 within the radius) in the plane over the points at the heights the body spans, with a
    /// 0.3 m disc round each future position ([`RhcParams::FOOTPRINT_QUERY`]). The paper's own
    /// query (a 16 cm ball at the rig's height, [`CollisionQuery::default`]) passes over furniture
    /// below the rig; `docs/attribution.md` has both measured.
    pub collision: CollisionQuery,
    /// Classes a candidate must not run into (`ClassSet::OBSTACLES`).
    pub collision_classes: ClassSet,
    /// Ground contact in the cloud the collision query runs on ([`GroundContact`]: what stands
    /// beyond the end of the floor, seen through a glass pane, is moved to where the pane meets
    /// the floor; the model's panorama is not touched). On by default since the twelfth round of
    /// `docs/attribution.md`: over `field-trials.toml` and its new seeds (78 episodes) the shipped
    /// model went from 9 takeovers to 6 and constant velocity from 15 to 9. `None`: the paper's
    /// cloud, as in [`RhcParams::paper`].
    pub ground_contact: Option<GroundContact>,
    /// Future steps checked for collisions, from the first (`60`: the first 3 s of the 5 s; the
    /// paper's whole horizon, `100`, in [`RhcParams::paper`]). A plan is followed for at most the
    /// stack's `plan_stale_after_s` (1.5 s) after its observation, looking `lookahead_s` (0.6 s)
    /// ahead, and is replaced every 0.5 s, so 3 s free is what following it needs with a margin;
    /// a whole-horizon check also refuses every future that walks on toward a closed door or a
    /// wall 4–5 m ahead, and the robot stood in the corridor until the operator took over
    /// (`docs/attribution.md`, eighth round). The stack refuses a horizon shorter than the time
    /// a plan is followed.
    pub collision_steps: usize,
    /// Period of the trajectory steps, s (`0.05`, 20 Hz).
    pub step_dt: f64,
    /// Latency estimation and compensation.
    pub latency: LatencyParams,
    /// Time over which a new plan blends in over the previous one, s (`0.5`).
    pub blend_s: f64,
    /// The path follower.
    pub follower: FollowerParams,
    /// What the robot does when no candidate of a batch is free.
    pub recovery: RecoveryParams,
    /// The check of each command against the newest obstacle index, at the control rate.
    pub guard: GuardParams,
}

impl Default for RhcParams {
    fn default() -> Self {
        Self {
            clusters: 3,
            cluster_step: 39,
            kmeans_iterations: 25,
            momentum_weight: 0.5,
            collision: Self::FOOTPRINT_QUERY,
            collision_classes: ClassSet::OBSTACLES,
            ground_contact: Some(GroundContact::DEFAULT),
            collision_steps: 60,
            step_dt: 0.05,
            latency: LatencyParams::default(),
            blend_s: 0.5,
            follower: FollowerParams::default(),
            recovery: RecoveryParams::default(),
            guard: GuardParams::default(),
        }
    }
}

/// How the system latency (observation → plan available) is estimated and compensated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LatencyParams {
    /// Whether the initial segment a plan's latency already consumed is discarded (`true`).
    pub compensate: bool,
    /// Estimate before the first measurement, s (`0.5`, the paper's ≈ 2 Hz loop).
    pub initial_s: f64,
    /// Weight of a new measurement in the exponential average, 0–1 (`0.3`).
    pub smoothing: f64,
    /// Measurements above this are clamped, s (`3.0`).
    pub max_s: f64,
}

impl Default for LatencyParams {
    fn default() -> Self {
        Self { compensate: true, initial_s: 0.5, smoothing: 0.3, max_s: 3.0 }
    }
}

/// When no candidate of a batch is free: stand, as the paper's stack does, or turn in place toward
/// the most open bearing of the obstacle index until the next batch (a robot turning in place
/// sweeps no new ground, so the turn itself cannot meet a static obstacle).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecoveryParams {
    /// Whether to turn (`true`; `false`: stand, as the paper's stack does).
    pub turn: bool,
    /// How far along each bearing free space is probed, m (`6.0`): as far as the futures the
    /// filter checks reach (5 s at up to ≈ 1.2 m/s). With a shorter probe a wall between the
    /// probe's end and the futures' reach (a corridor's end 4 m ahead) refuses every future while
    /// the probe sees ahead and behind as equally open, and the robot stands until the operator
    /// takes over: on `field-trials.toml` 3 m → 6 m took the shipped model from 1.20 to 0.80
    /// interventions/min, `stuck` takeovers 18 → 4 (`docs/attribution.md`).
    pub probe_m: f32,
    /// Bearings probed, evenly round the robot (`24`: every 15°).
    pub bearings: usize,
    /// Whether a robot already within the query's radius of something may leave it (`true`):
    /// the filter then drops a candidate only where it comes within the radius *and* nearer than
    /// the robot is at the batch's origin, so futures that move away from or along what is
    /// already near stay candidates. Without it (`false`, the paper's filter) a robot that has
    /// come within the radius of a wall, at a corridor's end say, finds every future colliding
    /// at its first steps, whichever way it turns, and stands until the operator takes over.
    pub escape: bool,
}

impl Default for RecoveryParams {
    fn default() -> Self {
        Self { turn: true, probe_m: 6.0, bearings: 24, escape: true }
    }
}

/// The guard ([`crate::guard`]): each command, rolled out from where the robot is, against the
/// newest obstacle index; the translation is cut when it would take the body into an obstacle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GuardParams {
    /// Whether commands are guarded (`true`; `false`: the plan followed as it is, as in the
    /// paper's stack).
    pub enabled: bool,
    /// How far ahead a command is rolled out, s (`0.6`: the operator's 0.3 s horizon for
    /// imminent contact, plus the locomotion's lag and a step).
    pub horizon_s: f32,
    /// The factors tried in turn when the command itself would collide (`0.5, 0.25, 0`).
    pub scales: [f32; 3],
    /// The index the guard checks ([`RhcParams::FOOTPRINT_QUERY`], the plan filter's: one index
    /// serves both).
    pub query: CollisionQuery,
}

impl Default for GuardParams {
    fn default() -> Self {
        Self { enabled: true, horizon_s: 0.6, scales: [0.5, 0.25, 0.0], query: RhcParams::FOOTPRINT_QUERY }
    }
}

/// A pursuit-style path follower for a humanoid that can side-step a little.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FollowerParams {
    /// The follower aims at the plan this far ahead in time, s (`0.6`).
    pub lookahead_s: f64,
    /// Gain from the target's heading error to yaw rate, 1/s (`1.5`).
    pub heading_gain: f32,
    /// Forward speed limit, m/s (`1.0`).
    pub max_forward: f32,
    /// Backward speed limit, m/s (`0.3`).
    pub max_backward: f32,
    /// Lateral speed limit, m/s (`0.3`).
    pub max_lateral: f32,
    /// Yaw-rate limit, rad/s (`1.0`).
    pub max_yaw_rate: f32,
}

impl Default for FollowerParams {
    fn default() -> Self {
        Self {
            lookahead_s: 0.6,
            heading_gain: 1.5,
            max_forward: 1.0,
            max_backward: 0.3,
            max_lateral: 0.3,
            max_yaw_rate: 1.0,
        }
    }
}

// The ranges above name the horizon in words ("1 to 100 future steps", "0 to 99"): `reason` is a
// static string. Should the horizon change, this stops the build until they are mended.
const _: () = assert!(egonav_core::TRAJECTORY_STEPS == 100);

fn check(
    ok: bool,
    field: &'static str,
    value: impl ToString,
    reason: &'static str,
) -> Result<(), ParamError> {
    if ok { Ok(()) } else { Err(ParamError { field, value: value.to_string(), reason }) }
}

impl RhcParams {
    /// The shipped collision query: the paper's density test in the plane over the body's heights
    /// ([`Footprint::DEFAULT`]), 0.3 m round each future position (the bench G1's 0.25 m body and
    /// 5 cm).
    pub const FOOTPRINT_QUERY: CollisionQuery =
        CollisionQuery { neighbours: 20, radius: 0.3, max_within: 10, footprint: Some(Footprint::DEFAULT) };

    /// The controller exactly as the paper describes it: the 16 cm ball query at the rig's
    /// height over the whole 5 s of every future (the paper names no horizon for its filter; the
    /// whole prediction is the plain reading), standing still when nothing is free, the plan
    /// followed unguarded (the baseline the bench's additions are measured against;
    /// `stack.rhc.paper = true` in a scenario).
    pub fn paper() -> Self {
        let d = Self::default();
        Self {
            collision: CollisionQuery::default(),
            ground_contact: None,
            collision_steps: egonav_core::TRAJECTORY_STEPS,
            recovery: RecoveryParams { turn: false, escape: false, ..d.recovery },
            guard: GuardParams { enabled: false, ..d.guard },
            ..d
        }
    }

    /// Checks every field's range.
    pub fn validate(&self) -> Result<(), ParamError> {
        check((1..=16).contains(&self.clusters), "rhc.clusters", self.clusters, "1 to 16")?;
        check(
            self.cluster_step < egonav_core::TRAJECTORY_STEPS,
            "rhc.cluster_step",
            self.cluster_step,
            "a future step, 0 to 99",
        )?;
        check(self.kmeans_iterations >= 1, "rhc.kmeans_iterations", self.kmeans_iterations, "at least 1")?;
        check(
            (1..=egonav_core::TRAJECTORY_STEPS).contains(&self.collision_steps),
            "rhc.collision_steps",
            self.collision_steps,
            "1 to 100 future steps",
        )?;
        check(
            self.momentum_weight.is_finite() && self.momentum_weight >= 0.0,
            "rhc.momentum_weight",
            self.momentum_weight,
            "finite, >= 0",
        )?;
        if let Some(g) = self.ground_contact {
            g.validate().map_err(|_| ParamError {
                field: "rhc.ground_contact.margin_m",
                value: g.margin_m.to_string(),
                reason: "finite, >= 0",
            })?;
        }
        check(self.step_dt.is_finite() && self.step_dt > 0.0, "rhc.step_dt", self.step_dt, "positive")?;
        check(self.blend_s.is_finite() && self.blend_s >= 0.0, "rhc.blend_s", self.blend_s, "finite, >= 0")?;
        let l = &self.latency;
        check(l.initial_s.is_finite() && l.initial_s >= 0.0, "rhc.latency.initial_s", l.initial_s, ">= 0")?;
        check((0.0..=1.0).contains(&l.smoothing), "rhc.latency.smoothing", l.smoothing, "0 to 1")?;
        check(l.max_s.is_finite() && l.max_s > 0.0, "rhc.latency.max_s", l.max_s, "positive")?;
        let f = &self.follower;
        check(
            f.lookahead_s.is_finite() && f.lookahead_s > 0.0,
            "rhc.follower.lookahead_s",
            f.lookahead_s,
            "positive",
        )?;
        for (field, v) in [
            ("rhc.follower.heading_gain", f.heading_gain),
            ("rhc.follower.max_forward", f.max_forward),
            ("rhc.follower.max_backward", f.max_backward),
            ("rhc.follower.max_lateral", f.max_lateral),
            ("rhc.follower.max_yaw_rate", f.max_yaw_rate),
        ] {
            check(v.is_finite() && v >= 0.0, field, v, "finite, >= 0")?;
        }
        let r = &self.recovery;
        check(r.probe_m.is_finite() && r.probe_m > 0.0, "rhc.recovery.probe_m", r.probe_m, "positive")?;
        check((4..=360).contains(&r.bearings), "rhc.recovery.bearings", r.bearings, "4 to 360")?;
        let g = &self.guard;
        check(
            g.horizon_s.is_finite() && g.horizon_s > 0.0 && g.horizon_s <= 5.0,
            "rhc.guard.horizon_s",
            g.horizon_s,
            "0 to 5 s",
        )?;
        for s in g.scales {
            check((0.0..1.0).contains(&s), "rhc.guard.scales", s, "0 <= scale < 1")?;
        }
        g.query.validate().map_err(|_| ParamError {
            field: "rhc.guard.query",
            value: format!("{:?}", g.query),
            reason: "neighbours > max_within >= 0, radius > 0",
        })?;
        self.collision.validate().map_err(|_| ParamError {
            field: "rhc.collision",
            value: format!("{:?}", self.collision),
            reason: "neighbours > max_within >= 0, radius > 0",
        })
    }
}
