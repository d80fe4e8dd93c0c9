//! The `perch` command line (see [`cli`] for the subcommands and their contracts).
//!
//! Exit status: 0 on success, 1 on a runtime error (message on stderr), 2 on a usage error
//! (clap's own message), 130 when a signal stopped `perch train` (the run is saved and
//! the message names the `--resume` command).

mod cli;

use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches};

/// clap's error, and for an unknown subcommand (`perch experiment nope`) the known ones
/// of the command it was given to, which clap names only when one is similar.
fn usage_error(error: clap::Error) -> ! {
    if error.kind() == clap::error::ErrorKind::InvalidSubcommand {
        let mut command = cli::Cli::command();
        for word in std::env::args().skip(1) {
            match command.find_subcommand(&word) {
                Some(sub) => command = sub.clone(),
                None => break,
            }
        }
        let known: Vec<&str> = command.get_subcommands().map(|c| c.get_name()).collect();
        let _ = error.print();
        eprintln!(
            "known subcommands of `{}`: {}",
            command.get_name(),
            known.join(", ")
        );
        std::process::exit(error.exit_code());
    }
    error.exit()
}

fn main() -> ExitCode {
    let matches = cli::Cli::command()
        .try_get_matches()
        .unwrap_or_else(|e| usage_error(e));
    let args = cli::Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    match cli::run(args, &matches) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            let interrupted = matches!(
                error.downcast_ref::<perch_trainer::Error>(),
                Some(perch_trainer::Error::Interrupted { .. })
            );
            eprintln!(
                "perch: {}{error:#}",
                if interrupted { "" } else { "error: " }
            );
            // 128 + SIGINT, as a shell reports a program a Ctrl-C stopped.
            ExitCode::from(if interrupted { 130 } else { 1 })
        }
    }
}
