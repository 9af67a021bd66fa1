//! A small deterministic mutation fuzzer on stable Rust, for sitecast's parsers and readers
//! (issue 15, `make fuzz`).
//!
//! A [`Campaign`] starts from seed inputs (committed fixtures, files written by hand) and a
//! dictionary of the format's tokens, and feeds a target closure inputs made from them: the
//! seeds themselves first, then mutants (bit flips, byte and block inserts, deletes and
//! duplications, splices of two seeds, truncations, numbers replaced by boundary values, tokens
//! replaced by dictionary tokens, lines duplicated, deleted or swapped) and a share of fully
//! random inputs. Every call runs under [`std::panic::catch_unwind`]; the campaign counts the
//! inputs the target accepted (`Ok`), rejected with an error (`Err`) and panicked on, writes
//! each panicking input to `target/fuzz-crashes/<name>-<index>` and prints one line of
//! figures.
//!
//! Input `index` of a campaign depends only on the base seed, the campaign's name, its seeds
//! and `index`, so any input can be made again alone. Environment:
//!
//! - `SITECAST_FUZZ_ITERATIONS`: inputs per campaign (default 2000, the smoke test of
//!   `make test`; `make fuzz` sets 1000000). When set, the process's address space is also
//!   limited to `SITECAST_FUZZ_MAX_MEMORY` bytes (default 8 GiB), so a runaway allocation fails
//!   at once instead of swapping the machine (it still aborts the process: see below);
//! - `SITECAST_FUZZ_SEED`: the base seed (default 15);
//! - `SITECAST_FUZZ_START`: the first index (default 0);
//! - `SITECAST_FUZZ_PROGRESS`: a progress line every that many inputs (default 100000);
//! - `SITECAST_FUZZ_REPLAY=<index>`: run input `index` alone, without catching its panic
//!   (the message and backtrace show as in any test).
//!
//! An abort (an allocation failure, a stack overflow) kills the process, counters and all: the
//! last progress line gives the range it happened in; `SITECAST_FUZZ_START=<that index>
//! SITECAST_FUZZ_PROGRESS=1` finds the input, and `SITECAST_FUZZ_REPLAY` runs it again.

