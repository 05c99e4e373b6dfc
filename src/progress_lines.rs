//! Progress for a standard error that is no terminal: a cluster job's log, a pipe, a CI
//! run. indicatif hides its bars there, so a long run would say nothing for hours; these
//! print a plain line now and then instead.

use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use indicatif::ProgressBar;

/// How often a run whose standard error is no terminal says how far it is.
pub const EVERY: Duration = Duration::from_secs(30);

fn stderr_is_terminal() -> bool {
    use std::io::IsTerminal;
    std::io::stderr().is_terminal()
}

/// A line now and then, printed by the caller's own ticks (for loops that already report
/// often, such as a solver's steps or a movie's frames).
pub struct PipedProgress {
    /// When the last line was printed (or the run started); `None` on a terminal.
    last: Option<Mutex<Instant>>,
}

impl PipedProgress {
    /// Prints nothing where standard error is a terminal (the bar shows it there).
    pub fn new() -> Self {
        Self {
            last: (!stderr_is_terminal()).then(|| Mutex::new(Instant::now())),
        }
    }

    /// Prints `line()` if [`EVERY`] has passed since the last line.
    pub fn tick(&self, line: impl FnOnce() -> String) {
        let Some(last) = &self.last else {
            return;
        };
        let mut last = last.lock().unwrap_or_else(|e| e.into_inner());
        if last.elapsed() >= EVERY {
            *last = Instant::now();
            eprintln!("{}", line());
        }
    }
}

impl Default for PipedProgress {
    fn default() -> Self {
        Self::new()
    }
}

/// Prints a bar's message and position every [`EVERY`] from a thread of its own, while
/// it lives, where standard error is no terminal: for runs whose steps take minutes each
/// (a reproduction's form factors, a placement's rounds, a study's points).
pub struct BarLines {
    stop: Arc<(Mutex<bool>, Condvar)>,
    worker: Option<JoinHandle<()>>,
}

impl BarLines {
    /// Starts the lines for `bar` (a clone of it: bars share their state).
    pub fn new(bar: &ProgressBar) -> Self {
        Self::every(bar, EVERY, !stderr_is_terminal())
    }

    fn every(bar: &ProgressBar, period: Duration, enabled: bool) -> Self {
        let stop = Arc::new((Mutex::new(false), Condvar::new()));
        let worker = enabled.then(|| {
            let (bar, stop) = (bar.clone(), stop.clone());
            std::thread::spawn(move || {
                let (stopped, signal) = &*stop;
                let mut stopped = stopped.lock().unwrap_or_else(|e| e.into_inner());
                // Checked before every wait: the drop may have come before this thread ran.
                while !*stopped {
                    let (guard, wait) = signal
                        .wait_timeout(stopped, period)
                        .unwrap_or_else(|e| e.into_inner());
                    stopped = guard;
                    if !*stopped && wait.timed_out() {
                        eprintln!("{}", line(&bar));
                    }
                }
            })
        });
        Self { stop, worker }
    }
}

impl Drop for BarLines {
    fn drop(&mut self) {
        let (stopped, signal) = &*self.stop;
        *stopped.lock().unwrap_or_else(|e| e.into_inner()) = true;
        signal.notify_all();
        if let Some(worker) = self.worker.take() {
            let _ = worker.join();
        }
    }
}

/// `message: position of length (elapsed so far)`.
fn line(bar: &ProgressBar) -> String {
    let message = bar.message();
    let done = match bar.length() {
        Some(length) => format!("{} of {length}", bar.position()),
        None => bar.position().to_string(),
    };
    let elapsed = bar.elapsed().as_secs();
    if message.is_empty() {
        format!("{done} ({elapsed} s so far)")
    } else {
        format!("{message}: {done} ({elapsed} s so far)")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_names_the_step_and_how_far_the_bar_is() {
        let bar = ProgressBar::hidden();
        bar.set_length(12);
        bar.set_position(5);
        bar.set_message("corner: camera proposed");
        assert!(line(&bar).starts_with("corner: camera proposed: 5 of 12 ("));
    }

    #[test]
    fn dropping_the_lines_wakes_their_thread() {
        let bar = ProgressBar::hidden();
        // The worker waits an hour between lines: the drop returns only if it is woken.
        let lines = BarLines::every(&bar, Duration::from_secs(3600), true);
        assert!(lines.worker.is_some());
        drop(lines);
    }
}
