//! How a command failed, and the exit status that says so.

use std::fmt;
use std::process::ExitCode;

/// A failed command: either the user's input is wrong (exit 2: fix the input and run again) or
/// the work itself failed (exit 1: disk full, permission denied, a bug).
pub enum Failure {
    /// Bad input data or usage; the message names the file, the item and the reason.
    BadInput(Box<dyn std::error::Error>),
    /// Anything else.
    Failed(Box<dyn std::error::Error>),
}

impl Failure {
    /// Wraps an error caused by the user's input.
    pub fn bad_input(error: impl std::error::Error + 'static) -> Self {
        Failure::BadInput(Box::new(error))
    }

    /// Bad input described by a message alone (an option out of range, data that cannot
    /// work): the message names the item and the reason.
    pub fn usage(message: impl Into<String>) -> Self {
        Failure::BadInput(message.into().into())
    }

    /// Wraps an error not caused by the input.
    pub fn failed(error: impl std::error::Error + 'static) -> Self {
        Failure::Failed(Box::new(error))
    }

    /// 2 for bad input, 1 otherwise.
    pub fn exit_code(&self) -> ExitCode {
        match self {
            Failure::BadInput(_) => ExitCode::from(2),
            Failure::Failed(_) => ExitCode::from(1),
        }
    }
}

impl fmt::Display for Failure {
    /// The error and its chain of causes, each on the same line after a colon, unless the
    /// message already ends with its cause.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let error = match self {
            Failure::BadInput(e) | Failure::Failed(e) => e.as_ref(),
        };
        let mut text = error.to_string();
        let mut source = error.source();
        while let Some(cause) = source {
            let cause_text = cause.to_string();
            if !text.ends_with(&cause_text) {
                text.push_str(": ");
                text.push_str(&cause_text);
            }
            source = cause.source();
        }
        f.write_str(&text)
    }
}
