//! `egonav drive --robot g1`: the stack on a robot over DDS (the G1's loco API, its `LowState`,
//! camera frames and odometry as ROS 2 messages), with the watchdog. The real robot's domain
//! needs `--i-am-supervising-a-real-robot`; the bench's (`egonav sim serve`) does not.

use std::net::IpAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Context as _, bail};
use egonav_dds::codec::OverrideKey;
use egonav_dds::topics::{BENCH_DOMAIN, ROBOT_DOMAIN, Topics};
use egonav_dds::{DdsRobot, DriveConfig, Network, TimeBase, WallClock, WatchdogConfig};
use egonav_stack::{
    ConstantVelocity, KeyframeChoice, LatencyModel, PlanTiming, Predictor, PredictorKind, Stack, StackConfig,
    StackError, free_space_carving, keyframe_policy,
};
use serde::Deserialize;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RobotKind {
    /// The Unitree G1 with the chest rig of robots/g1/rig.toml.
    G1,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Which robot.
    #[arg(long, value_enum)]
    robot: RobotKind,
    /// Settings (TOML; every key optional, unknown keys refused): [stack] predictor, model, seed,
    /// latency_s, plan_stale_after_s; [watchdog] command_duration_s, stall_after_s; [sensors] max_age_s,
    /// lost_after_s, give_up_after_s, override_key_bit; [topics] every topic name.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// DDS domain id (0: the robot's; `egonav sim serve` uses 42).
    #[arg(long, default_value_t = ROBOT_DOMAIN)]
    domain: u16,
    /// Use only this local interface address (repeatable; default every interface). With
    /// 127.0.0.1 nothing leaves the host.
    #[arg(long = "interface", value_name = "IP")]
    interfaces: Vec<IpAddr>,
    /// Required on any domain but the bench's: you are watching a real robot, with its remote in
    /// hand, ready to take over.
    #[arg(long)]
    i_am_supervising_a_real_robot: bool,
    /// Stop after this many seconds (default: until SIGINT or SIGTERM).
    #[arg(long, value_name = "S")]
    duration_s: Option<f64>,
}

