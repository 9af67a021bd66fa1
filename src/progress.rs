//! What a command shows besides its results: progress on stderr (spinners for long steps,
//! hidden when quiet or not on a terminal), its summary on stdout and its warnings on stderr
//! ([`summary!`], [`warning!`]), all left out under `-q`, which shows errors alone. Data a
//! command is asked to print (`camera show`, `camera compare`, `visibility sun`) is its
//! result, not a summary, and is printed whatever `-q` says.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use indicatif::{ProgressBar, ProgressStyle};

/// `-q`: set once, by [`Ui::new`], before any command runs.
static QUIET: AtomicBool = AtomicBool::new(false);

/// Whether summaries and warnings are shown (not under `-q`).
pub fn shown() -> bool {
    !QUIET.load(Ordering::Relaxed)
}

/// `println!` for a command's summary: nothing under `-q`.
macro_rules! summary {
    ($($arg:tt)*) => {
        if $crate::progress::shown() {
            println!($($arg)*);
        }
    };
}
pub(crate) use summary;

/// A non-fatal problem on stderr as `warning: …` (the form `sitecast run` lists under its
/// step): nothing under `-q`.
macro_rules! warning {
    ($($arg:tt)*) => {
        if $crate::progress::shown() {
            eprintln!("warning: {}", format_args!($($arg)*));
        }
    };
}
pub(crate) use warning;

/// The user interface of a run: made once, by [`Ui::new`], which records `-q` for everything
/// this module shows.
pub struct Ui {
    /// Only [`Ui::new`] makes a `Ui`, so `-q` is recorded before anything is shown.
    _recorded: (),
}

impl Ui {
    /// `quiet` hides every progress display, summary and warning.
    pub fn new(quiet: bool) -> Self {
        QUIET.store(quiet, Ordering::Relaxed);
        Ui { _recorded: () }
    }

    /// A spinner for a step of unknown length; call `finish_and_clear` when done. indicatif
    /// draws nothing when stderr is not a terminal, so logs and CI output stay clean.
    pub fn step(&self, message: &str) -> ProgressBar {
        if !shown() {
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
        if !shown() {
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
        if !shown() {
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
        if !shown() {
        } else if bar.is_hidden() {
            eprintln!("{line}");
        } else {
            bar.println(line);
        }
    }
}
