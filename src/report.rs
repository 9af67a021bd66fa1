//! `sitecast report`: the site-survey report of a run folder, one self-contained HTML page
//! (`sitecast_report`).

use std::path::PathBuf;

use clap::Args;
use sitecast_report::{layout, write_report, ReportOptions};

use crate::failure::Failure;
use crate::progress::{summary, Ui};

/// Write the site-survey report of a run folder: one self-contained HTML page.
///
/// Shows the site and camera, the calibration, the scene, the depth maps, the Lambertian map,
/// the visibility model with its estimates and evaluation, and the predicted measurable range.
/// Images are embedded, so the page opens offline in any browser. A section whose files are
/// missing says which step writes them; a malformed file exits with status 2.
#[derive(Args)]
pub struct ReportArgs {
    /// The run folder (as written by `sitecast run`).
    dir: PathBuf,
    /// The HTML file to write (default: DIR/report.html).
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(args: ReportArgs, ui: &Ui) -> Result<(), Failure> {
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.dir.join(layout::REPORT_HTML));
    let step = ui.step("writing the report");
    let options = ReportOptions {
        command: crate::invocation(),
    };
    let summary = write_report(&args.dir, &out, &options).map_err(|e| {
        if e.is_bad_input() {
            Failure::bad_input(e)
        } else {
            Failure::failed(e)
        }
    })?;
    step.finish_and_clear();
    for note in summary.missing() {
        summary!("  {note}");
    }
    summary!(
        "wrote {} ({:.1} MB, {} images, {} sections) in {:.2} s",
        out.display(),
        summary.bytes as f64 / 1e6,
        summary.images,
        summary.sections.len(),
        summary.seconds
    );
    Ok(())
}
