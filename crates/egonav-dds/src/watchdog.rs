//! The one writer of loco commands: a thread that publishes what the loop sends and commands zero
//! velocity when the loop stalls, when the loop's side hangs up (exit, or a panic unwinding
//! through the [`DdsRobot`](crate::DdsRobot) that owns it) and when it is stopped.
//!
//! A process killed outright (SIGKILL, power) cannot send anything: then the robot stops because
//! every command carries a short duration ([`WatchdogConfig::command_duration_s`]), after which
//! the loco controller stops by itself.

use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use egonav_core::VelocityCommand;
use rustdds::DomainParticipant;

use crate::codec::velocity_request;
use crate::idl::unitree_api::Request;
use crate::topics::command_qos;
use crate::transport::{Writer, write, writer};
use crate::{DdsError, Result};

/// Watchdog settings. Plain data; one `Default`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WatchdogConfig {
    /// The `duration` of every `SET_VELOCITY`: the robot stops by itself this long after the last
    /// command, s (`0.15`: three control periods at 20 Hz, so one late tick does not stop the
    /// robot, and a dead stack stops it within 0.2 s).
    pub command_duration_s: f64,
    /// The loop has stalled when it sent nothing for this long; the watchdog then commands zero,
    /// s (`0.12`).
    pub stall_after_s: f64,
    /// While stalled, zero is repeated this often, s (`0.1`).
    pub repeat_stop_every_s: f64,
}

impl Default for WatchdogConfig {
    fn default() -> Self {
        Self { command_duration_s: 0.15, stall_after_s: 0.12, repeat_stop_every_s: 0.1 }
    }
}

/// What the watchdog did, returned when it ends.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WatchdogReport {
    /// Commands published for the loop.
    pub commands: u64,
    /// Stalls detected (each publishes zero at once, then every `repeat_stop_every_s`).
    pub stalls: u64,
    /// Zero commands the watchdog published by itself (stalls and the final stop).
    pub stops: u64,
    /// Writes that failed.
    pub write_errors: u64,
}

/// The watchdog thread and the channel to it.
#[derive(Debug)]
pub struct Watchdog {
    tx: Option<Sender<VelocityCommand>>,
    handle: Option<JoinHandle<WatchdogReport>>,
}

struct State {
    writer: Writer<Request>,
    topic: String,
    next_id: i64,
    config: WatchdogConfig,
    report: WatchdogReport,
}

impl State {
    fn publish(&mut self, command: VelocityCommand) {
        self.next_id += 1;
        let sent = velocity_request(self.next_id, command, self.config.command_duration_s)
            .and_then(|r| write(&self.writer, r, &self.topic));
        if let Err(e) = sent {
            self.report.write_errors += 1;
            tracing::warn!(error = %e, "loco command not sent");
        }
    }
}

fn run(rx: &Receiver<VelocityCommand>, mut state: State) -> WatchdogReport {
    let config = state.config;
    let mut last = Instant::now();
    let mut stalled_at: Option<Instant> = None;
    loop {
        let wait = if stalled_at.is_some() { config.repeat_stop_every_s } else { config.stall_after_s };
        match rx.recv_timeout(Duration::from_secs_f64(wait.max(0.001))) {
            Ok(command) => {
                if let Some(t) = stalled_at.take() {
                    tracing::info!(stalled_s = t.elapsed().as_secs_f64(), "the loop is back");
                }
                let command = if command.is_finite() { command } else { VelocityCommand::STOP };
                state.publish(command);
                state.report.commands += 1;
                last = Instant::now();
            }
            Err(RecvTimeoutError::Timeout) => {
                if stalled_at.is_none() && last.elapsed().as_secs_f64() >= config.stall_after_s {
                    tracing::warn!(
                        silent_s = last.elapsed().as_secs_f64(),
                        "the loop stalled: commanding zero"
                    );
                    state.report.stalls += 1;
                    stalled_at = Some(Instant::now());
                }
                if stalled_at.is_some() {
                    state.publish(VelocityCommand::STOP);
                    state.report.stops += 1;
                }
            }
            Err(RecvTimeoutError::Disconnected) => {
                state.publish(VelocityCommand::STOP);
                state.report.stops += 1;
                // Give the reliable writer a moment to deliver (and resend) the last stop.
                std::thread::sleep(Duration::from_millis(50));
                return state.report;
            }
        }
    }
}

impl Watchdog {
    /// Starts the watchdog, publishing on `topic` of `participant`.
    pub fn start(participant: &DomainParticipant, topic: &str, config: WatchdogConfig) -> Result<Self> {
        let writer = writer::<Request>(participant, topic, Request::TYPE_NAME, &command_qos())?;
        let (tx, rx) = std::sync::mpsc::channel();
        // Identities unique per client and run (Unitree's clients use a time-based id too).
        let next_id = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() as i64);
        let state =
            State { writer, topic: topic.to_string(), next_id, config, report: WatchdogReport::default() };
        let handle = std::thread::Builder::new()
            .name("egonav-watchdog".into())
            .spawn(move || run(&rx, state))
            .map_err(|e| DdsError::Dds(format!("watchdog thread: {e}")))?;
        Ok(Self { tx: Some(tx), handle: Some(handle) })
    }

    /// Hands the loop's command to the watchdog, which publishes it at once.
    pub fn send(&self, command: VelocityCommand) -> Result<()> {
        self.tx
            .as_ref()
            .and_then(|tx| tx.send(command).ok())
            .ok_or_else(|| DdsError::Dds("the watchdog has ended".into()))
    }

    /// Commands zero, ends the thread and returns what it did.
    pub fn stop(mut self) -> WatchdogReport {
        self.finish()
    }

    fn finish(&mut self) -> WatchdogReport {
        drop(self.tx.take());
        self.handle.take().and_then(|h| h.join().ok()).unwrap_or_default()
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        if self.handle.is_some() {
            let report = self.finish();
            tracing::info!(?report, "watchdog ended");
        }
    }
}
