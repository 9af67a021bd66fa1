//! `sitecast`: GIS data and calibration photos in, what a camera-based visibility meter needs out.
//!
//! `main` parses the command line, sets up logging, calls [`run`] and maps the outcome to the
//! exit status: 0 success, 1 failure, 2 bad input or usage (clap's own usage errors exit 2 too).

mod calibrate;
mod camera;
mod clobber;
mod depth;
mod failure;
mod memory;
mod mesh;
mod progress;
mod report;
mod run;
mod survey;
mod synth;
mod values;
mod visibility;

use std::io::IsTerminal;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use failure::Failure;

/// Turns GIS data and calibration photos into a calibrated, georeferenced camera, a 3D model of
/// its surroundings, depth and Lambertian maps, and visibility estimates.
#[derive(Parser)]
#[command(name = "sitecast", version, about, long_about = None, propagate_version = true)]
pub struct Cli {
    /// More detail on stderr (-v: debug, -vv: trace).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    /// Only errors: no progress bars, summaries or warnings.
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Generate synthetic data with a known answer (sites for tests, benchmarks and the demo).
    #[command(subcommand)]
    Synth(synth::SynthCommand),
    /// Calibrate the camera: intrinsics, georeferenced pose, GCP resection, target detection.
    #[command(subcommand)]
    Calibrate(calibrate::CalibrateCommand),
    /// Inspect and convert camera files (camera.json, OpenCV FileStorage YAML).
    #[command(subcommand)]
    Camera(camera::CameraCommand),
    Mesh(Box<mesh::MeshArgs>),
    Depth(depth::DepthArgs),
    Run(run::RunArgs),
    Survey(survey::SurveyArgs),
    /// Image series: the sun's path, Lambertian confidence maps, visibility models and estimates.
    #[command(subcommand)]
    Visibility(visibility::VisibilityCommand),
    /// Write the site-survey report of a run folder: one self-contained HTML page.
    Report(report::ReportArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging(cli.verbose, cli.quiet);
    // Ctrl-C or SIGTERM: the staging files of results not yet in place are removed, so that an
    // interrupted command leaves nothing behind; 130 is the shell's status for SIGINT. (The
    // handler runs on its own thread, not in signal context.)
    let handler = ctrlc::set_handler(|| {
        sitecast_output::staging::remove_active();
        std::process::exit(130);
    });
    if let Err(e) = handler {
        tracing::warn!("no Ctrl-C handler ({e}): an interrupted command may leave staging files");
    }
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(failure) => {
            eprintln!("error: {failure}");
            failure.exit_code()
        }
    }
}

fn run(cli: Cli) -> Result<(), Failure> {
    let ui = progress::Ui::new(cli.quiet);
    match cli.command {
        Command::Synth(command) => synth::run(command, &ui),
        Command::Calibrate(command) => calibrate::run(command, &ui),
        Command::Camera(command) => camera::run(command),
        Command::Mesh(args) => mesh::run(*args, &ui),
        Command::Depth(args) => depth::run(args, &ui),
        Command::Run(args) => run::run(args, &ui),
        Command::Survey(args) => survey::run(args, &ui),
        Command::Visibility(command) => visibility::run(command, &ui),
        Command::Report(args) => report::run(args, &ui),
    }
}

/// Parses a command line as `main` does (the pipeline checks its steps' commands with it).
pub fn parse_command_line<I, T>(argv: I) -> Result<Cli, clap::Error>
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    Cli::try_parse_from(argv)
}

/// The command line as the user typed it, recorded in every result file.
pub fn invocation() -> String {
    std::env::args().collect::<Vec<_>>().join(" ")
}

/// Logs go to stderr so that stdout stays clean for results; `RUST_LOG` overrides the level.
fn init_logging(verbose: u8, quiet: bool) {
    let level = match (quiet, verbose) {
        (true, _) => "error",
        (false, 0) => "info",
        (false, 1) => "debug",
        (false, _) => "trace",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .with_ansi(std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none())
        .without_time()
        .init();
}
