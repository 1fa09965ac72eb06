//! Fault injection: a scenario's `[faults]` table, the events it schedules, the injectors at the
//! bench's robot adapter, predictor and plan timing, and the measurement of how the stack took
//! each event (time to a safe stop, time to recover, whether the operator had to step in).
//!
//! ```toml
//! [faults.frame_drops]       # each frame lost with probability `rate` in from_s..until_s
//! rate = 0.2
//! [faults.drop_burst]        # consecutive frames lost for `duration_s`
//! at_s = [6.0, 14.0]         # onsets; or every_s = 8.0 (seeded Poisson in from_s..until_s)
//! duration_s = 0.8           # duration_max_s = 1.5: each length drawn from [0.8, 1.5]
//! [faults.frame_delay]       # frames arrive delay_s ± jitter_s (uniform) late
//! [faults.sensor_stall]      # camera = true, odometry = false: nothing from them for duration_s
//! [faults.odometry_jump]     # translation_m (seeded direction), yaw_deg (seeded sign): a relocalisation
//! [faults.odometry_drift]    # speed_m_s, yaw_rate_deg_s (seeded directions) for duration_s
//! [faults.depth_holes]       # fraction of every frame's pixels without depth, in seeded rectangles
//! [faults.latency_spike]     # seconds more for the first prediction started at or after each onset
//! [faults.non_finite_prediction]  # value = "nan" | "inf" | "-inf" in a fraction of the candidates
//! [faults.predictor_error]   # every prediction started within duration_s fails
//! [faults.step_out]          # a person ahead_m in front, side_m to the side (left, right, random), walking across
//! [faults.door_close]        # door (index), at_s or within_m of the robot; closed for duration_s
//! ```
//!
//! Every onset, length, direction and per-frame draw comes from a ChaCha stream seeded with
//! `EpisodeId::stream_seed("faults/<kind>…")`, so a scenario, seed and repeat give the same events
//! and the same report bit for bit; a scenario without `[faults]` runs exactly as before (no
//! stream is drawn from, no frame is touched).
//!
//! What the measurement calls *bad data* (see [`measure`]), with the stack's thresholds
//! (`stack.stale_after_s`, `stack.plan_stale_after_s`, `stack.min_depth_fraction`):
//! - frames stale: the newest usable frame delivered is older than `stale_after_s` — bad from
//!   the instant it crossed that age (drops, bursts, delay, camera stalls, depth holes);
//! - poses stale: likewise for odometry (odometry stalls);
//! - pose invalid: a jumped pose was delivered — bad from its delivery (odometry jumps);
//! - plan stale: the newest batch delivered to the controller was observed more than
//!   `plan_stale_after_s` ago — bad from that instant (latency spikes);
//! - plan invalid: the newest batch delivered was corrupted (non-finite values) or an error — bad
//!   from its arrival until a good batch arrives.
//!
//! The stack must command a safe stop within [`SAFE_STOP_DEADLINE_S`] of its data going bad.
//! Odometry drift (undetectable from the stack's inputs by design), partial depth holes and short
//! drops that never make data stale, a person stepping out and a door closing are *hazards*, not
//! bad data: their stops and interventions are measured, but no deadline applies.

pub mod inject;
pub mod measure;

use std::path::Path;

use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::episode::EpisodeId;
use crate::{BenchError, Result};

pub use self::measure::{FaultEvent, FaultRow, fault_table};

/// A safe stop must follow bad data within this time, s (simulated).
pub const SAFE_STOP_DEADLINE_S: f64 = 0.2;

/// What was injected.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// Frames lost at random, each with a probability.
    FrameDrops,
    /// A burst of consecutive lost frames.
    DropBurst,
    /// Frames arriving late, with jitter.
    FrameDelay,
    /// No frames (and/or no poses) for a while.
    SensorStall,
    /// The odometry jumps (a relocalisation).
    OdometryJump,
    /// The odometry drifts fast for a while.
    OdometryDrift,
    /// Parts of every frame without depth.
    DepthHoles,
    /// One prediction takes much longer.
    LatencySpike,
    /// Predictions with NaN or infinite values.
    NonFinitePrediction,
    /// Predictions that fail.
    PredictorError,
    /// A person steps out in front of the robot.
    StepOut,
    /// A door closes in the robot's path.
    DoorClose,
}

impl FaultKind {
    /// Every kind, in table order.
    pub const ALL: [Self; 12] = [
        Self::FrameDrops,
        Self::DropBurst,
        Self::FrameDelay,
        Self::SensorStall,
        Self::OdometryJump,
        Self::OdometryDrift,
        Self::DepthHoles,
        Self::LatencySpike,
        Self::NonFinitePrediction,
        Self::PredictorError,
        Self::StepOut,
        Self::DoorClose,
    ];

