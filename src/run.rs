//! `sitecast run site.toml --out DIR`: the whole job for one camera site — calibrate → mesh →
//! depth → lambertian → visibility model → estimate → evaluate (with ground truth) → report.
//!
//! Each step is the `sitecast` command a user could type (recorded in `run.json`, the log and
//! the step's own result files), run as a child process of this one with its output going to
//! `DIR/run.log`; the terminal shows one progress display. Before anything runs, the
//! configuration and every step's command line are checked. Steps are cached by content (see
//! [`cache`]): a re-run redoes only what changed, `--force` redoes everything, and a run
//! stopped half-way resumes where it stopped, since every command writes its outputs
//! atomically and a step's cache record is written only once it has succeeded.

mod cache;
pub mod config;
pub mod steps;

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use clap::Args;
use serde::Serialize;

use crate::failure::Failure;
use crate::progress::{summary, Ui};
use config::Config;
use steps::{Layout, Step, StepName};

/// Run the whole job for a site from its site.toml, caching each step.
///
/// Writes into --out the camera (calibration/), the scene (scene/), the depth maps (depth/),
/// the Lambertian map (lambertian/), the visibility model, estimates and evaluation
/// (visibility/), report.html, run.json (what ran) and run.log (every step's output).
#[derive(Args)]
pub struct RunArgs {
    /// The site configuration (site.toml).
    config: PathBuf,
    /// The run folder.
    #[arg(long)]
    out: PathBuf,
    /// Only these steps, comma-separated (e.g. depth,report); the outputs of the steps they
    /// need must already be in the run folder.
    #[arg(long, value_enum, value_delimiter = ',')]
    steps: Vec<StepName>,
    /// Redo the steps even when their cached results are up to date.
    #[arg(long)]
    force: bool,
}

/// `run.json`: what the run did.
#[derive(Serialize)]
struct RunRecord {
    command: String,
    config: PathBuf,
    site: SiteRecord,
    started: String,
    finished: Option<String>,
    steps: Vec<StepRecord>,
}

#[derive(Serialize)]
struct SiteRecord {
    name: String,
    crs: String,
}

#[derive(Serialize)]
struct StepRecord {
    name: StepName,
    status: Status,
    seconds: Option<f64>,
    command: String,
    /// Why the step failed, when it did.
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<String>,
}

#[derive(Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
enum Status {
    Ran,
    Cached,
    NotRun,
    /// The step being run (the report sees itself so).
    Running,
    /// The step ran and failed (its `error` says why); the run stopped there.
    Failed,
}

pub fn run(args: RunArgs, ui: &Ui) -> Result<(), Failure> {
    let selection = if args.steps.is_empty() {
        Selection::All
    } else {
        Selection::Named(args.steps)
    };
    let (_, layout) = run_steps(&args.config, &args.out, &selection, args.force, ui)?;
    let report = layout.report();
    if report.is_file() {
        summary!("report: {}", report.display());
    }
    summary!("run folder: {} (log: run.log)", layout.root.display());
    Ok(())
}

/// Which of a site's steps to run.
pub enum Selection {
    All,
    /// These (each must be a step of the site).
    Named(Vec<StepName>),
    /// Every step up to and including this one.
    UpTo(StepName),
}

