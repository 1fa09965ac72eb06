//! `egonav`: the command line of the EgoNav navigation stack and its test bench.
//!
//! This binary is the only place that wires the crates together, reads the environment and
//! touches the filesystem on the user's behalf. Each subcommand lives in its own module under
//! `commands/`, with its clap arguments beside its code.

// Printing results is this binary's job.
#![allow(clippy::print_stdout)]

mod commands;

/// mimalloc: the diffusion sampler allocates and frees multi-megabyte activations every step;
/// glibc returns them to the kernel and page-faults them back in (≈10% of sampling time).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use clap::Parser as _;

fn main() -> std::process::ExitCode {
    quiet_broken_pipe();
    no_transparent_huge_pages();
    default_candle_threads();
    default_rayon_threads();
    init_logging();
    let cli = commands::Cli::parse();
    match cli.run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// `egonav … | head`: once the reader has gone, `println!` fails with EPIPE and panics (Rust
/// ignores SIGPIPE). That is no error of ours: end quietly, with the status a shell gives a
/// process killed by SIGPIPE (128 + 13), and leave every other panic to the default hook.
fn quiet_broken_pipe() {
    const SIGPIPE_STATUS: i32 = 141;
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let message = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        if message.starts_with("failed printing to stdout") && message.contains("Broken pipe") {
            std::process::exit(SIGPIPE_STATUS);
        }
        default(info);
    }));
}

/// candle runs large element-wise ops on its own spin-waiting pool beside rayon's; on a 2-core
/// machine the two fight for the cores (most of a training step was spinning). Unless the user
/// chose otherwise, keep candle's element-wise ops inline; GEMMs and the model's fused kernels
/// still use rayon's pool. Must run before any candle op, while the process is single-threaded.
fn default_candle_threads() {
    set_env_default("CANDLE_NUM_THREADS", || "1".into());
}

/// candle sizes every GEMM's parallelism by `RAYON_NUM_THREADS` and, when it is unset, by the
/// physical core count, which `num_cpus` finds by reading and parsing `/proc/cpuinfo` again on
/// every matrix multiply: 7% of `bench sampler`'s time once the fused convolutions ran a GEMM per
/// chunk of samples. Unless the user chose otherwise it is set to what rayon's pool takes anyway
/// (`available_parallelism`): rayon's pool is unchanged and candle reads one variable instead
/// (where cores run two threads each, candle's GEMMs now split over the threads as the rest does).
/// Must run while the process is single-threaded.
fn default_rayon_threads() {
    set_env_default("RAYON_NUM_THREADS", || {
        std::thread::available_parallelism().map_or(1, std::num::NonZero::get).to_string()
    });
}

/// Sets the environment variable `name` to `value()` unless the user set it. Only for `main`'s
/// first lines, while the process is single-threaded.
#[allow(unsafe_code, reason = "set_var before any thread exists; the libraries read it later")]
fn set_env_default(name: &str, value: impl FnOnce() -> String) {
    if std::env::var_os(name).is_none() {
        // SAFETY: called first thing in `main`, before any other thread is spawned.
        unsafe { std::env::set_var(name, value()) };
    }
}

/// Where the kernel backs every anonymous mapping with transparent huge pages
/// (`/sys/kernel/mm/transparent_hugepage/enabled` = `always`, the default of many
/// distributions), each page the allocator hands back and takes again costs the zeroing of a whole
/// 2 MiB page: 82% of `egonav train vae`'s time on a small recording went to the kernel's
/// `clear_page_erms`. Turned off for this process unless `EGONAV_TRANSPARENT_HUGE_PAGES=1`.
/// Measured on the 2-core AVX-512 Xeon, dev build, loaded by two other runs, alternating:
/// `train vae --steps 2` 8.8 s → 3.4 s (system time 6.6 s → 0.7 s), `bench loop --seconds 10`
/// 1,850 → 1,510 ms per prediction. Lockstep results are unchanged (the same report, byte for
/// byte). A no-op where the kernel has no such switch.
fn no_transparent_huge_pages() {
    #[cfg(target_os = "linux")]
    if std::env::var_os("EGONAV_TRANSPARENT_HUGE_PAGES").is_none_or(|v| v != "1") {
        // Refused only by kernels before 3.15; then the pages stay as the system has them.
        let _ = rustix::thread::disable_transparent_huge_pages(true);
    }
}

/// `tracing` logs to stderr, filtered by `RUST_LOG` (`warn` when unset): `RUST_LOG=info` logs
/// every safe stop and resumption of the stack (target `egonav_stack`) and each episode's start,
/// interventions and end (`egonav_bench`, whose episode span names the episode in every line).
/// Colours only on a terminal.
///
/// The DDS library's own `log` records (which reach `tracing` through its log bridge) are held at
/// `error` unless `RUST_LOG` names `rustdds`: with unicast discovery it warns about every proxy
/// without a locator, some 30 lines of 1.3 KB a second while `egonav sim serve` waits for a
/// driver (2.4 MB a minute, measured), which buried our own lines and once filled a test's pipe.
fn init_logging() {
    use std::io::IsTerminal as _;
    let filter = log_filter(std::env::var("RUST_LOG").ok().as_deref());
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .try_init();
}

/// The filter for `RUST_LOG` (`warn` when unset or invalid), with `rustdds=error` added unless it
/// names `rustdds` itself.
fn log_filter(rust_log: Option<&str>) -> tracing_subscriber::EnvFilter {
    let wanted = rust_log.map(str::trim).filter(|s| !s.is_empty()).unwrap_or("warn");
    let directives =
        if wanted.contains("rustdds") { wanted.to_string() } else { format!("{wanted},rustdds=error") };
    tracing_subscriber::EnvFilter::try_new(&directives)
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,rustdds=error"))
}