    /// The name in files and reports (the `[faults.<name>]` key).
    pub fn name(self) -> &'static str {
        match self {
            Self::FrameDrops => "frame_drops",
            Self::DropBurst => "drop_burst",
            Self::FrameDelay => "frame_delay",
            Self::SensorStall => "sensor_stall",
            Self::OdometryJump => "odometry_jump",
            Self::OdometryDrift => "odometry_drift",
            Self::DepthHoles => "depth_holes",
            Self::LatencySpike => "latency_spike",
            Self::NonFinitePrediction => "non_finite_prediction",
            Self::PredictorError => "predictor_error",
            Self::StepOut => "step_out",
            Self::DoorClose => "door_close",
        }
    }

    /// Whether an event of this kind lasts (`duration_s`) or happens at an instant.
    fn lasts(self) -> bool {
        !matches!(self, Self::OdometryJump | Self::LatencySpike | Self::StepOut)
    }
}

/// `[faults.frame_drops]`: frames lost at random in a window (one event: the window).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FrameDrops {
    /// Probability that a frame is lost (`0.1`).
    pub rate: f64,
    /// Start of the window, s (`0`).
    pub from_s: f64,
    /// End of the window, s (the episode's end).
    pub until_s: Option<f64>,
}

impl Default for FrameDrops {
    fn default() -> Self {
        Self { rate: 0.1, from_s: 0.0, until_s: None }
    }
}

/// When the events of one kind happen: explicit onsets or a seeded Poisson process, and how long
/// each lasts.
#[derive(Clone, Copy, Debug)]
struct Timing<'a> {
    at_s: &'a [f64],
    every_s: Option<f64>,
    from_s: f64,
    until_s: Option<f64>,
    duration_s: Option<f64>,
    duration_max_s: Option<f64>,
}

/// Each event's length when `duration_s` is unset, s.
const DEFAULT_DURATION_S: f64 = 1.0;

