//! The `fitam` command line's library: the [`experiment`] that wires the simulator, the
//! runtime and the learning crate together, and the command line's progress bars.

#![deny(missing_docs)]

pub mod experiment;

use indicatif::{ProgressBar, ProgressStyle};

/// A progress bar in the command line's style.
pub fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{msg:>12} [{bar:40}] {pos}/{len} ({elapsed}, eta {eta})")
            .expect("static template")
            .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}