use std::cell::{Cell, RefCell};
use std::fmt;
use std::panic::{self, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::Once;
use std::time::{Duration, Instant};

/// Inputs per campaign when `SITECAST_FUZZ_ITERATIONS` is not set.
pub const DEFAULT_ITERATIONS: u64 = 2000;
/// The base seed when `SITECAST_FUZZ_SEED` is not set.
pub const DEFAULT_SEED: u64 = 15;
/// Inputs between two progress lines when `SITECAST_FUZZ_PROGRESS` is not set.
pub const DEFAULT_PROGRESS: u64 = 100_000;
/// The address-space limit of a full campaign when `SITECAST_FUZZ_MAX_MEMORY` is not set.
pub const DEFAULT_MAX_MEMORY: u64 = 8 << 30;
/// Mutants are cut back to this length, so that block duplications cannot grow without end.
pub const MAX_INPUT_LEN: usize = 1 << 20;
/// Panicking inputs whose message is printed (all are counted and saved).
const PRINTED_PANICS: usize = 5;

/// Numbers that break parsers: NaN and infinities in their spellings, signed zero, the limits
/// of f64 and of the integer types, and digit strings no type holds.
const BOUNDARY_NUMBERS: &[&str] = &[
    "NaN",
    "nan",
    "-nan",
    "inf",
    "-inf",
    "Infinity",
    "-Infinity",
    ".inf",
    "-.inf",
    ".nan",
    "-0",
    "-0.0",
    "0",
    "-1",
    "1",
    "0.5",
    "1e308",
    "-1e308",
    "1e309",
    "1e-308",
    "5e-324",
    "2.2250738585072014e-308",
    "1e999999",
    "255",
    "256",
    "65535",
    "65536",
    "2147483647",
    "2147483648",
    "-2147483649",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "9223372036854775808",
    "-9223372036854775809",
    "18446744073709551615",
    "18446744073709551616",
    "340282366920938463463374607431768211456",
    "0x10",
    "1e",
    "1.",
    ".5",
    "--1",
    "+1",
    "",
];

/// 32-bit little-endian values written over binary fields (lengths, offsets, counts).
const BOUNDARY_WORDS: &[u32] = &[
    0,
    1,
    2,
    3,
    4,
    7,
    8,
    0x7f,
    0xff,
    0x100,
    0xffff,
    0x1_0000,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_fff0,
    0xffff_fffc,
    0xffff_ffff,
];

/// A small, fast pseudo-random generator (SplitMix64): the same seed gives the same inputs on
/// every machine and every version of every dependency.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> Rng {
        Rng(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// A number in `0..n` (`n` > 0).
    pub fn below(&mut self, n: usize) -> usize {
        // The modulo bias is below 2^-40 for the sizes used here.
        (self.next_u64() % n as u64) as usize
    }

    /// A number in `0..=n`, small ones much more often than large ones.
    fn small(&mut self, n: usize) -> usize {
        let bits = self.below(usize::BITS as usize - n.leading_zeros() as usize + 1);
        self.below((1usize << bits).min(n.saturating_add(1)).max(1))
    }

    fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

/// FNV-1a, to fold a campaign's name into its seed.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// What a target did with one input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// `Ok`.
    Accepted,
    /// `Err`: a clear error.
    Rejected,
    /// A panic (a bug).
    Panicked,
}

/// The counts of one campaign.
#[derive(Debug, Clone, PartialEq)]
pub struct Figures {
    /// The campaign's name (the format, e.g. `views.json`).
    pub name: String,
    /// Inputs run.
    pub inputs: u64,
    /// Inputs rejected with an error.
    pub rejected: u64,
    /// Inputs accepted.
    pub accepted: u64,
    /// Inputs that panicked.
    pub panics: u64,
    /// The indexes of the panicking inputs (each saved in [`Figures::crash_dir`]).
    pub panicking: Vec<u64>,
    /// Where the panicking inputs were written.
    pub crash_dir: PathBuf,
    /// Wall time.
    pub elapsed: Duration,
}

impl fmt::Display for Figures {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: {} inputs, {} rejected, {} accepted, {} panics, {:.1} s",
            self.name,
            self.inputs,
            self.rejected,
            self.accepted,
            self.panics,
            self.elapsed.as_secs_f64()
        )
    }
}

impl Figures {
    /// Panics (failing the test) unless no input panicked and the target both accepted and
    /// rejected inputs — a campaign that only ever sees errors, or only successes, is not
    /// reaching the parser's checks.
    pub fn assert_clean(&self) {
        assert!(
            self.panics == 0,
            "{self}: the inputs {:?} panicked; they are in {} (SITECAST_FUZZ_REPLAY=<index> \
             runs one again with its message)",
            self.panicking,
            self.crash_dir.display()
        );
        assert!(
            self.accepted > 0 && self.rejected > 0,
            "{self}: a campaign must see both accepted and rejected inputs (are the seeds valid?)"
        );
    }
}

/// A fuzzing campaign: a name, seed inputs and a dictionary of the format's tokens.
#[derive(Debug, Clone)]
pub struct Campaign {
    name: String,
    seeds: Vec<Vec<u8>>,
    dictionary: Vec<Vec<u8>>,
}

impl Campaign {
    /// A campaign named `name` (used in its figures and crash file names) over `seeds`
    /// (at least one).
    pub fn new(name: &str, seeds: Vec<Vec<u8>>) -> Campaign {
        assert!(!seeds.is_empty(), "campaign {name}: no seed input");
        Campaign {
            name: name.to_string(),
            seeds,
            dictionary: Vec::new(),
        }
    }

    /// Adds tokens of the format (keys, keywords, separators) that mutations insert or put in
    /// place of a token.
    pub fn dictionary(mut self, tokens: &[&str]) -> Campaign {
        self.dictionary
            .extend(tokens.iter().map(|t| t.as_bytes().to_vec()));
        self
    }