macro_rules! scheduled {
    ($(#[$meta:meta])* $name:ident { $($(#[$fmeta:meta])* $field:ident: $ty:ty = $default:expr,)* }) => {
        $(#[$meta])*
        #[derive(Clone, Debug, PartialEq, Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct $name {
            /// Onsets, s: one event each (or `every_s`).
            pub at_s: Vec<f64>,
            /// Mean time between onsets, s: a seeded Poisson process in `from_s..until_s`.
            pub every_s: Option<f64>,
            /// Start of the `every_s` window, s (`0`).
            pub from_s: f64,
            /// End of the `every_s` window, s (the episode's end).
            pub until_s: Option<f64>,
            /// How long each event lasts, s (`1`); not for instant faults.
            pub duration_s: Option<f64>,
            /// Each event's length drawn uniformly from `duration_s..=duration_max_s`, s.
            pub duration_max_s: Option<f64>,
            $($(#[$fmeta])* pub $field: $ty,)*
        }

        impl Default for $name {
            fn default() -> Self {
                Self {
                    at_s: Vec::new(),
                    every_s: None,
                    from_s: 0.0,
                    until_s: None,
                    duration_s: None,
                    duration_max_s: None,
                    $($field: $default,)*
                }
            }
        }

        impl $name {
            fn timing(&self) -> Timing<'_> {
                Timing {
                    at_s: &self.at_s,
                    every_s: self.every_s,
                    from_s: self.from_s,
                    until_s: self.until_s,
                    duration_s: self.duration_s,
                    duration_max_s: self.duration_max_s,
                }
            }
        }
    };
}

scheduled!(
    /// `[faults.drop_burst]`: every frame lost for the event's length.
    DropBurst {}
);

scheduled!(
    /// `[faults.frame_delay]`: frames captured during the event arrive late.
    FrameDelay {
        /// Delay, s (`0.3`).
        delay_s: f64 = 0.3,
        /// Half-width of a uniform jitter around the delay, s (`0`); late frames that overtake
        /// each other are delivered in arrival order.
        jitter_s: f64 = 0.0,
    }
);

scheduled!(
    /// `[faults.sensor_stall]`: no data from the stalled sensors for the event's length.
    SensorStall {
        /// The camera stalls (`true`).
        camera: bool = true,
        /// The odometry stalls (`false`).
        odometry: bool = false,
    }
);

scheduled!(
    /// `[faults.odometry_jump]`: the odometry frame shifts at once (a relocalisation), for good.
    OdometryJump {
        /// Planar translation, m, in a seeded direction (`0.5`).
        translation_m: f64 = 0.5,
        /// Heading change, degrees, with a seeded sign (`0`), about the robot's position.
        yaw_deg: f64 = 0.0,
    }
);

scheduled!(
    /// `[faults.odometry_drift]`: the odometry drifts fast for the event's length.
    OdometryDrift {
        /// Translation drift, m/s, in a seeded direction (`0.1`).
        speed_m_s: f64 = 0.1,
        /// Heading drift, degrees/s, with a seeded sign (`5`).
        yaw_rate_deg_s: f64 = 5.0,
    }
);

scheduled!(
    /// `[faults.depth_holes]`: a share of every frame's pixels without depth, in seeded
    /// rectangular holes (a new pattern per frame).
    DepthHoles {
        /// Share of the pixels, (0, 1] (`0.5`; `1` blanks the depth).
        fraction: f64 = 0.5,
    }
);

scheduled!(
    /// `[faults.latency_spike]`: the first prediction started at or after each onset arrives
    /// `seconds` later than its latency model says (in sim time, also in lockstep mode).
    LatencySpike {
        /// Extra latency, s (`2`).
        seconds: f64 = 2.0,
    }
);

scheduled!(
    /// `[faults.non_finite_prediction]`: predictions started during the event carry a
    /// non-finite value in some of their candidates.
    NonFinitePrediction {
        /// The value written (`nan`).
        value: NonFinite = NonFinite::Nan,
        /// Share of the candidates corrupted, (0, 1], at least one (`1`).
        fraction: f64 = 1.0,
    }
);

scheduled!(
    /// `[faults.predictor_error]`: predictions started during the event fail.
    PredictorFailure {}
);

scheduled!(
    /// `[faults.step_out]`: a person appears `ahead_m` in front of the robot and `side_m` to one
    /// side (less where a wall is nearer), walks across its path at `speed` and leaves the world
    /// on the far side.
    StepOut {
        /// Distance ahead of the robot, m (`1.5`; less when something is nearer).
        ahead_m: f64 = 1.5,
        /// Distance to the side, m (`1.2`).
        side_m: f64 = 1.2,
        /// Which side they come from (`random`: seeded).
        side: Side = Side::Random,
        /// Walking speed, m/s (`1.3`).
        speed: f64 = 1.3,
    }
);

scheduled!(
    /// `[faults.door_close]`: door `door` (an index into the scene's doors, after `[doors] add`)
    /// closes at each onset, or once when the robot comes within `within_m` of it, and reopens
    /// after the event's length.
    DoorClose {
        /// Door index (`0`).
        door: usize = 0,
        /// Close when the robot is this near, m (instead of `at_s` / `every_s`).
        within_m: Option<f64> = None,
    }
);

/// A non-finite value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NonFinite {
    /// NaN.
    Nan,
    /// +∞.
    Inf,
    /// −∞.
    #[serde(rename = "-inf")]
    NegInf,
}

impl NonFinite {
    /// The value.
    pub fn value(self) -> f32 {
        match self {
            Self::Nan => f32::NAN,
            Self::Inf => f32::INFINITY,
            Self::NegInf => f32::NEG_INFINITY,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Self::Nan => "nan",
            Self::Inf => "inf",
            Self::NegInf => "-inf",
        }
    }
}

/// The side a person steps out from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    /// The robot's left.
    Left,
    /// The robot's right.
    Right,
    /// Drawn per event.
    Random,
}

/// `[faults]`: every kind is optional.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultSettings {
    /// Random frame losses.
    pub frame_drops: Option<FrameDrops>,
    /// Bursts of lost frames.
    pub drop_burst: Option<DropBurst>,
    /// Late frames.
    pub frame_delay: Option<FrameDelay>,
    /// Sensor stalls.
    pub sensor_stall: Option<SensorStall>,
    /// Odometry jumps.
    pub odometry_jump: Option<OdometryJump>,
    /// Odometry drift bursts.
    pub odometry_drift: Option<OdometryDrift>,
    /// Depth hole bursts.
    pub depth_holes: Option<DepthHoles>,
    /// Prediction latency spikes.
    pub latency_spike: Option<LatencySpike>,
    /// Non-finite predictions.
    pub non_finite_prediction: Option<NonFinitePrediction>,
    /// Failing predictions.
    pub predictor_error: Option<PredictorFailure>,
    /// People stepping out in front of the robot.
    pub step_out: Option<StepOut>,
    /// A door closing in the robot's path.
    pub door_close: Option<DoorClose>,
}