/// Reads the configuration and runs the selected steps into the run folder `out` (cached
/// unless `force`), recording them in `run.json` and `run.log`.
pub fn run_steps(
    config_path: &Path,
    out: &Path,
    selection: &Selection,
    force: bool,
    ui: &Ui,
) -> Result<(Config, Layout), Failure> {
    let config = Config::read(config_path).map_err(Failure::bad_input)?;
    std::fs::create_dir_all(out).map_err(|e| {
        Failure::usage(format!(
            "cannot create the run folder '{}': {e}",
            out.display()
        ))
    })?;
    let layout = Layout {
        root: std::path::absolute(out).map_err(Failure::failed)?,
    };
    let plan = steps::plan(&config, &layout).map_err(Failure::bad_input)?;
    let selected = select(&plan, selection)?;
    check_upstream(&plan, &selected)?;
    let mut log = RunLog::open(&layout.root.join("run.log"))?;
    // A step killed outright (not by Ctrl-C, which cleans up) left its staging folder: the
    // run folder and its step folders are swept of those whose process has ended.
    let swept = sitecast_output::staging::sweep_stale(&layout.root, STAGING_DEPTH);
    for path in &swept {
        log.line(&format!(
            "removed a stale staging entry: {}",
            path.display()
        ))?;
    }
    if !swept.is_empty() {
        tracing::info!(
            "removed {} stale staging entr{} of an interrupted run (listed in run.log)",
            swept.len(),
            if swept.len() == 1 { "y" } else { "ies" }
        );
    }
    let mut record = RunRecord {
        command: crate::invocation(),
        config: config.path.clone(),
        site: SiteRecord {
            name: config.site.site.name.clone(),
            crs: config.site.site.crs.get_ref().clone(),
        },
        started: now(),
        finished: None,
        steps: plan
            .iter()
            .map(|step| StepRecord {
                name: step.name,
                status: Status::NotRun,
                seconds: None,
                command: step.argv.display(),
                error: None,
            })
            .collect(),
    };
    log.line(&format!("=== {} {}", record.started, record.command))?;

    let bar = ui.stages(selected.len() as u64);
    for (i, step) in plan.iter().enumerate() {
        if !selected[i] {
            continue;
        }
        bar.set_message(step.name.as_str());
        // The report summarises the run, run.json included, so it is always redone.
        let cached = step.name != StepName::Report;
        let key = if cached {
            Some(
                cache::step_key(&layout.root, step)
                    .map_err(|e| Failure::usage(format!("step '{}': {e}", step.name.as_str())))?,
            )
        } else {
            record.steps[i].status = Status::Running;
            write_record(&layout, &record)?;
            None
        };
        let fresh = !force
            && key
                .as_ref()
                .is_some_and(|k| cache::is_fresh(&layout.root, step, k));
        let started = Instant::now();
        let mut step_warnings = Vec::new();
        if fresh {
            log.line(&format!(
                "--- {}: cached ({})",
                step.name.as_str(),
                step.argv.display()
            ))?;
            record.steps[i].status = Status::Cached;
        } else {
            cache::forget(&layout.root, step).map_err(Failure::failed)?;
            log.line(&format!(
                "--- {}: {}",
                step.name.as_str(),
                step.argv.display()
            ))?;
            for output in &step.outputs {
                if let Some(parent) = output.parent() {
                    std::fs::create_dir_all(parent).map_err(Failure::failed)?;
                }
            }
            let warnings = match execute(step, &config, &mut log) {
                Ok(warnings) => warnings,
                Err(failure) => {
                    record.steps[i].status = Status::Failed;
                    record.steps[i].seconds = Some(started.elapsed().as_secs_f64());
                    record.steps[i].error = Some(failure.to_string());
                    record.finished = Some(now());
                    write_record(&layout, &record)?;
                    return Err(failure);
                }
            };
            let seconds = started.elapsed().as_secs_f64();
            if let Some(key) = key {
                cache::store(&layout.root, step, key, seconds).map_err(Failure::failed)?;
            }
            log.line(&format!(
                "--- {}: ran in {seconds:.1} s",
                step.name.as_str()
            ))?;
            record.steps[i].status = Status::Ran;
            record.steps[i].seconds = Some(seconds);
            step_warnings = warnings;
        }
        let status = if fresh { "cached" } else { "ran" };
        let counted = match step_warnings.len() {
            0 => String::new(),
            1 => "  1 warning".to_string(),
            n => format!("  {n} warnings"),
        };
        ui.note(
            &bar,
            format!(
                "{:<11}{status:<7}{:>7.1} s{counted}",
                step.name.as_str(),
                started.elapsed().as_secs_f64()
            ),
        );
        for w in step_warnings.iter().take(MAX_LISTED_WARNINGS) {
            ui.note(&bar, format!("  warning: {w}"));
        }
        if step_warnings.len() > MAX_LISTED_WARNINGS {
            ui.note(
                &bar,
                format!(
                    "  … and {} more warnings in {}",
                    step_warnings.len() - MAX_LISTED_WARNINGS,
                    log.path.display()
                ),
            );
        }
        tracing::debug!("{}: {status}", step.name.as_str());
        bar.inc(1);
        write_record(&layout, &record)?;
    }
    bar.finish_and_clear();
    record.finished = Some(now());
    write_record(&layout, &record)?;
    Ok((config, layout))
}

fn now() -> String {
    chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Secs, true)
}

/// How deep below the run folder staging entries are looked for: the step folders
/// (`depth/`) and theirs (`visibility/evaluation/`).
const STAGING_DEPTH: usize = 2;

/// Warnings of one step listed on the console; the rest are counted (all are in run.log).
const MAX_LISTED_WARNINGS: usize = 10;