    /// Input `index`: the seeds first, then mutants and random inputs.
    pub fn input(&self, base_seed: u64, index: u64) -> Vec<u8> {
        if let Some(seed) = usize::try_from(index).ok().and_then(|i| self.seeds.get(i)) {
            return seed.clone();
        }
        let mut rng = Rng::new(
            base_seed ^ fnv1a(self.name.as_bytes()) ^ index.wrapping_mul(0xd6e8_feb8_6659_fd93),
        );
        if rng.below(20) == 0 {
            return self.random_input(&mut rng);
        }
        let mut data = rng.pick(&self.seeds).clone();
        let mut count = 1;
        while count < 8 && rng.below(2) == 0 {
            count += 1;
        }
        for _ in 0..count {
            self.mutate(&mut data, &mut rng);
        }
        data.truncate(MAX_INPUT_LEN);
        data
    }

    fn random_input(&self, rng: &mut Rng) -> Vec<u8> {
        let len = rng.small(512);
        let mut data = Vec::with_capacity(len);
        if rng.below(2) == 0 {
            data.extend((0..len).map(|_| rng.next_u64() as u8));
        } else {
            // Text made of the format's tokens, numbers and punctuation.
            while data.len() < len {
                match rng.below(4) {
                    0 if !self.dictionary.is_empty() => {
                        let token: &Vec<u8> = rng.pick(&self.dictionary);
                        data.extend_from_slice(token)
                    }
                    1 => data.extend_from_slice(rng.pick(BOUNDARY_NUMBERS).as_bytes()),
                    _ => data.push(*rng.pick(b" \n\t,;:=#\"'[]{}()-.0123456789abcxyzEe_/\\")),
                }
            }
        }
        data
    }

    fn mutate(&self, data: &mut Vec<u8>, rng: &mut Rng) {
        let len = data.len();
        match rng.below(16) {
            // Flip one bit.
            0 if len > 0 => {
                let at = rng.below(len);
                data[at] ^= 1 << rng.below(8);
            }
            // Overwrite a byte with a random or a special one.
            1 if len > 0 => {
                let at = rng.below(len);
                let random = rng.next_u64() as u8;
                data[at] = *rng.pick(&[0, 0xff, 0x7f, 0x80, b'\n', b'"', random]);
            }
            // Insert random bytes.
            2 => {
                let at = rng.below(len + 1);
                let bytes: Vec<u8> = (0..1 + rng.small(7))
                    .map(|_| rng.next_u64() as u8)
                    .collect();
                data.splice(at..at, bytes);
            }
            // Delete a block.
            3 if len > 0 => {
                let at = rng.below(len);
                let n = 1 + rng.small(len - at - 1);
                data.drain(at..at + n);
            }
            // Duplicate a block, once or many times.
            4 if len > 0 => {
                let at = rng.below(len);
                let n = 1 + rng.small((len - at - 1).min(4096));
                let block = data[at..at + n].to_vec();
                let times = 1 + rng.small(15);
                let to = rng.below(len + 1);
                data.splice(to..to, block.iter().copied().cycle().take(n * times));
            }
            // Splice: the start of this input, the end of another seed.
            5 => {
                let other = rng.pick(&self.seeds);
                let cut = rng.below(len + 1);
                let from = rng.below(other.len() + 1);
                data.truncate(cut);
                data.extend_from_slice(&other[from..]);
            }
            // Truncate.
            6 => data.truncate(rng.below(len + 1)),
            // Insert a dictionary token.
            7 if !self.dictionary.is_empty() => {
                let at = rng.below(len + 1);
                let token = rng.pick(&self.dictionary).clone();
                data.splice(at..at, token);
            }
            // Overwrite 4 bytes with a boundary 32-bit word (binary lengths, counts, offsets).
            8 if len >= 4 => {
                let at = rng.below(len - 3);
                data[at..at + 4].copy_from_slice(&rng.pick(BOUNDARY_WORDS).to_le_bytes());
            }
            // Replace a number by a boundary value.
            9..=11 => {
                if let Some(span) = number_near(data, rng.below(len + 1)) {
                    data.splice(span, rng.pick(BOUNDARY_NUMBERS).bytes());
                }
            }
            // Replace a token by a dictionary token.
            12 if !self.dictionary.is_empty() && len > 0 => {
                let span = token_at(data, rng.below(len));
                let token = rng.pick(&self.dictionary).clone();
                data.splice(span, token);
            }
            // Duplicate a line, a few times.
            13 if len > 0 => {
                let line = line_at(data, rng.below(len));
                let copy = data[line.clone()].to_vec();
                let times = 1 + rng.small(7);
                data.splice(
                    line.end..line.end,
                    copy.iter().copied().cycle().take(copy.len() * times),
                );
            }
            // Delete a line.
            14 if len > 0 => {
                let line = line_at(data, rng.below(len));
                data.drain(line);
            }
            // Swap two lines.
            15 if len > 0 => {
                let a = line_at(data, rng.below(len));
                let b = line_at(data, rng.below(len));
                if a.end <= b.start {
                    let (first, second) = (data[a.clone()].to_vec(), data[b.clone()].to_vec());
                    data.splice(b, first);
                    data.splice(a, second);
                }
            }
            // The arm drawn did not apply (empty input, no dictionary): insert a byte.
            _ => {
                let at = rng.below(len + 1);
                data.insert(at, rng.next_u64() as u8);
            }
        }
    }