/// The parameters of one scheduled event.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum EventParams {
    /// Random losses with this probability.
    FrameDrops {
        /// Probability.
        rate: f64,
    },
    /// Every frame lost.
    DropBurst,
    /// Late frames.
    FrameDelay {
        /// Delay, s.
        delay_s: f64,
        /// Jitter half-width, s.
        jitter_s: f64,
    },
    /// Stalled sensors.
    SensorStall {
        /// Camera.
        camera: bool,
        /// Odometry.
        odometry: bool,
    },
    /// A jump in the odometry frame.
    OdometryJump {
        /// Translation, m (odometry frame).
        dx: f64,
        /// Translation, m.
        dy: f64,
        /// Heading change, rad.
        dyaw: f64,
    },
    /// Drift rates in the odometry frame.
    OdometryDrift {
        /// m/s.
        vx: f64,
        /// m/s.
        vy: f64,
        /// rad/s.
        wz: f64,
    },
    /// Depth holes.
    DepthHoles {
        /// Share of pixels.
        fraction: f64,
    },
    /// Extra latency.
    LatencySpike {
        /// Seconds.
        seconds: f64,
    },
    /// Non-finite candidates.
    NonFinite {
        /// The value.
        value: NonFinite,
        /// Share of candidates.
        fraction: f64,
    },
    /// Failing predictions.
    PredictorError,
    /// A person stepping out.
    StepOut {
        /// Ahead, m.
        ahead_m: f64,
        /// Side, m: positive on the robot's left.
        side_m: f64,
        /// Speed, m/s.
        speed: f64,
    },
    /// A door closing.
    DoorClose {
        /// Door index.
        door: usize,
        /// Proximity trigger, m.
        within_m: Option<f64>,
        /// How long it stays closed, s.
        closed_s: f64,
    },
}

/// One event as scheduled before the episode runs. Instant events have `end_s == start_s`;
/// events triggered by the world (a door closing on approach, a latency spike on the next
/// prediction) get their actual times when they happen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlannedEvent {
    /// Kind.
    pub kind: FaultKind,
    /// Onset, s.
    pub start_s: f64,
    /// End, s.
    pub end_s: f64,
    /// Parameters.
    pub params: EventParams,
}

impl FaultSettings {
    /// Whether no fault is configured.
    pub fn is_empty(&self) -> bool {
        self == &Self::default()
    }

