//! Fault injection: a scenario's `[faults]` table, the events it schedules, the injectors at the
//! bench's robot adapter, predictor and plan timing, and the measurement of how the stack took
//! each event (time to a safe stop, time to recover, whether the operator had to step in).
//!
//! ```toml
//! [faults.drop_burst]        # one table per kind: `[faults.<kind>]`
//! at_s = [6.0, 14.0]         # onsets; or every_s = 8.0 (seeded Poisson in from_s..until_s)
//! duration_s = 0.8           # duration_max_s = 1.5: each length drawn from [0.8, 1.5]
//! ```
//!
//! Each kind is one file in [`kinds`] (its settings, their checks, how they become events, what
//! an event does at each seam and what it makes bad) and one line in that module's registry,
//! which also fixes the kinds' order in the fault table. The seams ([`inject::FaultRuntime`])
//! and the measurement ([`measure`]) know no kind by name: they call the [`Event`] hooks.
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
pub mod kinds;
pub mod measure;
pub mod schedule;

use std::path::Path;
use std::sync::{Arc, LazyLock};

use egonav_core::math::Isometry3;
use egonav_core::{RgbdFrame, Trajectory};
use egonav_sim::world::World;
use egonav_stack::PredictorError;
use rand::SeedableRng as _;
use rand_chacha::ChaCha8Rng;
use serde::de::{DeserializeOwned, DeserializeSeed, MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use self::inject::{Counters, Streams, Thresholds};
use self::measure::TickRecord;
pub use self::measure::{FaultEvent, FaultRow, fault_table};
pub use self::schedule::Check;
use crate::Result;
use crate::episode::EpisodeId;

/// A safe stop must follow bad data within this time, s (simulated).
pub const SAFE_STOP_DEADLINE_S: f64 = 0.2;

/// A kind's `[faults.<NAME>]` table: its keys (serde, `deny_unknown_fields`), their checks and
/// how they become events.
pub trait Settings: std::fmt::Debug + Send + Sync + 'static {
    /// Checks every value; errors name the key (`check.bad`) and the value.
    fn validate(&self, check: &Check<'_>) -> Result<()>;

    /// The events of an episode of `duration_s` seconds, as `(start, end, event)`, drawing from
    /// `rng` (the kind's own stream); events starting after the end are left out.
    fn plan(&self, duration_s: f64, rng: &mut ChaCha8Rng) -> Vec<(f64, f64, Box<dyn Event>)>;
}

/// A registered kind: its settings type and the name of its table.
pub trait KindSettings: Settings + DeserializeOwned {
    /// The `[faults.<NAME>]` key and the name in reports.
    const NAME: &'static str;
}

/// One scheduled event's behaviour: what it does at each seam (every hook is called for every
/// event, in onset order, and decides from the event's [`Span`] whether it is under way) and how
/// its effect on the stack's data is measured. Defaults do nothing.
pub trait Event: std::fmt::Debug + Send {
    /// A short description of the settings (the span gives the times).
    fn describe(&self, span: &Span) -> String;

    /// Whether the world or the stack triggers the event (the next prediction, a person, a door
    /// on approach), so that it counts only once it happened.
    fn triggered_by_world(&self) -> bool {
        false
    }

    /// The odometry at `t` (`dt` after the last reading), as reported with the faults so far.
    fn odometry(&mut self, _span: &mut Span, _t: f64, _dt: f64, _reported: &Isometry3) -> Odometry {
        Odometry::default()
    }

    /// The frame sensed at `t`, which the event may change; returns whether it loses it.
    fn frame(&mut self, _span: &mut Span, _t: f64, _frame: &mut RgbdFrame, _streams: &mut Streams) -> bool {
        false
    }

    /// When a frame sensed at `t` reaches the stack, if the event delays it.
    fn delivery(&mut self, _span: &mut Span, _t: f64, _streams: &mut Streams) -> Option<f64> {
        None
    }

    /// The world before it steps on (people, doors).
    fn world(&mut self, _span: &mut Span, _world: &mut World) {}

    /// The prediction observed at `observed_at`, which the event may corrupt or fail; returns
    /// whether it did.
    fn predict(
        &mut self,
        _span: &mut Span,
        _observed_at: f64,
        _out: &mut std::result::Result<Vec<Trajectory>, PredictorError>,
        _streams: &mut Streams,
    ) -> bool {
        false
    }

    /// The arrival of the prediction started at `started_at`, if the event moves it (the first
    /// event that does wins).
    fn arrival(&mut self, _span: &mut Span, _started_at: f64, _arrival: f64) -> Option<f64> {
        None
    }

    /// Since when the data this event (index `me` in the episode) is answerable for is bad at
    /// `rec`; `None`: not bad, or a hazard that never makes data bad.
    fn bad_since(&self, _rec: &TickRecord, _me: usize) -> Option<f64> {
        None
    }

    /// The ticks whose bad data the event answers for.
    fn window(&self, start_s: f64, end_s: f64, th: &Thresholds) -> (f64, f64) {
        (start_s, end_s + th.stale_after_s)
    }

    /// What it did, from its counters, for the report (after the description).
    fn detail(&self, _counters: Counters) -> Option<String> {
        None
    }
}

/// What an event did to one odometry reading.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Odometry {
    /// `world_from_world` applied to this and every later reading.
    pub shift: Option<Isometry3>,
    /// The reading is not delivered.
    pub stalled: bool,
    /// The reading is the first after a jump (bad from its delivery).
    pub jumped: bool,
}