    /// Runs the campaign on `target`, which parses one input; `Ok` counts as accepted, `Err` as
    /// rejected. Prints the figures line and returns the figures.
    pub fn run<T, E>(&self, mut target: impl FnMut(&[u8]) -> Result<T, E>) -> Figures {
        let base_seed = env_u64("SITECAST_FUZZ_SEED").unwrap_or(DEFAULT_SEED);
        if let Some(index) = env_u64("SITECAST_FUZZ_REPLAY") {
            let input = self.input(base_seed, index);
            eprintln!(
                "{}: replaying input {index} ({} bytes): {:?}",
                self.name,
                input.len(),
                String::from_utf8_lossy(&input[..input.len().min(2000)])
            );
            let outcome = match target(&input) {
                Ok(_) => Outcome::Accepted,
                Err(_) => Outcome::Rejected,
            };
            eprintln!("{}: input {index}: {outcome:?}", self.name);
            return Figures {
                name: self.name.clone(),
                inputs: 1,
                rejected: u64::from(outcome == Outcome::Rejected),
                accepted: u64::from(outcome == Outcome::Accepted),
                panics: 0,
                panicking: Vec::new(),
                crash_dir: crash_dir(),
                elapsed: Duration::ZERO,
            };
        }
        let full = std::env::var_os("SITECAST_FUZZ_ITERATIONS").is_some();
        if full {
            limit_address_space();
        }
        let iterations = env_u64("SITECAST_FUZZ_ITERATIONS").unwrap_or(DEFAULT_ITERATIONS);
        let start = env_u64("SITECAST_FUZZ_START").unwrap_or(0);
        let progress = env_u64("SITECAST_FUZZ_PROGRESS")
            .unwrap_or(DEFAULT_PROGRESS)
            .max(1);
        install_quiet_hook();
        let mut figures = Figures {
            name: self.name.clone(),
            inputs: 0,
            rejected: 0,
            accepted: 0,
            panics: 0,
            panicking: Vec::new(),
            crash_dir: crash_dir(),
            elapsed: Duration::ZERO,
        };
        let began = Instant::now();
        for index in start..start.saturating_add(iterations) {
            if full && (index - start) % progress == 0 {
                eprintln!(
                    "{}: input {index} (SITECAST_FUZZ_SEED={base_seed}), {:.0} s",
                    self.name,
                    began.elapsed().as_secs_f64()
                );
            }
            let input = self.input(base_seed, index);
            QUIET.with(|q| q.set(true));
            let result = panic::catch_unwind(AssertUnwindSafe(|| target(&input).is_ok()));
            QUIET.with(|q| q.set(false));
            figures.inputs += 1;
            match result {
                Ok(true) => figures.accepted += 1,
                Ok(false) => figures.rejected += 1,
                Err(_) => {
                    figures.panics += 1;
                    figures.panicking.push(index);
                    let message = LAST_PANIC
                        .with(|m| m.borrow_mut().take())
                        .unwrap_or_default();
                    let saved = self.save_crash(index, &input);
                    if figures.panicking.len() <= PRINTED_PANICS {
                        eprintln!("{}: input {index} panicked ({saved}): {message}", self.name);
                    }
                }
            }
        }
        figures.elapsed = began.elapsed();
        println!("{figures}");
        figures
    }

    fn save_crash(&self, index: u64, input: &[u8]) -> String {
        let dir = crash_dir();
        let path = dir.join(format!("{}-{index}", self.name));
        match std::fs::create_dir_all(&dir).and_then(|()| std::fs::write(&path, input)) {
            Ok(()) => format!("saved as {}", path.display()),
            Err(e) => format!("not saved to {}: {e}", path.display()),
        }
    }
}