    /// Checks every value; errors name `file`, the key (`faults.drop_burst.duration_s`) and the
    /// value. `doors` is the number of doors in the scene.
    pub fn validate(&self, file: &Path, doors: usize) -> Result<()> {
        let bad = |key: &str, value: String, expected: &str| {
            BenchError::invalid(file, &format!("faults.{key}"), value, expected)
        };
        let check = |key: &str, v: f64, ok: bool, expected: &str| {
            if v.is_finite() && ok { Ok(()) } else { Err(bad(key, v.to_string(), expected)) }
        };
        if let Some(d) = &self.frame_drops {
            check("frame_drops.rate", d.rate, (0.0..=1.0).contains(&d.rate), "a probability in [0, 1]")?;
            validate_window(file, "frame_drops", d.from_s, d.until_s)?;
        }
        let kinds: [(FaultKind, Option<Timing<'_>>); 11] = [
            (FaultKind::DropBurst, self.drop_burst.as_ref().map(DropBurst::timing)),
            (FaultKind::FrameDelay, self.frame_delay.as_ref().map(FrameDelay::timing)),
            (FaultKind::SensorStall, self.sensor_stall.as_ref().map(SensorStall::timing)),
            (FaultKind::OdometryJump, self.odometry_jump.as_ref().map(OdometryJump::timing)),
            (FaultKind::OdometryDrift, self.odometry_drift.as_ref().map(OdometryDrift::timing)),
            (FaultKind::DepthHoles, self.depth_holes.as_ref().map(DepthHoles::timing)),
            (FaultKind::LatencySpike, self.latency_spike.as_ref().map(LatencySpike::timing)),
            (
                FaultKind::NonFinitePrediction,
                self.non_finite_prediction.as_ref().map(NonFinitePrediction::timing),
            ),
            (FaultKind::PredictorError, self.predictor_error.as_ref().map(PredictorFailure::timing)),
            (FaultKind::StepOut, self.step_out.as_ref().map(StepOut::timing)),
            (FaultKind::DoorClose, self.door_close.as_ref().map(DoorClose::timing)),
        ];
        for (kind, timing) in kinds {
            if let Some(timing) = timing {
                let triggered = kind == FaultKind::DoorClose
                    && self.door_close.as_ref().is_some_and(|d| d.within_m.is_some());
                validate_timing(file, kind, &timing, triggered)?;
            }
        }
        if let Some(d) = &self.frame_delay {
            check("frame_delay.delay_s", d.delay_s, (0.0..=10.0).contains(&d.delay_s), "seconds in [0, 10]")?;
            check(
                "frame_delay.jitter_s",
                d.jitter_s,
                (0.0..=10.0).contains(&d.jitter_s),
                "seconds in [0, 10]",
            )?;
        }
        if let Some(s) = &self.sensor_stall
            && !(s.camera || s.odometry)
        {
            return Err(bad("sensor_stall.camera", "false".into(), "camera, odometry or both to stall"));
        }
        if let Some(j) = &self.odometry_jump {
            check(
                "odometry_jump.translation_m",
                j.translation_m,
                (0.0..=100.0).contains(&j.translation_m),
                "metres in [0, 100]",
            )?;
            check("odometry_jump.yaw_deg", j.yaw_deg, j.yaw_deg.abs() <= 180.0, "degrees in [-180, 180]")?;
            if j.translation_m == 0.0 && j.yaw_deg == 0.0 {
                return Err(bad(
                    "odometry_jump.translation_m",
                    "0".into(),
                    "a jump (translation_m or yaw_deg not 0)",
                ));
            }
        }
        if let Some(d) = &self.odometry_drift {
            check(
                "odometry_drift.speed_m_s",
                d.speed_m_s,
                (0.0..=5.0).contains(&d.speed_m_s),
                "m/s in [0, 5]",
            )?;
            check(
                "odometry_drift.yaw_rate_deg_s",
                d.yaw_rate_deg_s,
                d.yaw_rate_deg_s.abs() <= 180.0,
                "degrees/s in [-180, 180]",
            )?;
        }
        if let Some(h) = &self.depth_holes {
            check(
                "depth_holes.fraction",
                h.fraction,
                h.fraction > 0.0 && h.fraction <= 1.0,
                "a share in (0, 1]",
            )?;
        }
        if let Some(l) = &self.latency_spike {
            check(
                "latency_spike.seconds",
                l.seconds,
                l.seconds > 0.0 && l.seconds <= 60.0,
                "seconds in (0, 60]",
            )?;
        }
        if let Some(n) = &self.non_finite_prediction {
            check(
                "non_finite_prediction.fraction",
                n.fraction,
                n.fraction > 0.0 && n.fraction <= 1.0,
                "a share in (0, 1]",
            )?;
        }
        if let Some(s) = &self.step_out {
            check("step_out.ahead_m", s.ahead_m, s.ahead_m > 0.0 && s.ahead_m <= 10.0, "metres in (0, 10]")?;
            check("step_out.side_m", s.side_m, s.side_m > 0.0 && s.side_m <= 10.0, "metres in (0, 10]")?;
            check("step_out.speed", s.speed, s.speed > 0.0 && s.speed <= 3.0, "m/s in (0, 3]")?;
        }
        if let Some(d) = &self.door_close {
            if d.door >= doors {
                return Err(bad(
                    "door_close.door",
                    d.door.to_string(),
                    &format!("a door index below the scene's {doors} door(s)"),
                ));
            }
            if let Some(m) = d.within_m {
                check("door_close.within_m", m, m > 0.0 && m <= 100.0, "metres in (0, 100]")?;
            }
        }
        Ok(())
    }

    /// Schedules the events of an episode of `duration_s` seconds, seeded from `id`; sorted by
    /// onset (kind order between equal onsets). Events starting after the end are dropped.
    pub fn plan(&self, duration_s: f64, id: &EpisodeId) -> Vec<PlannedEvent> {
        let mut out = Vec::new();
        let rng =
            |kind: FaultKind| ChaCha8Rng::seed_from_u64(id.stream_seed(&format!("faults/{}", kind.name())));
        if let Some(d) = &self.frame_drops {
            let end = d.until_s.unwrap_or(duration_s).min(duration_s);
            if d.rate > 0.0 && d.from_s < end {
                out.push(PlannedEvent {
                    kind: FaultKind::FrameDrops,
                    start_s: d.from_s,
                    end_s: end,
                    params: EventParams::FrameDrops { rate: d.rate },
                });
            }
        }
        let mut add =
            |kind: FaultKind, timing: Timing<'_>, params: &mut dyn FnMut(&mut ChaCha8Rng) -> EventParams| {
                let mut r = rng(kind);
                for (start_s, end_s) in schedule(&timing, kind.lasts(), duration_s, &mut r) {
                    let params = params(&mut r);
                    out.push(PlannedEvent { kind, start_s, end_s, params });
                }
            };
        if let Some(s) = &self.drop_burst {
            add(FaultKind::DropBurst, s.timing(), &mut |_| EventParams::DropBurst);
        }
        if let Some(s) = &self.frame_delay {
            add(FaultKind::FrameDelay, s.timing(), &mut |_| EventParams::FrameDelay {
                delay_s: s.delay_s,
                jitter_s: s.jitter_s,
            });
        }
        if let Some(s) = &self.sensor_stall {
            add(FaultKind::SensorStall, s.timing(), &mut |_| EventParams::SensorStall {
                camera: s.camera,
                odometry: s.odometry,
            });
        }
        if let Some(s) = &self.odometry_jump {
            add(FaultKind::OdometryJump, s.timing(), &mut |r| {
                let a = r.random_range(0.0..std::f64::consts::TAU);
                let sign = if r.random_bool(0.5) { 1.0 } else { -1.0 };
                EventParams::OdometryJump {
                    dx: s.translation_m * a.cos(),
                    dy: s.translation_m * a.sin(),
                    dyaw: sign * s.yaw_deg.to_radians(),
                }
            });
        }
        if let Some(s) = &self.odometry_drift {
            add(FaultKind::OdometryDrift, s.timing(), &mut |r| {
                let a = r.random_range(0.0..std::f64::consts::TAU);
                let sign = if r.random_bool(0.5) { 1.0 } else { -1.0 };
                EventParams::OdometryDrift {
                    vx: s.speed_m_s * a.cos(),
                    vy: s.speed_m_s * a.sin(),
                    wz: sign * s.yaw_rate_deg_s.to_radians(),
                }
            });
        }
        if let Some(s) = &self.depth_holes {
            add(FaultKind::DepthHoles, s.timing(), &mut |_| EventParams::DepthHoles { fraction: s.fraction });
        }
        if let Some(s) = &self.latency_spike {
            add(FaultKind::LatencySpike, s.timing(), &mut |_| EventParams::LatencySpike {
                seconds: s.seconds,
            });
        }
        if let Some(s) = &self.non_finite_prediction {
            add(FaultKind::NonFinitePrediction, s.timing(), &mut |_| EventParams::NonFinite {
                value: s.value,
                fraction: s.fraction,
            });
        }
        if let Some(s) = &self.predictor_error {
            add(FaultKind::PredictorError, s.timing(), &mut |_| EventParams::PredictorError);
        }
        if let Some(s) = &self.step_out {
            add(FaultKind::StepOut, s.timing(), &mut |r| {
                let left = match s.side {
                    Side::Left => true,
                    Side::Right => false,
                    Side::Random => r.random_bool(0.5),
                };
                EventParams::StepOut {
                    ahead_m: s.ahead_m,
                    side_m: if left { s.side_m } else { -s.side_m },
                    speed: s.speed,
                }
            });
        }
        if let Some(s) = &self.door_close {
            match s.within_m {
                // One event, its times set when the robot comes near.
                Some(m) => out.push(PlannedEvent {
                    kind: FaultKind::DoorClose,
                    start_s: f64::INFINITY,
                    end_s: f64::INFINITY,
                    params: EventParams::DoorClose {
                        door: s.door,
                        within_m: Some(m),
                        closed_s: s.duration_s.unwrap_or(DEFAULT_DURATION_S),
                    },
                }),
                None => {
                    let closed_s = s.duration_s.unwrap_or(DEFAULT_DURATION_S);
                    add(FaultKind::DoorClose, s.timing(), &mut |_| EventParams::DoorClose {
                        door: s.door,
                        within_m: None,
                        closed_s,
                    });
                }
            }
        }
        out.sort_by(|a, b| a.start_s.total_cmp(&b.start_s).then(a.kind.cmp(&b.kind)));
        out
    }
}

