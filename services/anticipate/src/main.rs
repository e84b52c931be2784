//! `anticipate`: parses the command line and turns errors into exit codes.

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = anticipate::Cli::parse();
    if cli.command.is_report() {
        // SAFETY: at the start of main, before any thread: restores the
        // default action of SIGPIPE, which Rust's runtime set to ignore.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
    match anticipate::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("anticipate: {:#}", e.error);
            ExitCode::from(e.code)
        }
    }
}