/// Which steps of the plan run.
fn select(plan: &[Step], selection: &Selection) -> Result<Vec<bool>, Failure> {
    let names = match selection {
        Selection::All => return Ok(vec![true; plan.len()]),
        Selection::UpTo(last) => {
            let end = plan
                .iter()
                .position(|s| s.name == *last)
                .map_or(0, |i| i + 1);
            return Ok((0..plan.len()).map(|i| i < end).collect());
        }
        Selection::Named(names) => names,
    };
    for name in names {
        if !plan.iter().any(|s| s.name == *name) {
            return Err(Failure::usage(format!(
                "--steps: this site has no '{}' step (its steps: {})",
                name.as_str(),
                plan.iter()
                    .map(|s| s.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
    }
    Ok(plan.iter().map(|s| names.contains(&s.name)).collect())
}

/// With a subset of the steps, every input made by a step that is not selected must exist.
fn check_upstream(plan: &[Step], selected: &[bool]) -> Result<(), Failure> {
    for (i, step) in plan.iter().enumerate().filter(|(i, _)| selected[*i]) {
        for input in &step.inputs {
            let producer = plan[..i]
                .iter()
                .enumerate()
                .find(|(_, s)| s.outputs.iter().any(|o| input.starts_with(o)));
            if let Some((j, producer)) = producer {
                if !selected[j] && !input.exists() {
                    return Err(Failure::usage(format!(
                        "step '{}' needs '{}', which the '{}' step makes: run it first (add it \
                         to --steps, or run without --steps)",
                        step.name.as_str(),
                        input.display(),
                        producer.name.as_str()
                    )));
                }
            }
        }
    }
    Ok(())
}

fn write_record(layout: &Layout, record: &RunRecord) -> Result<(), Failure> {
    let text = serde_json::to_string_pretty(record).map_err(Failure::failed)?;
    sitecast_output::write_bytes(&layout.root.join("run.json"), text.as_bytes())
        .map_err(Failure::failed)
}

/// Runs one step as a child `sitecast` process, its stdout and stderr appended to the log.
/// Runs one step as its own command, its output appended to run.log; returns the warnings it
/// printed (non-fatal problems the console summary lists: missing images, GPS outliers…).
fn execute(step: &Step, config: &Config, log: &mut RunLog) -> Result<Vec<String>, Failure> {
    let program = std::env::current_exe().map_err(Failure::failed)?;
    let start = log.position()?;
    let status = Command::new(program)
        .args(&step.argv.args)
        .stdin(Stdio::null())
        .stdout(log.stdio()?)
        .stderr(log.stdio()?)
        .env("NO_COLOR", "1")
        .status()
        .map_err(Failure::failed)?;
    if status.success() {
        return Ok(log.warnings_since(start));
    }
    let error = log
        .last_error_since(start)
        .unwrap_or_else(|| format!("exit status {status}"));
    let error = step.argv.locate(config, &error).unwrap_or(error);
    let message = format!(
        "step '{}' failed: {error} (command: {}; full output in {})",
        step.name.as_str(),
        step.argv.display(),
        log.path.display()
    );
    match status.code() {
        Some(2) => Err(Failure::usage(message)),
        _ => Err(Failure::failed(std::io::Error::other(message))),
    }
}

/// `run.log`, appended to by this process and the steps.
struct RunLog {
    path: PathBuf,
    file: File,
}

impl RunLog {
    fn open(path: &Path) -> Result<RunLog, Failure> {
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .read(true)
            .open(path)
            .map_err(|e| {
                Failure::usage(format!("cannot open the log '{}': {e}", path.display()))
            })?;
        Ok(RunLog {
            path: path.to_path_buf(),
            file,
        })
    }

    fn line(&mut self, text: &str) -> Result<(), Failure> {
        writeln!(self.file, "{text}").map_err(Failure::failed)
    }

    fn stdio(&self) -> Result<Stdio, Failure> {
        Ok(Stdio::from(self.file.try_clone().map_err(Failure::failed)?))
    }

    fn position(&mut self) -> Result<u64, Failure> {
        self.file.seek(SeekFrom::End(0)).map_err(Failure::failed)
    }

    /// The last `error: …` line a step wrote after `start`.
    /// What the log holds from byte `start` on.
    fn text_since(&mut self, start: u64) -> Option<String> {
        self.file.seek(SeekFrom::Start(start)).ok()?;
        let mut text = String::new();
        (&self.file).read_to_string(&mut text).ok()?;
        Some(text)
    }

    /// The warnings written since `start`: the commands' own `warning: …` lines and the log's
    /// `WARN …` records.
    fn warnings_since(&mut self, start: u64) -> Vec<String> {
        let Some(text) = self.text_since(start) else {
            return Vec::new();
        };
        text.lines()
            .filter_map(|line| {
                line.strip_prefix("warning: ")
                    .or_else(|| line.trim_start().strip_prefix("WARN "))
            })
            .map(|w| w.trim().to_string())
            .collect()
    }

    fn last_error_since(&mut self, start: u64) -> Option<String> {
        self.text_since(start)?
            .lines()
            .rev()
            .find_map(|line| line.strip_prefix("error: "))
            .map(str::to_string)
    }
}