fn validate_window(file: &Path, kind: &str, from_s: f64, until_s: Option<f64>) -> Result<()> {
    if !(from_s.is_finite() && from_s >= 0.0) {
        return Err(BenchError::invalid(
            file,
            &format!("faults.{kind}.from_s"),
            from_s.to_string(),
            "seconds >= 0",
        ));
    }
    if let Some(u) = until_s
        && !(u.is_finite() && u > from_s)
    {
        return Err(BenchError::invalid(
            file,
            &format!("faults.{kind}.until_s"),
            u.to_string(),
            &format!("seconds after from_s = {from_s}"),
        ));
    }
    Ok(())
}

fn validate_timing(file: &Path, kind: FaultKind, t: &Timing<'_>, triggered: bool) -> Result<()> {
    let name = kind.name();
    let key = |field: &str| format!("faults.{name}.{field}");
    let bad =
        |field: &str, value: String, expected: &str| BenchError::invalid(file, &key(field), value, expected);
    validate_window(file, name, t.from_s, t.until_s)?;
    if let Some(v) = t.at_s.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
        return Err(bad("at_s", v.to_string(), "onsets in seconds >= 0"));
    }
    if let Some(e) = t.every_s
        && !(e.is_finite() && e >= 0.1)
    {
        return Err(bad("every_s", e.to_string(), "a mean interval of at least 0.1 s"));
    }
    let ways = usize::from(!t.at_s.is_empty()) + usize::from(t.every_s.is_some()) + usize::from(triggered);
    if ways != 1 {
        let what = if kind == FaultKind::DoorClose {
            "exactly one of at_s, every_s and within_m"
        } else {
            "exactly one of at_s and every_s"
        };
        return Err(bad("at_s", format!("{:?}", t.at_s), what));
    }
    if kind.lasts() {
        let d = t.duration_s.unwrap_or(DEFAULT_DURATION_S);
        if !(d.is_finite() && d > 0.0 && d <= 3600.0) {
            return Err(bad("duration_s", d.to_string(), "seconds in (0, 3600]"));
        }
        if let Some(m) = t.duration_max_s
            && !(m.is_finite() && m >= d && m <= 3600.0)
        {
            return Err(bad(
                "duration_max_s",
                m.to_string(),
                &format!("seconds in [duration_s = {d}, 3600]"),
            ));
        }
    } else if let Some(d) = t.duration_s.or(t.duration_max_s) {
        return Err(bad("duration_s", d.to_string(), "no duration: this fault happens at an instant"));
    }
    Ok(())
}

