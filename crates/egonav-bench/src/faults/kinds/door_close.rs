//! `[faults.door_close]`: door `door` (an index into the scene's doors, after `[doors] add`)
//! closes at each onset, or once when the robot comes within `within_m` of it, and reopens after
//! the event's length. A hazard: its stops and interventions are measured, no deadline applies.
//!
//! ```toml
//! [faults.door_close]
//! door = 0
//! within_m = 2.5     # or at_s / every_s
//! duration_s = 3.0
//! ```

use egonav_sim::scene::DoorMode;
use egonav_sim::world::World;
use rand_chacha::ChaCha8Rng;

use crate::Result;
use crate::faults::schedule::scheduled;
use crate::faults::{Check, Event, KindSettings, Settings, Span};

scheduled!(
    /// The settings.
    DoorClose {
        /// Door index (`0`).
        door: usize = 0,
        /// Close when the robot is this near, m (instead of `at_s` / `every_s`).
        within_m: Option<f64> = None,
    }
);

impl KindSettings for DoorClose {
    const NAME: &'static str = "door_close";
}

impl Settings for DoorClose {
    fn validate(&self, check: &Check<'_>) -> Result<()> {
        check.timing(&self.timing(), true, Some(("within_m", self.within_m.is_some())))?;
        if self.door >= check.doors {
            return Err(check.bad(
                "door",
                self.door.to_string(),
                &format!("a door index below the scene's {} door(s)", check.doors),
            ));
        }
        if let Some(m) = self.within_m {
            check.value("within_m", m, m > 0.0 && m <= 100.0, "metres in (0, 100]")?;
        }
        Ok(())
    }

    fn plan(&self, duration_s: f64, rng: &mut ChaCha8Rng) -> Vec<(f64, f64, Box<dyn Event>)> {
        let close = Close {
            door: self.door,
            within_m: self.within_m,
            closed_s: self.timing().duration(),
            mode_before: None,
            reopened: false,
        };
        match self.within_m {
            // One event, its times set when the robot comes near.
            Some(_) => vec![(f64::INFINITY, f64::INFINITY, Box::new(close))],
            None => self.timing().plan(true, duration_s, rng, |_| Box::new(close)),
        }
    }
}

/// A door closing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Close {
    /// Door index.
    pub door: usize,
    /// Proximity trigger, m.
    pub within_m: Option<f64>,
    /// How long it stays closed, s.
    pub closed_s: f64,
    /// The door's mode before the event closed it.
    mode_before: Option<DoorMode>,
    /// Whether the event has reopened it.
    reopened: bool,
}

impl Event for Close {
    fn describe(&self, _span: &Span) -> String {
        match self.within_m {
            Some(m) => format!("door {} closes for {:.2} s with the robot {m:.1} m away", self.door, self.closed_s),
            None => format!("door {} closes for {:.2} s", self.door, self.closed_s),
        }
    }

    fn triggered_by_world(&self) -> bool {
        true
    }

    fn world(&mut self, span: &mut Span, world: &mut World) {
        let t = world.time();
        let Some(spec) = world.scene().doors.get(self.door).map(|d| d.spec.clone()) else { return };
        let [rx, ry, _] = world.robot_planar();
        let due = match self.within_m {
            Some(m) => f64::from((spec.at[0] - rx).hypot(spec.at[1] - ry)) <= m,
            None => span.begun_by(t),
        };
        if !span.injected && due {
            self.mode_before = Some(spec.mode);
            world.set_door_mode(self.door, DoorMode::Closed);
            span.injected = true;
            span.start_s = t;
            span.end_s = t + self.closed_s;
        } else if span.injected && !self.reopened && t >= span.end_s - 1e-9 {
            world.set_door_mode(self.door, self.mode_before.unwrap_or(DoorMode::Open));
            self.reopened = true;
        }
    }
}
