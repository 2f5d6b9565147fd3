//! `posefuse`: the command-line runner. The commands live in `src/cli/` (one file per
//! command); the library is the `posefuse` crate (src/lib.rs).

mod cli;

fn main() -> std::process::ExitCode {
    cli::main()
}
