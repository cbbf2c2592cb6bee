//! The `fitam` command line's library: the wiring between the simulator and the runtime
//! (drive logs from explorations, the FITAM far-field predictor, held-out scoring) and the
//! end-to-end demo, and the simulator driven through the perception node over iceoryx2.

pub mod demo;
pub mod hadsell;
pub mod learning;
pub mod simdrive;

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
