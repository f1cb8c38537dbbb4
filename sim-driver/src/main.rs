//! `amod-sim`: the amod fleet simulator's command line.

mod cli;

use std::process::ExitCode;

fn main() -> ExitCode {
    cli::main()
}
