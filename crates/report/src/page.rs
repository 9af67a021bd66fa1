//! The page around the sections: head, style sheet, header with the contents, footer, and the
//! script that records whether the images decoded.

use crate::html::{code, escape, Html};
use crate::sections::Section;

/// Forbids every resource that is not in the page itself: whatever a browser makes of it, the
/// report loads nothing from a network or a disk.
const CONTENT_SECURITY_POLICY: &str =
    "default-src 'none'; img-src data:; style-src 'unsafe-inline'; script-src 'unsafe-inline'";

/// A sober layout that reads on screen and prints on A4: one column, tables and figures kept
/// whole across pages.
const STYLE: &str = r#"
:root { --ink: #1d2329; --muted: #5b6670; --rule: #d5dbe0; --band: #f3f5f7; --accent: #1f5f8b; --warn: #8a4b00; }
* { box-sizing: border-box; }
html { font-family: "DejaVu Sans", "Segoe UI", Helvetica, Arial, sans-serif; font-size: 15px; line-height: 1.45; color: var(--ink); background: #fff; }
body { margin: 0 auto; max-width: 1100px; padding: 1.5rem 2rem 3rem; }
header { border-bottom: 3px solid var(--accent); margin-bottom: 1.5rem; }
h1 { font-size: 1.8rem; margin: 0 0 0.3rem; }
.subtitle { color: var(--muted); margin: 0 0 0.8rem; }
nav ol { margin: 0 0 1rem; padding-left: 1.4rem; columns: 2; }
nav a { color: var(--accent); text-decoration: none; }
h2 { font-size: 1.35rem; border-bottom: 1px solid var(--rule); padding-bottom: 0.2rem; margin: 2.2rem 0 0.8rem; }
h3 { font-size: 1.05rem; margin: 1.4rem 0 0.5rem; }
table { border-collapse: collapse; margin: 0.5rem 0 1rem; font-size: 0.93rem; }
th, td { border: 1px solid var(--rule); padding: 0.28rem 0.6rem; vertical-align: top; text-align: left; }
thead th { background: var(--band); }
table.facts th { background: var(--band); font-weight: 600; white-space: nowrap; }
td.num, th.num { text-align: right; font-variant-numeric: tabular-nums; }
code { font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace; font-size: 0.85em; overflow-wrap: anywhere; }
.missing { color: var(--warn); background: #fff6e8; border-left: 4px solid #e0a040; padding: 0.35rem 0.7rem; }
span.ran { color: #216e39; } span.cached { color: var(--accent); } span.not-run { color: var(--muted); } span.failed { color: #b31d28; }
.row { display: flex; flex-wrap: wrap; gap: 1rem; align-items: flex-start; }
.row > div { flex: 1 1 420px; min-width: 0; max-width: calc(50% - 0.5rem); }
@media (max-width: 900px) { .row > div { max-width: none; } }
figure { margin: 0.5rem 0 1.2rem; }
figure img { display: block; max-width: 100%; height: auto; border: 1px solid var(--rule); }
figure.map { max-width: 760px; }
figure.map img { width: 100%; image-rendering: pixelated; }
figcaption { color: var(--muted); font-size: 0.88rem; margin-top: 0.3rem; }
footer { margin-top: 3rem; border-top: 1px solid var(--rule); padding-top: 0.6rem; color: var(--muted); font-size: 0.85rem; }
@page { size: A4; margin: 15mm; }
@media print {
  html { font-size: 10.5pt; }
  body { max-width: none; padding: 0; }
  nav { display: none; }
  h2 { break-after: avoid; }
  table, figure { break-inside: avoid; }
  a { color: inherit; }
}
"#;

/// On load, counts the images that decoded (`complete` with a width) and those that did not,
/// as `data-images-ok` and `data-images-broken` on the body: what a headless browser reads to
/// check that every figure renders.
const IMAGE_CHECK: &str = r#"
window.addEventListener("load", function () {
  var ok = 0, broken = 0;
  Array.prototype.forEach.call(document.images, function (img) {
    if (img.complete && img.naturalWidth > 0) { ok += 1; } else { broken += 1; }
  });
  document.body.dataset.imagesOk = String(ok);
  document.body.dataset.imagesBroken = String(broken);
});
"#;

/// What the header and footer say.
pub(crate) struct Frame<'a> {
    /// The site's name.
    pub site: &'a str,
    /// The site's CRS, if known.
    pub crs: Option<&'a str>,
    /// The run folder.
    pub run_dir: &'a str,
    /// The sitecast version.
    pub version: &'a str,
    /// When the page was made, ISO 8601.
    pub generated: &'a str,
    /// The command that made it.
    pub command: &'a str,
}

/// The whole page.
pub(crate) fn page(frame: &Frame<'_>, sections: &[Section]) -> String {
    let mut html = String::with_capacity(
        sections
            .iter()
            .map(|s| s.body.as_str().len())
            .sum::<usize>()
            + 16 * 1024,
    );
    let title = format!("Site report: {}", frame.site);
    html.push_str(&format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta http-equiv=\"Content-Security-Policy\" content=\"{CONTENT_SECURITY_POLICY}\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <meta name=\"generator\" content=\"sitecast {}\">\n<title>{}</title>\n\
         <style>{STYLE}</style>\n</head>\n<body>\n<header>\n<h1>{}</h1>\n",
        escape(frame.version),
        escape(&title),
        escape(&title)
    ));
    let mut subtitle = Html::text("Run folder ");
    subtitle.push(code(frame.run_dir));
    if let Some(crs) = frame.crs {
        subtitle.push(Html::text(&format!(" · {crs}")));
    }
    subtitle.push(Html::text(&format!(" · generated {}", frame.generated)));
    html.push_str(subtitle.wrap("p", "subtitle").as_str());
    html.push_str("\n<nav aria-label=\"Contents\"><ol>\n");
    for s in sections {
        html.push_str(&format!(
            "<li><a href=\"#{}\">{}</a></li>\n",
            s.id,
            escape(s.title)
        ));
    }
    html.push_str("</ol></nav>\n</header>\n<main>\n");
    for (i, s) in sections.iter().enumerate() {
        html.push_str(&format!(
            "<section id=\"{}\">\n<h2>{}. {}</h2>\n{}</section>\n",
            s.id,
            i + 1,
            escape(s.title),
            s.body.as_str()
        ));
    }
    let mut footer = Html::text(&format!(
        "sitecast {} · generated {} · ",
        frame.version, frame.generated
    ));
    footer.push(code(frame.command));
    html.push_str("</main>\n");
    html.push_str(footer.wrap("footer", "").as_str());
    html.push_str(&format!(
        "\n<script>{IMAGE_CHECK}</script>\n</body>\n</html>\n"
    ));
    html
}
