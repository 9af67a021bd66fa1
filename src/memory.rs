//! The memory budget of a command (`--max-memory`): sizes that drive an allocation are checked
//! against it before anything is allocated, so that a typing error (`--bin-width 1e-12`, an
//! image of 200000 × 200000 pixels) is a clear error and not an abort.

use crate::failure::Failure;

/// The default budget when the machine's memory cannot be read, bytes.
const FALLBACK_BYTES: u64 = 4 << 30;

/// A budget in bytes from `512M`, `8G`, `1.5G`, `2T` or a plain number of bytes.
pub fn parse_bytes(text: &str) -> Result<u64, String> {
    let t = text.trim();
    let (number, scale) = match t.char_indices().last() {
        Some((i, c)) if c.is_ascii_alphabetic() => {
            let scale = match c.to_ascii_uppercase() {
                'K' => 1u64 << 10,
                'M' => 1 << 20,
                'G' => 1 << 30,
                'T' => 1 << 40,
                _ => return Err(format!("'{text}': the unit must be K, M, G or T")),
            };
            (&t[..i], scale)
        }
        _ => (t, 1),
    };
    let value: f64 = number
        .trim()
        .parse()
        .map_err(|_| format!("'{text}': expected a size such as 8G or 512M"))?;
    if !(value.is_finite() && value > 0.0) {
        return Err(format!("'{text}': the size must be positive"));
    }
    Ok((value * scale as f64).min(u64::MAX as f64) as u64)
}

/// The default budget: half the machine's physical memory (`MemTotal` of /proc/meminfo), or
/// 4 GiB when it cannot be read.
pub fn default_budget() -> u64 {
    std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|text| {
            let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
            let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
            Some(kib * 1024 / 2)
        })
        .unwrap_or(FALLBACK_BYTES)
}

/// An error (exit 2) when `what` would need more than `budget` bytes.
pub fn check(what: &str, needed: u64, budget: u64) -> Result<(), Failure> {
    if needed <= budget {
        return Ok(());
    }
    Err(over_budget(what, needed, budget))
}

/// The error of `what` needing `needed` bytes, over `budget`.
pub fn over_budget(what: &str, needed: u64, budget: u64) -> Failure {
    Failure::usage(format!(
        "{what} would need about {} of memory, over the budget of {} (--max-memory, default \
         half the machine's memory): check the numbers, or raise --max-memory",
        human(needed),
        human(budget)
    ))
}

/// Bytes as GiB, MiB or KiB with three significant figures.
fn human(bytes: u64) -> String {
    let b = bytes as f64;
    for (unit, size) in [
        ("TiB", 1u64 << 40),
        ("GiB", 1 << 30),
        ("MiB", 1 << 20),
        ("KiB", 1 << 10),
    ] {
        if b >= size as f64 {
            return format!("{:.3} {unit}", b / size as f64);
        }
    }
    format!("{bytes} B")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_with_units_and_refuse_nonsense() {
        assert_eq!(parse_bytes("512M"), Ok(512 << 20));
        assert_eq!(parse_bytes("1.5G"), Ok(3 << 29));
        assert_eq!(parse_bytes("4096"), Ok(4096));
        assert!(parse_bytes("-1G").is_err());
        assert!(parse_bytes("8Q").is_err());
        assert!(parse_bytes("lots").is_err());
        assert!(default_budget() > 0);
        assert_eq!(human(3 << 29), "1.500 GiB");
    }
}
