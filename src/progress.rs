//! Progress display on stderr: spinners for long steps, hidden when quiet or not on a terminal.

use std::time::Duration;

use indicatif::{ProgressBar, ProgressStyle};

/// The user interface of a run: whether progress is shown.
pub struct Ui {
    quiet: bool,
}

impl Ui {
    /// `quiet` hides every progress display.
    pub fn new(quiet: bool) -> Self {
        Ui { quiet }
    }

    /// True with `-q`: a command prints no summary on stdout either.
    pub fn is_quiet(&self) -> bool {
        self.quiet
    }

    /// A spinner for a step of unknown length; call `finish_and_clear` when done. indicatif
    /// draws nothing when stderr is not a terminal, so logs and CI output stay clean.
    pub fn step(&self, message: &str) -> ProgressBar {
        if self.quiet {
            return ProgressBar::hidden();
        }
        let bar = ProgressBar::new_spinner().with_message(message.to_string());
        bar.set_style(
            ProgressStyle::with_template("{spinner} {msg} ({elapsed})")
                .expect("the spinner template is valid"),
        );
        bar.enable_steady_tick(Duration::from_millis(120));
        bar
    }

    /// A bar counting `len` items of a long loop (e.g. images of a series); hidden when quiet
    /// or not on a terminal.
    pub fn bar(&self, len: u64, message: &str) -> ProgressBar {
        if self.quiet {
            return ProgressBar::hidden();
        }
        let bar = ProgressBar::new(len).with_message(message.to_string());
        bar.set_style(
            ProgressStyle::with_template("{msg} {bar:40} {pos}/{len} ({per_sec}, {eta} left)")
                .expect("the bar template is valid"),
        );
        bar
    }

    /// The pipeline's one display: a spinner with the current step and the count of steps
    /// done; finished steps are printed above it with `println`.
    pub fn stages(&self, len: u64) -> ProgressBar {
        if self.quiet {
            return ProgressBar::hidden();
        }
        let bar = ProgressBar::new(len);
        bar.set_style(
            ProgressStyle::with_template("{spinner} [{pos}/{len}] {msg} ({elapsed})")
                .expect("the stages template is valid"),
        );
        bar.enable_steady_tick(Duration::from_millis(120));
        bar
    }

    /// A line of progress news above `bar` (on stderr as such when the bar is not drawn),
    /// nothing when quiet.
    pub fn note(&self, bar: &ProgressBar, line: String) {
        if self.quiet {
        } else if bar.is_hidden() {
            eprintln!("{line}");
        } else {
            bar.println(line);
        }
    }
}
