//! The `perch` command line (see [`cli`] for the subcommands and their contracts).
//!
//! Exit status: 0 on success, 1 on a runtime error (message on stderr), 2 on a usage error
//! (clap's own message).

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = cli::Cli::parse();
    match cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("perch: error: {error:#}");
            ExitCode::FAILURE
        }
    }
}