/// The span of the number nearest after `from` (wrapping to the start), if the input has one.
fn number_near(data: &[u8], from: usize) -> Option<std::ops::Range<usize>> {
    let digit = (from..data.len())
        .chain(0..from.min(data.len()))
        .find(|&i| data[i].is_ascii_digit())?;
    let mut start = digit;
    while start > 0 && matches!(data[start - 1], b'0'..=b'9' | b'.' | b'-' | b'+') {
        start -= 1;
    }
    let mut end = digit;
    while end < data.len()
        && (matches!(data[end], b'0'..=b'9' | b'.' | b'e' | b'E')
            || (matches!(data[end], b'-' | b'+') && matches!(data[end - 1], b'e' | b'E')))
    {
        end += 1;
    }
    Some(start..end)
}

/// The span of the word (letters, digits, `_`, `.`, `:`) at `at`, or the byte alone.
fn token_at(data: &[u8], at: usize) -> std::ops::Range<usize> {
    let word = |b: u8| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'.' | b':');
    if !word(data[at]) {
        return at..at + 1;
    }
    let mut start = at;
    while start > 0 && word(data[start - 1]) {
        start -= 1;
    }
    let mut end = at;
    while end < data.len() && word(data[end]) {
        end += 1;
    }
    start..end
}

/// The span of the line holding `at`, with its newline.
fn line_at(data: &[u8], at: usize) -> std::ops::Range<usize> {
    let start = data[..at]
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |i| i + 1);
    let end = data[at..]
        .iter()
        .position(|&b| b == b'\n')
        .map_or(data.len(), |i| at + i + 1);
    start..end
}

fn env_u64(name: &str) -> Option<u64> {
    let value = std::env::var(name).ok()?;
    Some(
        value
            .trim()
            .parse()
            .unwrap_or_else(|_| panic!("{name}='{value}' is not a whole number")),
    )
}

/// `target/fuzz-crashes` of the build the test binary belongs to (`target/<profile>/deps/…`),
/// or `SITECAST_FUZZ_CRASHES`.
fn crash_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("SITECAST_FUZZ_CRASHES") {
        return PathBuf::from(dir);
    }
    std::env::current_exe()
        .ok()
        .and_then(|exe| exe.ancestors().nth(3).map(Path::to_path_buf))
        .unwrap_or_else(std::env::temp_dir)
        .join("fuzz-crashes")
}

thread_local! {
    /// Whether this thread is running a campaign's target (its panics are not printed).
    static QUIET: Cell<bool> = const { Cell::new(false) };
    /// The message of the last quiet panic of this thread.
    static LAST_PANIC: RefCell<Option<String>> = const { RefCell::new(None) };
}

/// A panic hook that keeps a campaign's panics quiet (their message is kept for the campaign
/// to print) and leaves every other panic — other tests of the same binary — to the previous
/// hook.
fn install_quiet_hook() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let previous = panic::take_hook();
        panic::set_hook(Box::new(move |info| {
            if QUIET.with(Cell::get) {
                let payload = info
                    .payload()
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| info.payload().downcast_ref::<String>().cloned())
                    .unwrap_or_default();
                let at = info
                    .location()
                    .map(|l| format!(" at {}:{}", l.file(), l.line()))
                    .unwrap_or_default();
                LAST_PANIC.with(|m| *m.borrow_mut() = Some(format!("{payload}{at}")));
            } else {
                previous(info);
            }
        }));
    });
}

/// Lowers the process's address-space limit to `SITECAST_FUZZ_MAX_MEMORY` (never raises it).
fn limit_address_space() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let bytes = env_u64("SITECAST_FUZZ_MAX_MEMORY").unwrap_or(DEFAULT_MAX_MEMORY);
        let mut limit = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        // SAFETY: getrlimit and setrlimit only read and write the struct passed.
        unsafe {
            if libc::getrlimit(libc::RLIMIT_AS, &mut limit) == 0 {
                limit.rlim_cur = limit.rlim_cur.min(bytes as libc::rlim_t);
                if libc::setrlimit(libc::RLIMIT_AS, &limit) != 0 {
                    eprintln!("fuzzing: could not limit the address space to {bytes} bytes");
                }
            }
        }
    });
}