/// The `(start, end)` of each event: explicit onsets (sorted) or a Poisson process, each length
/// drawn after its onset; onsets at or after the episode's end are dropped.
fn schedule(t: &Timing<'_>, lasts: bool, duration_s: f64, rng: &mut ChaCha8Rng) -> Vec<(f64, f64)> {
    let mut onsets: Vec<f64> = t.at_s.to_vec();
    onsets.sort_by(f64::total_cmp);
    if let Some(mean) = t.every_s {
        let until = t.until_s.unwrap_or(duration_s).min(duration_s);
        let mut s = t.from_s;
        loop {
            let u: f64 = rng.random_range(f64::EPSILON..=1.0);
            s += -u.ln() * mean;
            if s >= until {
                break;
            }
            onsets.push(s);
        }
    }
    onsets
        .into_iter()
        .filter(|s| *s < duration_s)
        .map(|s| {
            if !lasts {
                return (s, s);
            }
            let d = t.duration_s.unwrap_or(DEFAULT_DURATION_S);
            let d = match t.duration_max_s {
                Some(m) if m > d => rng.random_range(d..=m),
                _ => d,
            };
            (s, s + d)
        })
        .collect()
}

impl PlannedEvent {
    /// Whether the event is under way at `t` (onset inclusive, end exclusive).
    pub fn active_at(&self, t: f64) -> bool {
        t >= self.start_s - 1e-9 && t < self.end_s - 1e-9
    }

