//! `egonav sim serve SCENARIO`: the bench plays the G1 over DDS, on the topics and types of the
//! real robot, for `egonav drive` (or any DDS peer) to drive: it answers loco requests, publishes
//! `LowState`, odometry and frames in simulated time paced to the wall clock, and scores the run
//! as `egonav run` would.
//!
//! Time: the episode starts when the first loco request arrives (until then the robot stands and
//! its first state, pose and frame are repeated), so a driver that takes a while to start loses
//! nothing. Stamps are the wall-clock epoch of that start plus simulated time. A command holds
//! for its `duration` of simulated time from when it was sent, then the robot stops by itself, as
//! the G1's loco controller does; the world applies commands at its 20 Hz ticks, so the stop
//! lands on the first tick at or after the hold's end.

#![allow(clippy::print_stdout, reason = "a command's output is its job")]

use std::io::Write as _;
use std::net::{IpAddr, Ipv4Addr};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use egonav_bench::{EpisodeTiming, ServedEpisode};
use egonav_core::VelocityCommand;
use egonav_dds::codec::OverrideKey;
use egonav_dds::topics::{BENCH_DOMAIN, ROBOT_DOMAIN, Topics};
use egonav_dds::{Network, ServedRobot, epoch_now};
use egonav_stack::SensorEvent;

use super::run::{EpisodeArgs, print_episode};

#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    #[command(flatten)]
    episode: EpisodeArgs,
    /// DDS domain id (not the robot's 0).
    #[arg(long, default_value_t = BENCH_DOMAIN)]
    domain: u16,
    /// Local interface addresses to serve on (repeatable; default 127.0.0.1 only: the bench stays
    /// on this host).
    #[arg(long = "interface", value_name = "IP")]
    interfaces: Vec<IpAddr>,
    /// Give up when no loco request came within this long, s.
    #[arg(long, default_value_t = 60.0)]
    wait_s: f64,
    /// Append a JSON line per command received and per stop (simulated and wall time) to FILE.
    #[arg(long, value_name = "FILE")]
    log: Option<PathBuf>,
    /// Print one JSON object (the episode's result) instead of text.
    #[arg(long)]
    json: bool,
}

fn banner(domain: u16) {
    eprintln!("##########################################################################");
    eprintln!("##  egonav sim serve: THE BENCH IS PLAYING A G1 ON DDS DOMAIN {domain:<3}        ##");
    eprintln!("##  This is a simulated robot. Drive it with: egonav drive --robot g1    ##");
    eprintln!("##  --domain {domain:<3} (no real robot listens here unless one was put here). ##");
    eprintln!("##########################################################################");
}

struct Log(Option<std::io::BufWriter<std::fs::File>>);

impl Log {
    fn line(&mut self, value: serde_json::Value) -> anyhow::Result<()> {
        if let Some(w) = &mut self.0 {
            writeln!(w, "{value}")?;
            w.flush()?;
        }
        Ok(())
    }
}

fn publish(
    robot: &mut ServedRobot,
    events: &[SensorEvent],
    origin: f64,
    holding: bool,
    sim_t: f64,
) -> anyhow::Result<()> {
    robot.publish_state((sim_t * 1000.0).round() as u32, holding)?;
    for e in events {
        match e {
            SensorEvent::Pose(p) => robot.publish_pose(p, origin + p.t)?,
            SensorEvent::Frame(f) => robot.publish_frame(f, origin + f.stamp())?,
            // Carried by the remote's key in LowState.
            SensorEvent::OperatorOverride { .. } => {}
        }
    }
    Ok(())
}

/// How far before the tick that took it a command's hold may start, s (one tick).
const MAX_BACKDATE_S: f64 = 0.05;

