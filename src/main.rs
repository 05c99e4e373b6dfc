//! The `interreflect` command line (see [`cli`]).

mod cli;

fn main() {
    // Rust ignores SIGPIPE, so a closed pipe makes `println!` panic; the default signal
    // ends the program quietly instead, as `check | head` expects of a command-line tool.
    #[cfg(unix)]
    // SAFETY: called first, before any other thread exists; SIG_DFL is a valid handler.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    if let Err(error) = cli::run(<cli::Cli as clap::Parser>::parse()) {
        eprintln!("error: {error:#}");
        std::process::exit(1);
    }
}