/// An event's times and what it did so far.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Span {
    /// Onset, s (set by the world for triggered events).
    pub start_s: f64,
    /// End, s.
    pub end_s: f64,
    /// Whether it happened.
    pub injected: bool,
    /// Readings it saw and hit.
    pub counters: Counters,
}

impl Span {
    /// Whether the event is under way at `t` (onset inclusive, end exclusive).
    pub fn active_at(&self, t: f64) -> bool {
        t >= self.start_s - 1e-9 && t < self.end_s - 1e-9
    }

    /// Whether the onset has come by `t`.
    pub fn begun_by(&self, t: f64) -> bool {
        t >= self.start_s - 1e-9
    }

    /// Marks the event injected; counts a reading seen and, when `hit`, hit.
    pub fn count(&mut self, hit: bool) {
        self.injected = true;
        self.counters.seen += 1;
        if hit {
            self.counters.hit += 1;
        }
    }

    /// Its length, s.
    pub fn length_s(&self) -> f64 {
        self.end_s - self.start_s
    }
}

/// One fault kind, by its place in the registry ([`kinds`]), which is the fault table's order.
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct FaultKind(u16);

/// A kind as the registry holds it.
trait Kind: Sync {
    fn name(&self) -> &'static str;
    fn parse(&self, value: toml::Value) -> std::result::Result<Arc<dyn Settings>, String>;
}

/// The registry's entry of settings type `S`.
struct Entry<S>(std::marker::PhantomData<fn() -> S>);

impl<S: KindSettings> Kind for Entry<S> {
    fn name(&self) -> &'static str {
        S::NAME
    }

    fn parse(&self, value: toml::Value) -> std::result::Result<Arc<dyn Settings>, String> {
        serde_path_to_error::deserialize::<_, S>(value).map(|s| Arc::new(s) as Arc<dyn Settings>).map_err(
            |e| match e.path().to_string().as_str() {
                "." => e.into_inner().to_string(),
                path => format!("{path}: {}", e.into_inner()),
            },
        )
    }
}

static NAMES: LazyLock<Vec<&'static str>> = LazyLock::new(|| kinds::KINDS.iter().map(|k| k.name()).collect());

impl FaultKind {
    /// Every kind, in table order.
    pub fn all() -> impl Iterator<Item = Self> {
        (0..kinds::KINDS.len()).map(|i| Self(i as u16))
    }

    /// The kind of this name.
    pub fn named(name: &str) -> Option<Self> {
        NAMES.iter().position(|n| *n == name).map(|i| Self(i as u16))
    }

    /// The name in files and reports (the `[faults.<name>]` key).
    pub fn name(self) -> &'static str {
        self.entry().name()
    }

    fn entry(self) -> &'static dyn Kind {
        kinds::KINDS[usize::from(self.0)]
    }
}

