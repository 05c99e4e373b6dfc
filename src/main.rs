//! The `interreflect` command line (see [`cli`]).

mod cli;

fn main() {
    if let Err(error) = cli::run(<cli::Cli as clap::Parser>::parse()) {
        eprintln!("error: {error:#}");
        std::process::exit(1);
    }
}