/// A private folder for targets that read a path: write the input with [`Scratch::write`],
/// call the reader, then [`Scratch::assert_only`] checks that it left nothing behind.
pub struct Scratch {
    dir: tempfile::TempDir,
}

impl Scratch {
    /// A new empty folder, removed when dropped.
    pub fn new() -> Scratch {
        Scratch {
            dir: tempfile::Builder::new()
                .prefix("sitecast-fuzz-")
                .tempdir()
                .expect("a temporary folder for fuzzing"),
        }
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        self.dir.path()
    }

    /// Writes `bytes` to `name` in the folder and returns its path.
    pub fn write(&self, name: &str, bytes: &[u8]) -> PathBuf {
        let path = self.dir.path().join(name);
        std::fs::write(&path, bytes).expect("writing a fuzzing input");
        path
    }

    /// Panics if the folder holds anything but `names` (an output left behind by a reader).
    pub fn assert_only(&self, names: &[&str]) {
        let extra: Vec<String> = std::fs::read_dir(self.dir.path())
            .expect("listing the fuzzing folder")
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| !names.contains(&n.as_str()))
            .collect();
        assert!(extra.is_empty(), "left behind: {extra:?}");
    }
}

impl Default for Scratch {
    fn default() -> Scratch {
        Scratch::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn campaign() -> Campaign {
        Campaign::new(
            "test",
            vec![b"a,b\n1,2.5\n3,-4e2\n".to_vec(), b"xyz".to_vec()],
        )
        .dictionary(&["a", "b", ","])
    }

    #[test]
    fn inputs_are_the_seeds_then_reproducible_mutants() {
        let c = campaign();
        assert_eq!(c.input(1, 0), b"a,b\n1,2.5\n3,-4e2\n");
        assert_eq!(c.input(1, 1), b"xyz");
        assert_eq!(c.input(1, 1234), c.input(1, 1234));
        let distinct: std::collections::HashSet<Vec<u8>> =
            (2..1002).map(|i| c.input(1, i)).collect();
        assert!(distinct.len() > 500, "{} distinct mutants", distinct.len());
        assert_ne!(c.input(1, 50), c.input(2, 50));
    }

    #[test]
    fn numbers_tokens_and_lines_are_found() {
        let text = b"x = -12.5e+3, y";
        assert_eq!(number_near(text, 0), Some(4..12));
        assert_eq!(number_near(b"no digits", 3), None);
        assert_eq!(token_at(text, 0), 0..1);
        assert_eq!(token_at(b"ab_c.d e", 2), 0..6);
        assert_eq!(line_at(b"one\ntwo\nthree", 5), 4..8);
        assert_eq!(line_at(b"one\ntwo\nthree", 10), 8..13);
    }

    #[test]
    fn a_panicking_target_is_counted_and_saved() {
        let dir = tempfile::tempdir().unwrap();
        std::env::set_var("SITECAST_FUZZ_CRASHES", dir.path());
        let figures = campaign().run(|input| {
            if input.first() == Some(&b'x') {
                panic!("x first");
            }
            if input.contains(&b',') {
                Ok(())
            } else {
                Err(())
            }
        });
        assert_eq!(figures.inputs, DEFAULT_ITERATIONS);
        assert_eq!(
            figures.accepted + figures.rejected + figures.panics,
            figures.inputs
        );
        assert!(figures.panics > 0 && figures.accepted > 0 && figures.rejected > 0);
        assert_eq!(figures.panicking[0], 1);
        assert_eq!(
            std::fs::read(dir.path().join("test-1")).unwrap(),
            b"xyz".to_vec()
        );
        let result = std::panic::catch_unwind(|| figures.assert_clean());
        assert!(result.is_err());
    }

    #[test]
    fn a_reader_that_leaves_a_file_is_caught() {
        let scratch = Scratch::new();
        let input = scratch.write("in.txt", b"data");
        scratch.assert_only(&["in.txt"]);
        std::fs::write(input.with_extension("aux"), b"").unwrap();
        let result = std::panic::catch_unwind(|| scratch.assert_only(&["in.txt"]));
        assert!(result.is_err());
    }
}