impl std::fmt::Debug for FaultKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Serialize for FaultKind {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for FaultKind {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        Self::named(&name).ok_or_else(|| serde::de::Error::unknown_variant(&name, &NAMES))
    }
}

/// `[faults]`: a table per kind, every kind optional.
#[derive(Clone, Debug, Default)]
pub struct FaultSettings {
    /// The kinds configured, in table order.
    kinds: Vec<(FaultKind, Arc<dyn Settings>)>,
}

impl<'de> Deserialize<'de> for FaultSettings {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct Tables;
        struct Table(FaultKind);
        impl<'de> DeserializeSeed<'de> for Table {
            type Value = Arc<dyn Settings>;
            fn deserialize<D: Deserializer<'de>>(self, d: D) -> std::result::Result<Self::Value, D::Error> {
                let value = toml::Value::deserialize(d)?;
                self.0.entry().parse(value).map_err(serde::de::Error::custom)
            }
        }
        impl<'de> Visitor<'de> for Tables {
            type Value = FaultSettings;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a table per fault kind")
            }
            fn visit_map<A: MapAccess<'de>>(
                self,
                mut map: A,
            ) -> std::result::Result<FaultSettings, A::Error> {
                let mut kinds = Vec::new();
                while let Some(name) = map.next_key::<String>()? {
                    let kind = FaultKind::named(&name)
                        .ok_or_else(|| serde::de::Error::unknown_field(&name, &NAMES))?;
                    kinds.push((kind, map.next_value_seed(Table(kind))?));
                }
                kinds.sort_by_key(|(k, _)| *k);
                Ok(FaultSettings { kinds })
            }
        }
        d.deserialize_map(Tables)
    }
}

impl FaultSettings {
    /// Whether no fault is configured.
    pub fn is_empty(&self) -> bool {
        self.kinds.is_empty()
    }

    /// The kinds configured, in table order.
    pub fn kinds(&self) -> impl Iterator<Item = FaultKind> + '_ {
        self.kinds.iter().map(|(k, _)| *k)
    }

    /// Checks every value; errors name `file`, the key (`faults.drop_burst.duration_s`) and the
    /// value. `doors` is the number of doors in the scene.
    pub fn validate(&self, file: &Path, doors: usize) -> Result<()> {
        for (kind, settings) in &self.kinds {
            settings.validate(&Check { file, kind: kind.name(), doors })?;
        }
        Ok(())
    }

    /// Schedules the events of an episode of `duration_s` seconds, each kind from its own stream
    /// (`faults/<kind>`) seeded from `id`; sorted by onset (kind order between equal onsets).
    pub fn plan(&self, duration_s: f64, id: &EpisodeId) -> Vec<PlannedEvent> {
        let mut out: Vec<PlannedEvent> = Vec::new();
        for (kind, settings) in &self.kinds {
            let mut rng = ChaCha8Rng::seed_from_u64(id.stream_seed(&format!("faults/{}", kind.name())));
            out.extend(settings.plan(duration_s, &mut rng).into_iter().map(|(start_s, end_s, event)| {
                PlannedEvent { kind: *kind, span: Span { start_s, end_s, ..Span::default() }, event }
            }));
        }
        out.sort_by(|a, b| a.span.start_s.total_cmp(&b.span.start_s).then(a.kind.cmp(&b.kind)));
        out
    }
}

/// One event as scheduled before the episode runs, and as it went. Instant events have
/// `end_s == start_s`; events triggered by the world (a door closing on approach, a latency spike
/// on the next prediction) get their actual times when they happen.
#[derive(Debug)]
pub struct PlannedEvent {
    /// Kind.
    pub kind: FaultKind,
    /// Its times and counters.
    pub span: Span,
    /// What it does.
    pub event: Box<dyn Event>,
}

