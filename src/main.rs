//! The `sta-tfm` command line: parse, run one command, report, exit with a
//! status that says what went wrong (`sta_tfm::cli::exit`).

use clap::Parser;
use sta_tfm::cli::{self, exit, Command};
use std::process::ExitCode;

// The CPU backend allocates a fresh buffer per op; glibc returns large blocks to
// the OS and every reuse then page-faults (38% of a forward pass in `perf`).
// mimalloc keeps them.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(
    name = "sta-tfm",
    version,
    about = "Calibration-free multi-view 3D human pose lifting (STA-TFM) on WGSL compute kernels",
    after_help = "Exit status: 0 done, 1 some checks or trials failed, 2 usage error, \
                  3 input or data error, 70 internal error."
)]
struct Cli {
    /// Show what the GPU drivers print while adapters are probed (hidden otherwise).
    #[arg(long, short, global = true)]
    verbose: bool,
    #[command(subcommand)]
    cmd: Command,
}

fn main() -> ExitCode {
    // Ctrl-C / SIGTERM: remove the unfinished output files before exiting.
    if let Err(e) = sta_tfm::io::atomic::cleanup_on_signal() {
        eprintln!("note: {e}");
    }
    let cli = Cli::parse();
    sta_tfm::gpu::set_verbose(cli.verbose);
    // A panic is an engine bug: its message is printed by the hook, the status says internal.
    let code = match std::panic::catch_unwind(|| cli.cmd.run()) {
        Ok(Ok(report)) => {
            for w in &report.warnings {
                eprintln!("warning: {w}");
            }
            print!("{}", report.text);
            if report.failed {
                exit::FAILED
            } else {
                exit::OK
            }
        }
        Ok(Err(e)) => {
            eprintln!("error: {e}");
            cli::exit_code(&e)
        }
        Err(_) => exit::INTERNAL,
    };
    ExitCode::from(code)
}
