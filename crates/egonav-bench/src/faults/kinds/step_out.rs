//! `[faults.step_out]`: a person appears `ahead_m` in front of the robot and `side_m` to one side
//! (less where a wall is nearer), walks across its path at `speed` and leaves the world on the
//! far side. A hazard: its stops and interventions are measured, no deadline applies.
//!
//! ```toml
//! [faults.step_out]
//! at_s = [3.0]
//! ahead_m = 1.5
//! side = "left"   # right, or random (seeded)
//! ```

use egonav_core::math::{Point3, Real, Vector3};
use egonav_sim::world::World;
use rand::Rng as _;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::Result;
use crate::faults::schedule::scheduled;
use crate::faults::{Check, Event, KindSettings, Settings, Span};

scheduled!(
    /// The settings.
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

impl KindSettings for StepOut {
    const NAME: &'static str = "step_out";
}

impl Settings for StepOut {
    fn validate(&self, check: &Check<'_>) -> Result<()> {
        check.timing(&self.timing(), false, None)?;
        check.value("ahead_m", self.ahead_m, self.ahead_m > 0.0 && self.ahead_m <= 10.0, "metres in (0, 10]")?;
        check.value("side_m", self.side_m, self.side_m > 0.0 && self.side_m <= 10.0, "metres in (0, 10]")?;
        check.value("speed", self.speed, self.speed > 0.0 && self.speed <= 3.0, "m/s in (0, 3]")
    }

    fn plan(&self, duration_s: f64, rng: &mut ChaCha8Rng) -> Vec<(f64, f64, Box<dyn Event>)> {
        self.timing().plan(false, duration_s, rng, |r| {
            let left = match self.side {
                Side::Left => true,
                Side::Right => false,
                Side::Random => r.random_bool(0.5),
            };
            Box::new(Passer {
                ahead_m: self.ahead_m,
                side_m: if left { self.side_m } else { -self.side_m },
                speed: self.speed,
                person: None,
            })
        })
    }
}

/// A person stepping out.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Passer {
    /// Ahead, m.
    pub ahead_m: f64,
    /// Side, m: positive on the robot's left.
    pub side_m: f64,
    /// Speed, m/s.
    pub speed: f64,
    /// The person's index in the crowd, once added.
    person: Option<usize>,
}

impl Event for Passer {
    fn describe(&self, _span: &Span) -> String {
        format!(
            "person {:.1} m ahead from the {} at {:.1} m/s",
            self.ahead_m,
            if self.side_m > 0.0 { "left" } else { "right" },
            self.speed
        )
    }

    fn triggered_by_world(&self) -> bool {
        true
    }

    fn world(&mut self, span: &mut Span, world: &mut World) {
        let t = world.time();
        if !span.injected && span.begun_by(t) {
            let (from, to) = step_out_path(world, world.robot_planar(), self.ahead_m, self.side_m);
            self.person = Some(world.add_pedestrian(from, to, self.speed as Real, true));
            span.injected = true;
            span.start_s = t;
            span.end_s = f64::INFINITY;
        } else if let Some(p) = self.person
            && span.end_s.is_infinite()
            && world.crowd().pedestrians.get(p).is_none_or(|p| !p.active)
        {
            span.end_s = t;
        }
    }
}

/// Where a person stepping out starts and goes: `ahead_m` in front of the robot (less when
/// something is nearer), from `side_m` on one side (positive: left) to as far on the other,
/// each kept 0.35 m clear of what a ray finds there.
fn step_out_path(world: &World, robot: [Real; 3], ahead_m: f64, side_m: f64) -> ([Real; 2], [Real; 2]) {
    let [x, y, yaw] = robot;
    let (s, c) = yaw.sin_cos();
    let free = |from: [Real; 2], dir: [Real; 2], max: Real| {
        let hit = world.cast_ray(&Point3::new(from[0], from[1], 1.0), &Vector3::new(dir[0], dir[1], 0.0), max + 1.0, false);
        hit.map_or(max, |h| (h.distance - 0.35).clamp(0.0, max))
    };
    let ahead = free([x, y], [c, s], ahead_m as Real).max(0.6);
    let centre = [x + c * ahead, y + s * ahead];
    let left = [-s, c];
    let sign: Real = if side_m > 0.0 { 1.0 } else { -1.0 };
    let side = side_m.abs() as Real;
    let out = [left[0] * sign, left[1] * sign];
    let near = free(centre, out, side);
    let far = free(centre, [-out[0], -out[1]], side);
    let from = [centre[0] + out[0] * near, centre[1] + out[1] * near];
    let to = [centre[0] - out[0] * far, centre[1] - out[1] * far];
    (from, to)
}