impl PlannedEvent {
    /// A short description of the event's settings.
    pub fn describe(&self) -> String {
        self.event.describe(&self.span)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    fn id(repeat: u32) -> EpisodeId {
        EpisodeId { index: 0, scenario: "f".into(), seed: 0, repeat }
    }

    pub(crate) fn settings(text: &str) -> FaultSettings {
        let value: toml::Value = toml::from_str(text).unwrap();
        serde_path_to_error::deserialize(value).unwrap()
    }

    fn kind(name: &str) -> FaultKind {
        FaultKind::named(name).unwrap()
    }

    fn times(plan: &[PlannedEvent]) -> Vec<(FaultKind, f64, f64)> {
        plan.iter().map(|e| (e.kind, e.span.start_s, e.span.end_s)).collect()
    }

    #[test]
    fn the_registry_names_every_kind_once_in_table_order() {
        let names: Vec<&str> = FaultKind::all().map(FaultKind::name).collect();
        assert_eq!(names.first(), Some(&"frame_drops"));
        let mut unique = names.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), names.len(), "{names:?}");
        for k in FaultKind::all() {
            assert_eq!(FaultKind::named(k.name()), Some(k));
            let json = serde_json::to_string(&k).unwrap();
            assert_eq!(json, format!("\"{}\"", k.name()));
            assert_eq!(serde_json::from_str::<FaultKind>(&json).unwrap(), k);
        }
        assert!(serde_json::from_str::<FaultKind>("\"frame_drop\"").is_err());
    }

    #[test]
    fn explicit_onsets_and_lengths_are_kept_in_order() {
        let s =
            settings("[drop_burst]\nat_s = [9.0, 3.0]\nduration_s = 0.5\n[odometry_jump]\nat_s = [4.0]\n");
        s.validate(Path::new("f.toml"), 0).unwrap();
        let plan = s.plan(20.0, &id(0));
        assert_eq!(
            times(&plan),
            [
                (kind("drop_burst"), 3.0, 3.5),
                (kind("odometry_jump"), 4.0, 4.0),
                (kind("drop_burst"), 9.0, 9.5)
            ]
        );
        assert!(plan[1].describe().starts_with("jump ("), "{}", plan[1].describe());
    }

    #[test]
    fn poisson_onsets_are_seeded_inside_the_window_and_lengths_drawn_in_range() {
        let s = settings(
            "[sensor_stall]\nevery_s = 2.0\nfrom_s = 5.0\nuntil_s = 60.0\nduration_s = 0.5\nduration_max_s = 1.5\n",
        );
        s.validate(Path::new("f.toml"), 0).unwrap();
        let a = times(&s.plan(100.0, &id(0)));
        assert_eq!(a, times(&s.plan(100.0, &id(0))), "the same seed, the same events");
        assert_ne!(a, times(&s.plan(100.0, &id(1))), "another repeat, other events");
        assert!(a.len() > 15 && a.len() < 45, "about 27 onsets in 55 s: {}", a.len());
        for (_, start, end) in &a {
            assert!(*start >= 5.0 && *start < 60.0, "{start}");
            assert!((0.5..=1.5).contains(&(end - start)), "{start} {end}");
        }
        // An episode shorter than the window keeps only what starts before its end.
        assert!(s.plan(10.0, &id(0)).iter().all(|e| e.span.start_s < 10.0));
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
        // Unknown kinds and keys, and wrong types, are refused when the table is read, with the
        // path to what is wrong.
        for (text, needle) in [
            ("[drop_bursts]\nat_s = [1.0]\n", "drop_bursts"),
            ("[drop_burst]\nat = [1.0]\n", "unknown field `at`"),
            ("[frame_drops]\nrate = \"high\"\n", "rate: invalid type"),
        ] {
            let value: toml::Value = toml::from_str(text).unwrap();
            let err = serde_path_to_error::deserialize::<_, FaultSettings>(value).unwrap_err();
            assert!(err.to_string().contains(needle), "{needle}: {err}");
        }
    }

    #[test]
    fn a_door_triggered_by_proximity_is_one_event_timed_by_the_world() {
        let s = settings("[door_close]\ndoor = 1\nwithin_m = 2.5\nduration_s = 4.0\n");
        s.validate(Path::new("f.toml"), 2).unwrap();
        let plan = s.plan(30.0, &id(0));
        assert_eq!(plan.len(), 1);
        assert!(plan[0].span.start_s.is_infinite());
        assert!(plan[0].event.triggered_by_world());
        assert_eq!(plan[0].describe(), "door 1 closes for 4.00 s with the robot 2.5 m away");
    }
}
