//! `anticipate`: parses the command line and turns errors into exit codes.

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = anticipate::Cli::parse();
    match anticipate::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("anticipate: {:#}", e.error);
            ExitCode::from(e.code)
        }
    }
}