pub fn run(args: ServeArgs) -> anyhow::Result<()> {
    if args.domain == ROBOT_DOMAIN {
        anyhow::bail!("--domain {ROBOT_DOMAIN} is the real robot's: the bench serves on any other domain");
    }
    let (scenario, id) = args.episode.load()?;
    let mut episode = ServedEpisode::new(&scenario, id)?;
    let interfaces = if args.interfaces.is_empty() {
        vec![IpAddr::V4(Ipv4Addr::LOCALHOST)]
    } else {
        args.interfaces.clone()
    };
    let network = Network { domain: args.domain, interfaces };
    let mut robot = ServedRobot::start(&network, Topics::default(), OverrideKey::default())?;
    let mut log = Log(match &args.log {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(p)
                .with_context(|| format!("{}", p.display()))?,
        )),
        None => None,
    });
    banner(args.domain);

    // Stand and repeat the first observation until a driver speaks.
    let first_events = episode.take_events();
    let waiting = Instant::now();
    let mut commands = loop {
        let commands = robot.take_commands()?;
        if !commands.is_empty() {
            break commands;
        }
        if waiting.elapsed().as_secs_f64() > args.wait_s {
            anyhow::bail!("no loco request on DDS domain {} within {} s", args.domain, args.wait_s);
        }
        publish(&mut robot, &first_events, epoch_now(), false, 0.0)?;
        std::thread::sleep(Duration::from_millis(200));
    };
    let origin = epoch_now();
    let wall = Instant::now();
    eprintln!("egonav sim serve: a driver is here; the episode starts ({} s)", scenario.duration_s);
    publish(&mut robot, &first_events, origin, false, 0.0)?;

    let (mut current, mut expires_at, mut stopped) = (VelocityCommand::STOP, 0.0, true);
    let mut max_lag_s: f64 = 0.0;
    while episode.time() < scenario.duration_s - 1e-9 {
        let sim_t = episode.time();
        // Pace: the world's tick at sim_t happens at wall origin + sim_t.
        let lag = epoch_now() - (origin + sim_t);
        if lag < 0.0 {
            std::thread::sleep(Duration::from_secs_f64(-lag));
        }
        max_lag_s = max_lag_s.max(lag);
        commands.extend(robot.take_commands()?);
        for c in commands.drain(..) {
            // The hold counts from when the command was sent (its DDS source timestamp), not
            // from the tick that took it, so the robot stops at most one tick after
            // `duration_s` past the send; never later than taken, never more than
            // `MAX_BACKDATE_S` earlier (a sender's clock may be off).
            let sent_s = c.sent.map_or(sim_t, |s| (s - origin).clamp(sim_t - MAX_BACKDATE_S, sim_t));
            log.line(serde_json::json!({
                "event": "command", "id": c.id, "sim_s": sim_t, "sent_s": sent_s, "wall_s": epoch_now(),
                "vx": c.command.vx, "vy": c.command.vy, "wz": c.command.wz, "duration_s": c.duration_s,
            }))?;
            current = c.command;
            expires_at = sent_s + c.duration_s;
        }
        let in_force = if sim_t < expires_at - 1e-9 { current } else { VelocityCommand::STOP };
        let is_stop = in_force == VelocityCommand::STOP;
        if is_stop && !stopped {
            log.line(serde_json::json!({"event": "stop", "sim_s": sim_t, "wall_s": epoch_now()}))?;
        }
        stopped = is_stop;
        episode.step(in_force)?;
        let events = episode.take_events();
        publish(&mut robot, &events, origin, episode.operator_holding(), episode.time())?;
    }
    log.line(serde_json::json!({"event": "end", "sim_s": episode.time(), "wall_s": epoch_now()}))?;
    let stats = robot.stats();
    eprintln!(
        "egonav sim serve: {} commands, {} refused, {} undecodable; published {} states, {} poses, {} \
         frames; the world lagged the wall clock by up to {:.3} s",
        stats.commands, stats.refused, stats.undecodable, stats.states, stats.poses, stats.frames, max_lag_s
    );
    let result = episode.finish("remote (DDS)");
    let timing = EpisodeTiming {
        wall_s: wall.elapsed().as_secs_f64(),
        predictor_s: 0.0,
        sim_s: result.score.duration_s,
        predictions: 0,
        ..EpisodeTiming::default()
    };
    print_episode(&result, &timing, args.json)
}