/// The config file. Every key optional.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileConfig {
    #[serde(default)]
    stack: StackFile,
    #[serde(default)]
    watchdog: WatchdogFile,
    #[serde(default)]
    sensors: SensorsFile,
    #[serde(default)]
    topics: Topics,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct StackFile {
    /// `"model"` (default) or `"constant-velocity"`.
    #[serde(default)]
    predictor: PredictorKind,
    /// The model directory (default `models/default` or `EGONAV_MODEL`).
    model: Option<PathBuf>,
    /// The predictor's seed (default 0).
    seed: Option<u64>,
    /// A fixed plan latency, s (default: the measured compute time, as on hardware).
    latency_s: Option<f64>,
    /// A plan older than this is not followed, s (default 1.5; predictions are replaced at about
    /// twice their latency, so raise it for a slower computer, with care).
    plan_stale_after_s: Option<f64>,
    /// Keyframes the visual memory is built from (default 32, the paper's rolling buffer).
    buffer_capacity: Option<usize>,
    /// `"by-place"` (default: a keyframe once the rig moved `keyframe_travel_m`, 0.3 m, or turned
    /// `keyframe_turn_rad`, 0.35 rad) or `"every"` (each frame, the paper's buffer; at the D455's
    /// 30 Hz, 32 frames remember about a second).
    keyframes: Option<KeyframeChoice>,
    /// With `"by-place"`: the travel that makes a keyframe, m.
    keyframe_travel_m: Option<f32>,
    /// With `"by-place"`: the turn that makes a keyframe, rad.
    keyframe_turn_rad: Option<f32>,
    /// Whether the newest frame carves free space in the visual memory (default false: the
    /// paper's panorama of the keyframes alone).
    carve_free_space: Option<bool>,
    /// `[stack.rhc]`: the controller.
    #[serde(default)]
    rhc: RhcFile,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RhcFile {
    /// Drive with the paper's controller (`RhcParams::paper`: the 16 cm ball query, standing when
    /// nothing is free, no guard) instead of the shipped one (default false).
    paper: Option<bool>,
    /// Future steps of each candidate checked for collisions (default 60, 3 s; 100 with
    /// `paper`): at least as long as a plan is followed, `plan_stale_after_s` + 0.6 s.
    collision_steps: Option<usize>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct WatchdogFile {
    command_duration_s: Option<f64>,
    stall_after_s: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct SensorsFile {
    max_age_s: Option<f64>,
    lost_after_s: Option<f64>,
    give_up_after_s: Option<f64>,
    override_key_bit: Option<u8>,
}

fn read_config(path: &Path) -> anyhow::Result<FileConfig> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
    let de = toml::Deserializer::parse(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    serde_path_to_error::deserialize(de)
        .map_err(|e| anyhow::anyhow!("{}: {}: {}", path.display(), e.path(), e.inner()))
}

fn positive(path: &str, field: &str, v: Option<f64>, max: Option<f64>) -> anyhow::Result<Option<f64>> {
    if let Some(v) = v
        && !(v.is_finite() && v > 0.0 && max.is_none_or(|m| v <= m))
    {
        let range = max.map_or_else(|| "> 0".to_string(), |m| format!("in (0, {m}]"));
        bail!("{path}: {field} = {v}: expected a number {range}");
    }
    Ok(v)
}

/// The longest `command_duration_s` accepted: a dead stack must stop the robot within 0.2 s.
const MAX_COMMAND_DURATION_S: f64 = 0.2;

/// A drive file, checked: the file as read, the robot interface's settings and the stack's
/// configuration (validated once, here).
fn settings(path: Option<&Path>) -> anyhow::Result<(FileConfig, DriveConfig, StackConfig)> {
    let file = match path {
        Some(p) => read_config(p)?,
        None => FileConfig::default(),
    };
    let name = path.map_or_else(|| "defaults".to_string(), |p| p.display().to_string());
    let mut c = DriveConfig { topics: file.topics.clone(), ..DriveConfig::default() };
    let w = &file.watchdog;
    let mut watchdog = WatchdogConfig::default();
    if let Some(v) =
        positive(&name, "watchdog.command_duration_s", w.command_duration_s, Some(MAX_COMMAND_DURATION_S))?
    {
        watchdog.command_duration_s = v;
    }
    if let Some(v) = positive(&name, "watchdog.stall_after_s", w.stall_after_s, Some(1.0))? {
        watchdog.stall_after_s = v;
    }
    c.watchdog = watchdog;
    let s = &file.sensors;
    if let Some(v) = positive(&name, "sensors.max_age_s", s.max_age_s, None)? {
        c.max_age_s = v;
    }
    if let Some(v) = positive(&name, "sensors.lost_after_s", s.lost_after_s, None)? {
        c.lost_after_s = v;
    }
    c.give_up_after_s = positive(&name, "sensors.give_up_after_s", s.give_up_after_s, None)?;
    if let Some(bit) = s.override_key_bit {
        if bit >= 16 {
            bail!("{name}: sensors.override_key_bit = {bit}: expected a key bit 0–15");
        }
        c.override_key = OverrideKey { bit };
    }
    positive(&name, "stack.latency_s", file.stack.latency_s, None)?;
    let stack = stack_config(&file.stack)
        .and_then(|s| s.validate().map(|()| s))
        .map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    Ok((file, c, stack))
}

/// The stack's configuration from the file's `[stack]` (checked by `StackConfig::validate`,
/// with the limits the bench's scenarios have too; the keyframe keys mapped by the one function
/// the bench's scenarios use as well).
fn stack_config(stack: &StackFile) -> Result<StackConfig, StackError> {
    let mut c = StackConfig::default();
    if stack.rhc.paper == Some(true) {
        c.rhc = egonav_rhc::RhcParams::paper();
    }
    if let Some(n) = stack.rhc.collision_steps {
        c.rhc.collision_steps = n;
    }
    if let Some(s) = stack.plan_stale_after_s {
        c.plan_stale_after_s = s;
    }
    if let Some(n) = stack.buffer_capacity {
        c.buffer_capacity = n;
    }
    c.keyframes =
        keyframe_policy(c.keyframes, stack.keyframes, stack.keyframe_travel_m, stack.keyframe_turn_rad)?;
    c.vm = free_space_carving(c.vm, stack.carve_free_space);
    Ok(c)
}

fn predictor(stack: &StackFile) -> anyhow::Result<Box<dyn Predictor + Send>> {
    let seed = stack.seed.unwrap_or(0);
    if stack.predictor == PredictorKind::ConstantVelocity {
        return Ok(Box::new(ConstantVelocity::new(seed)));
    }
    let dir = stack.model.clone().unwrap_or_else(super::predictors::default_model_dir);
    let p = egonav_policy::load_predictor(&dir, &egonav_policy::PredictorOverrides::default(), seed)
        .with_context(|| format!("the model in {}", dir.display()))?;
    Ok(Box::new(p))
}

fn banner(domain: u16, real: bool) {
    if real {
        eprintln!("========================================================================");
        eprintln!("  egonav drive: COMMANDING A REAL ROBOT on DDS domain {domain}.");
        eprintln!("  Keep the remote in hand. SIGINT/SIGTERM stops it; so does killing this.");
        eprintln!("========================================================================");
    } else {
        eprintln!("egonav drive: commanding the bench's robot on DDS domain {domain}");
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let RobotKind::G1 = args.robot;
    let real = args.domain != BENCH_DOMAIN;
    if real && !args.i_am_supervising_a_real_robot {
        bail!(
            "DDS domain {} is a real robot's: egonav drive commands it only with \
             --i-am-supervising-a-real-robot (the bench, egonav sim serve, is on domain {BENCH_DOMAIN})",
            args.domain
        );
    }
    let (file, config, stack_config) = settings(args.config.as_deref())?;
    if let Some(d) = args.duration_s
        && !(d.is_finite() && d > 0.0)
    {
        bail!("--duration-s {d}: expected a positive number of seconds");
    }
    let rig = egonav_robot::SensorRig::g1().context("the G1's rig (robots/g1/rig.toml)")?;
    let mount = rig.camera_mount;
    let timing: Box<dyn PlanTiming> = match file.stack.latency_s {
        Some(seconds) => Box::new(LatencyModel::Fixed { seconds }),
        None => Box::new(LatencyModel::Measured),
    };
    // On the robot the loop must not wait for a prediction: the watchdog would stop the robot.
    let mut stack = Stack::concurrent(stack_config, mount, predictor(&file.stack)?, timing)?;

    let stop = Arc::new(AtomicBool::new(false));
    // The first SIGINT/SIGTERM ends the loop (then the watchdog's last zero); a second one, while
    // the flag is already set (a loop stuck in a tick), exits at once: the robot then stops by
    // itself when the last command's duration runs out.
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register_conditional_shutdown(signal, 130, stop.clone())
            .context("installing the signal handler")?;
        signal_hook::flag::register(signal, stop.clone()).context("installing the signal handler")?;
    }
    banner(args.domain, real);
    let network = Network { domain: args.domain, interfaces: args.interfaces.clone() };
    let time = TimeBase::now();
    let mut robot = DdsRobot::connect(&network, config, mount, time)?;
    let mut clock = WallClock::new(time, stop.clone());
    let until = args.duration_s.map_or(f64::INFINITY, |d| time.now_local() + d);
    let (mut ticks_moving, mut stops) = (0u64, std::collections::BTreeMap::<String, u64>::new());
    // Observation to delivery of every batch, s: compute time plus up to a tick of polling.
    let mut latencies = Vec::new();
    // Each tick's own time (polling the sensors, the tick, sending the command), s: the loop's
    // budget is one control period.
    let mut tick_times = Vec::new();
    let outcome = egonav_stack::run(&mut stack, &mut robot, &mut clock, until, &mut |now, tick, _| {
        tick_times.push(time.now_local() - now);
        if let Some(observed_at) = tick.delivered_batch {
            latencies.push(now - observed_at);
        }
        if let Some(cause) = &tick.stop {
            *stops.entry(cause.name().to_string()).or_default() += 1;
        } else {
            ticks_moving += 1;
        }
    });
    drop(stack);
    // The watchdog's last act is a zero command, whatever ended the loop.
    let (report, stats) = robot.shutdown();
    let stops: Vec<String> = stops.iter().map(|(k, v)| format!("{k} {v}")).collect();
    let latency = median_max(&mut latencies)
        .map_or_else(|| "none".to_string(), |(median, max)| format!("median {median:.3} s, max {max:.3} s"));
    let period = 1.0 / stack_config.control_hz;
    let overruns = tick_times.iter().filter(|t| **t > period).count();
    let ticks = median_max(&mut tick_times).map_or_else(
        || "none".to_string(),
        |(median, max)| {
            format!(
                "median {:.1} ms, max {:.1} ms, {overruns} over the {:.0} ms period",
                median * 1e3,
                max * 1e3,
                period * 1e3
            )
        },
    );
    eprintln!(
        "egonav drive: {} commands ({} moving), stops {}; {} predictions delivered (latency {latency}); \
         ticks {ticks}; watchdog: {} stalls, {} zero commands; \
         frames {} (stale {}, out of order {}, incomplete {}, bad {}), poses {} (stale {}, out of \
         order {}, bad {}), states {}, connection lost {} / back {} ({} resubscriptions), robot refusals {}",
        report.commands,
        ticks_moving,
        if stops.is_empty() { "none".to_string() } else { stops.join(", ") },
        latencies.len(),
        report.stalls,
        report.stops,
        stats.frames,
        stats.frames_stale,
        stats.frames_out_of_order,
        stats.frames_incomplete,
        stats.frames_bad,
        stats.poses,
        stats.poses_stale,
        stats.poses_out_of_order,
        stats.poses_bad,
        stats.states,
        stats.connection_losses,
        stats.reconnections,
        stats.retries,
        stats.command_errors,
    );
    match outcome {
        Ok(_) => Ok(()),
        Err(egonav_stack::StackError::Robot(egonav_stack::RobotError::Stopped)) => {
            eprintln!("egonav drive: stopped by a signal; zero velocity sent");
            Ok(())
        }
        Err(e) => Err(e.into()),
    }
}

/// The median and the maximum of `values` (sorted in place), if there are any.
fn median_max(values: &mut [f64]) -> Option<(f64, f64)> {
    values.sort_by(f64::total_cmp);
    Some((*values.get(values.len() / 2)?, *values.last()?))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Writes `text` as `drive.toml` in `dir`.
    fn drive_file(dir: &tempfile::TempDir, text: &str) -> std::path::PathBuf {
        let p = dir.path().join("drive.toml");
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn config_files_are_checked_naming_file_field_and_value() {
        let dir = tempfile::tempdir().unwrap();
        let write = |text: &str| drive_file(&dir, text);
        let p = write("[watchdog]\ncommand_duration_s = 0.5\n");
        let e = settings(Some(&p)).unwrap_err().to_string();
        assert!(e.contains("drive.toml") && e.contains("watchdog.command_duration_s = 0.5"), "{e}");
        let p = write("[sensors]\nmax_age = 1\n");
        let e = settings(Some(&p)).unwrap_err().to_string();
        assert!(e.contains("drive.toml") && e.contains("max_age"), "{e}");
        let p = write("[stack]\npredictor = \"magic\"\n");
        let e = settings(Some(&p)).unwrap_err().to_string();
        assert!(e.contains("stack.predictor") && e.contains("unknown variant `magic`"), "{e}");
        let p = write("[stack]\nplan_stale_after_s = 6\n");
        let e = settings(Some(&p)).unwrap_err().to_string();
        assert!(e.contains("stack.plan_stale_after_s = 6: expected seconds in (0, 4]"), "{e}");
        // A plan followed 3.5 s needs a horizon past the shipped 3 s: the key the check names
        // is the drive file's to set.
        let p = write("[stack]\nplan_stale_after_s = 3.5\n");
        let e = settings(Some(&p)).unwrap_err().to_string();
        assert!(e.contains("drive.toml") && e.contains("stack.rhc.collision_steps = 60"), "{e}");
        let p = write("[stack]\nplan_stale_after_s = 3.5\n[stack.rhc]\ncollision_steps = 100\n");
        assert_eq!(settings(Some(&p)).unwrap().2.rhc.collision_steps, 100);
        let p = write("[topics]\nodometry = \"rt/odom2\"\n[sensors]\noverride_key_bit = 9\n");
        let (_, c, _) = settings(Some(&p)).unwrap();
        assert_eq!(c.topics.odometry, "rt/odom2");
        assert_eq!(c.topics.low_state, "rt/lowstate", "unnamed topics keep their defaults");
        assert_eq!(c.override_key.bit, 9);
    }

    /// The keyframe keys are those of a scenario's `[stack]`, mapped and checked alike.
    #[test]
    fn the_keyframes_are_a_choice_of_the_drive_file() {
        use egonav_vm::KeyframePolicy;
        let dir = tempfile::tempdir().unwrap();
        let config = |text: &str| settings(Some(&drive_file(&dir, text))).map(|(_, _, stack)| stack);
        assert_eq!(config("").unwrap().keyframes, StackConfig::default().keyframes);
        let c = config("[stack]\nkeyframes = \"every\"\nbuffer_capacity = 48\n").unwrap();
        assert_eq!((c.keyframes, c.buffer_capacity), (KeyframePolicy::EveryFrame, 48));
        assert_eq!(config("").unwrap().vm.carving, None);
        assert_eq!(
            config("[stack]\ncarve_free_space = true\n").unwrap().vm.carving,
            Some(egonav_vm::Carving::DEFAULT)
        );
        let c = config("[stack]\nkeyframe_travel_m = 0.5\n").unwrap();
        assert_eq!(
            c.keyframes,
            KeyframePolicy::Travel { metres: 0.5, radians: egonav_stack::KEYFRAME_TURN_RAD }
        );
        for (text, expected) in [
            ("[stack]\nbuffer_capacity = 129\n", "stack.buffer_capacity = 129: expected 1 to 128 keyframes"),
            ("[stack]\nkeyframes = \"every\"\nkeyframe_travel_m = 0.2\n", "stack.keyframe_travel_m = 0.2"),
            ("[stack]\nkeyframe_turn_rad = -1\n", "stack.keyframes"),
            ("[stack]\nkeyframes = \"sometimes\"\n", "unknown variant `sometimes`"),
        ] {
            let e = config(text).unwrap_err().to_string();
            assert!(e.contains("drive.toml") && e.contains(expected), "{text}: {e}");
        }
    }
}