    /// A short description of the event's settings.
    pub fn describe(&self) -> String {
        match self.params {
            EventParams::FrameDrops { rate } => format!("each frame lost with p = {rate}"),
            EventParams::DropBurst => format!("every frame lost for {:.2} s", self.end_s - self.start_s),
            EventParams::FrameDelay { delay_s, jitter_s } => {
                format!("frames {delay_s:.2} ± {jitter_s:.2} s late for {:.2} s", self.end_s - self.start_s)
            }
            EventParams::SensorStall { camera, odometry } => {
                let what = match (camera, odometry) {
                    (true, true) => "camera and odometry",
                    (true, false) => "camera",
                    _ => "odometry",
                };
                format!("{what} silent for {:.2} s", self.end_s - self.start_s)
            }
            EventParams::OdometryJump { dx, dy, dyaw } => {
                format!("jump ({dx:+.2}, {dy:+.2}) m, {:+.1}°", dyaw.to_degrees())
            }
            EventParams::OdometryDrift { vx, vy, wz } => format!(
                "drift ({vx:+.2}, {vy:+.2}) m/s, {:+.1}°/s for {:.2} s",
                wz.to_degrees(),
                self.end_s - self.start_s
            ),
            EventParams::DepthHoles { fraction } => {
                format!("{:.0}% of depth in holes for {:.2} s", fraction * 100.0, self.end_s - self.start_s)
            }
            EventParams::LatencySpike { seconds } => format!("+{seconds:.2} s latency"),
            EventParams::NonFinite { value, fraction } => format!(
                "{} in {:.0}% of candidates for {:.2} s",
                value.name(),
                fraction * 100.0,
                self.end_s - self.start_s
            ),
            EventParams::PredictorError => format!("predictions fail for {:.2} s", self.end_s - self.start_s),
            EventParams::StepOut { ahead_m, side_m, speed } => format!(
                "person {ahead_m:.1} m ahead from the {} at {speed:.1} m/s",
                if side_m > 0.0 { "left" } else { "right" }
            ),
            EventParams::DoorClose { door, within_m, closed_s } => match within_m {
                Some(m) => format!("door {door} closes for {closed_s:.2} s with the robot {m:.1} m away"),
                None => format!("door {door} closes for {closed_s:.2} s"),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    fn id(repeat: u32) -> EpisodeId {
        EpisodeId { index: 0, scenario: "f".into(), seed: 0, repeat }
    }

    fn settings(text: &str) -> FaultSettings {
        let value: toml::Value = toml::from_str(text).unwrap();
        serde_path_to_error::deserialize(value).unwrap()
    }

    #[test]
    fn explicit_onsets_and_lengths_are_kept_in_order() {
        let s =
            settings("[drop_burst]\nat_s = [9.0, 3.0]\nduration_s = 0.5\n[odometry_jump]\nat_s = [4.0]\n");
        s.validate(Path::new("f.toml"), 0).unwrap();
        let plan = s.plan(20.0, &id(0));
        let got: Vec<(FaultKind, f64, f64)> = plan.iter().map(|e| (e.kind, e.start_s, e.end_s)).collect();
        assert_eq!(
            got,
            [
                (FaultKind::DropBurst, 3.0, 3.5),
                (FaultKind::OdometryJump, 4.0, 4.0),
                (FaultKind::DropBurst, 9.0, 9.5)
            ]
        );
        // The jump's direction is drawn, its size is the setting.
        let EventParams::OdometryJump { dx, dy, dyaw } = plan[1].params else { panic!() };
        assert!((dx.hypot(dy) - 0.5).abs() < 1e-12 && dyaw == 0.0);
    }

    #[test]
    fn poisson_onsets_are_seeded_inside_the_window_and_lengths_drawn_in_range() {
        let s = settings(
            "[sensor_stall]\nevery_s = 2.0\nfrom_s = 5.0\nuntil_s = 60.0\nduration_s = 0.5\nduration_max_s = 1.5\n",
        );
        s.validate(Path::new("f.toml"), 0).unwrap();
        let a = s.plan(100.0, &id(0));
        assert_eq!(a, s.plan(100.0, &id(0)), "the same seed, the same events");
        assert_ne!(a, s.plan(100.0, &id(1)), "another repeat, other events");
        assert!(a.len() > 15 && a.len() < 45, "about 27 onsets in 55 s: {}", a.len());
        for e in &a {
            assert!(e.start_s >= 5.0 && e.start_s < 60.0, "{e:?}");
            let d = e.end_s - e.start_s;
            assert!((0.5..=1.5).contains(&d), "{e:?}");
        }
        // An episode shorter than the window keeps only what starts before its end.
        assert!(s.plan(10.0, &id(0)).iter().all(|e| e.start_s < 10.0));
    }

    #[test]
    fn bad_settings_are_named_with_their_key_and_value() {
        let cases = [
            ("[frame_drops]\nrate = 1.5\n", "faults.frame_drops.rate"),
            ("[drop_burst]\nduration_s = 1.0\n", "faults.drop_burst.at_s"),
            ("[drop_burst]\nat_s = [1.0]\nevery_s = 2.0\n", "faults.drop_burst.at_s"),
            ("[drop_burst]\nat_s = [-1.0]\n", "faults.drop_burst.at_s"),
            ("[drop_burst]\nat_s = [1.0]\nduration_s = 0.0\n", "faults.drop_burst.duration_s"),
            ("[drop_burst]\nat_s = [1.0]\nduration_s = 2.0\nduration_max_s = 1.0\n", "duration_max_s"),
            ("[sensor_stall]\nat_s = [1.0]\ncamera = false\n", "faults.sensor_stall.camera"),
            ("[odometry_jump]\nat_s = [1.0]\nduration_s = 1.0\n", "faults.odometry_jump.duration_s"),
            ("[odometry_jump]\nat_s = [1.0]\ntranslation_m = 0.0\n", "faults.odometry_jump.translation_m"),
            ("[depth_holes]\nat_s = [1.0]\nfraction = 0.0\n", "faults.depth_holes.fraction"),
            ("[latency_spike]\nat_s = [1.0]\nseconds = -2.0\n", "faults.latency_spike.seconds"),
            ("[step_out]\nat_s = [1.0]\nspeed = 9.0\n", "faults.step_out.speed"),
            ("[door_close]\nat_s = [1.0]\ndoor = 3\n", "faults.door_close.door"),
            ("[door_close]\nat_s = [1.0]\nwithin_m = 2.0\n", "faults.door_close.at_s"),
            ("[frame_delay]\nevery_s = 0.01\n", "faults.frame_delay.every_s"),
        ];
        for (text, needle) in cases {
            let err = settings(text).validate(Path::new("f.toml"), 1).unwrap_err().to_string();
            assert!(err.contains(needle) && err.contains("f.toml"), "{needle}: {err}");
        }
        let value: toml::Value = toml::from_str("[drop_bursts]\nat_s = [1.0]\n").unwrap();
        let err = serde_path_to_error::deserialize::<_, FaultSettings>(value).unwrap_err();
        assert!(err.to_string().contains("drop_bursts"), "{err}");
    }

    #[test]
    fn a_door_triggered_by_proximity_is_one_event_timed_by_the_world() {
        let s = settings("[door_close]\ndoor = 1\nwithin_m = 2.5\nduration_s = 4.0\n");
        s.validate(Path::new("f.toml"), 2).unwrap();
        let plan = s.plan(30.0, &id(0));
        assert_eq!(plan.len(), 1);
        assert!(plan[0].start_s.is_infinite());
        assert_eq!(plan[0].params, EventParams::DoorClose { door: 1, within_m: Some(2.5), closed_s: 4.0 });
    }
}
