//! Numbers in messages and summaries: a value a user typed (1e308, 1e-300) is shown as it would
//! be written, not as the 309 digits of its fixed-point form.

use std::fmt;

/// `value` with `Some(decimals)` decimals (or, with `None`, its shortest form that reads back
/// the same), or in scientific notation (4 significant digits) when its fixed-point form would
/// be long (|value| ≥ 10¹²) or lose it (0 < |value| < 10⁻⁴).
///
/// ```
/// use sitecast_camera::number::Compact;
/// assert_eq!(Compact(369.5042, Some(3)).to_string(), "369.504");
/// assert_eq!(Compact(-5.0, None).to_string(), "-5");
/// assert_eq!(Compact(1e308, Some(3)).to_string(), "1.000e308");
/// assert_eq!(Compact(-2.5e-300, None).to_string(), "-2.500e-300");
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Compact(pub f64, pub Option<usize>);

impl fmt::Display for Compact {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let Compact(value, decimals) = *self;
        let size = value.abs();
        if value.is_finite() && (size >= 1e12 || (size > 0.0 && size < 1e-4)) {
            write!(f, "{value:.3e}")
        } else if let Some(decimals) = decimals {
            write!(f, "{value:.decimals$}")
        } else {
            write!(f, "{value}")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn issue15_huge_and_tiny_numbers_stay_short() {
        assert_eq!(Compact(0.0, Some(2)).to_string(), "0.00");
        assert_eq!(Compact(-0.25, Some(1)).to_string(), "-0.2");
        assert_eq!(Compact(0.1, None).to_string(), "0.1");
        assert_eq!(
            Compact(999_999_999_999.0, Some(0)).to_string(),
            "999999999999"
        );
        assert_eq!(Compact(f64::MAX, Some(3)).to_string(), "1.798e308");
        assert_eq!(Compact(1e-300, None).to_string(), "1.000e-300");
        assert_eq!(Compact(f64::NAN, None).to_string(), "NaN");
    }
}
