//! `egonav vm`: the visual memory of a recording at one instant, as an inspectable PNG.

use std::path::PathBuf;
use std::str::FromStr;

use anyhow::Context as _;
use egonav_recording::RecordingReader;
use egonav_vm::{DepthCleaning, FrameBuffer, KeyframePolicy, VisualMemory, VmConfig};

use egonav_viz::figures;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording directory.
    #[arg(long)]
    recording: PathBuf,
    /// Time of the present, seconds (recording clock): frames up to it are buffered and the VM is
    /// built in the egocentric frame of the rig at this instant.
    #[arg(long)]
    at: f64,
    /// Output PNG: RGB, range (colour-mapped) and semantic panels with a legend.
    #[arg(long)]
    out: PathBuf,
    /// Keyframes in the buffer.
    #[arg(long, default_value_t = FrameBuffer::PAPER_CAPACITY)]
    buffer: usize,
    /// Keyframe policy: `every`, `interval:SECONDS` or `travel:METRES[:RADIANS]`.
    #[arg(long, default_value = "every")]
    keyframes: Policy,
    /// Skip the Canny edge filter on depth.
    #[arg(long)]
    no_edge_filter: bool,
    /// Integer upscaling of the 360×180 panels in the PNG.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=8))]
    scale: u32,
}

/// A camera resolution, `WIDTHxHEIGHT`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Resolution {
    pub width: u32,
    pub height: u32,
}

impl FromStr for Resolution {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (w, h) =
            s.split_once('x').ok_or_else(|| format!("{s:?}: expected WIDTHxHEIGHT, e.g. 424x240"))?;
        let parse = |v: &str| v.parse::<u32>().ok().filter(|v| (8..=4096).contains(v));
        match (parse(w), parse(h)) {
            (Some(width), Some(height)) => Ok(Self { width, height }),
            _ => Err(format!("{s:?}: width and height must be integers in 8..=4096")),
        }
    }
}

impl std::fmt::Display for Resolution {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}", self.width, self.height)
    }
}

/// A keyframe policy as written on the command line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Policy(pub KeyframePolicy);

impl FromStr for Policy {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let mut parts = s.split(':');
        let kind = parts.next().unwrap_or_default();
        let nums: Vec<f64> = parts
            .map(|p| p.parse::<f64>().map_err(|_| format!("{s:?}: {p:?} is not a number")))
            .collect::<Result<_, _>>()?;
        let policy = match (kind, nums.as_slice()) {
            ("every", []) => KeyframePolicy::EveryFrame,
            ("interval", [seconds]) => KeyframePolicy::Interval { seconds: *seconds },
            ("travel", [metres]) => KeyframePolicy::Travel { metres: *metres as f32, radians: 0.35 },
            ("travel", [metres, radians]) => {
                KeyframePolicy::Travel { metres: *metres as f32, radians: *radians as f32 }
            }
            _ => return Err(format!("{s:?}: expected every, interval:SECONDS or travel:METRES[:RADIANS]")),
        };
        Ok(Self(policy))
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let rec = RecordingReader::open(&args.recording)?;
    let cleaning = DepthCleaning { edge_filter: !args.no_edge_filter, ..Default::default() };
    let present = rec.pose_at(args.at).with_context(|| {
        let span = rec.poses().span().map_or("no poses".into(), |(a, b)| format!("{a} s .. {b} s"));
        format!("--at {} s is outside the recording's pose table ({span})", args.at)
    })?;
    let last =
        rec.frame_index_at(args.at).with_context(|| format!("no frame at or before --at {} s", args.at))?;

    let buffer = egonav_data::buffer_up_to(&rec, last, args.buffer, args.keyframes.0, cleaning)?;
    let vm = VisualMemory::build(&buffer, &present, &VmConfig::default())?;
    let png = figures::vm_png(&vm, args.scale);
    figures::save_png_atomic(&png, &args.out)?;
    eprintln!(
        "VM at t = {} s from {} keyframes ({} points): {} of {} pixels observed -> {}",
        args.at,
        buffer.len(),
        buffer.point_count(),
        vm.observed_count(),
        egonav_vm::panorama::ROWS * egonav_vm::panorama::COLS,
        args.out.display()
    );
    Ok(())
}
