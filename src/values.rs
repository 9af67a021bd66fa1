//! Numbers checked where the command line is parsed: a value out of range is refused before a
//! command reads anything, and `sitecast run`, which parses each step's command line when it
//! plans the run, refuses a bad `site.toml` key (with its line) before any step runs.

use std::ops::{Bound, RangeBounds};
use std::str::FromStr;

/// A value parser for a finite number inside `range`; `expected` says what is accepted, for
/// the error ("a positive number of metres").
///
/// ```text
/// #[arg(long, value_parser = values::within(0.0..=1.0, "a fraction in [0, 1]"))]
/// ```
pub fn within<T>(
    range: impl RangeBounds<T> + Clone + Send + Sync + 'static,
    expected: &'static str,
) -> impl Fn(&str) -> Result<T, String> + Clone + Send + Sync + 'static
where
    T: FromStr + PartialOrd + Copy + Into<f64> + Send + Sync + 'static,
{
    move |text: &str| {
        let value: T = text
            .trim()
            .parse()
            .map_err(|_| format!("'{text}' is not a number: expected {expected}"))?;
        if value.into().is_finite() && range.contains(&value) {
            Ok(value)
        } else {
            Err(format!("{text} is out of range: expected {expected}"))
        }
    }
}

/// What [`positive`] accepts, for lengths.
pub const METRES: &str = "a positive number of metres";
/// What [`positive`] accepts, for image distances.
pub const PIXELS: &str = "a positive number of pixels";

/// [`within`] for a number > 0; `expected` is [`METRES`], [`PIXELS`] or says what it is.
pub fn positive<T>(
    expected: &'static str,
) -> impl Fn(&str) -> Result<T, String> + Clone + Send + Sync + 'static
where
    T: FromStr + PartialOrd + Copy + Into<f64> + Default + Send + Sync + 'static,
{
    within((Bound::Excluded(T::default()), Bound::Unbounded), expected)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn issue15_numbers_are_checked_as_they_are_parsed() {
        let radius = positive::<f64>(METRES);
        assert_eq!(radius("1900"), Ok(1900.0));
        assert_eq!(
            radius("-5"),
            Err("-5 is out of range: expected a positive number of metres".into())
        );
        assert!(radius("0").is_err() && radius("inf").is_err() && radius("NaN").is_err());
        assert_eq!(
            radius("far"),
            Err("'far' is not a number: expected a positive number of metres".into())
        );
        let r = within(-1.0f32..=1.0, "a correlation in [-1, 1]");
        assert_eq!(r("-1"), Ok(-1.0));
        assert!(r("1.0001").is_err());
    }
}
