//! SIGINT and SIGTERM: the staging files of this process's output folders
//! are removed (a commit that is renaming finishes first), then the process
//! exits with 128 + the signal (130, 143), as shells report it.

use signal_hook::consts::{SIGINT, SIGTERM};
use signal_hook::iterator::Signals;

/// Starts the thread that waits for the signals; without it they kill at once.
pub fn install() {
    let Ok(mut signals) = Signals::new([SIGINT, SIGTERM]) else { return };
    std::thread::spawn(move || {
        if let Some(signal) = signals.forever().next() {
            engrave::report::abandon_staging();
            std::process::exit(128 + signal);
        }
    });
}
