//! End-to-end tests of the `sitecast` program: one binary, one module per area, regression
//! tests named after the issue they cover.

mod calibrate;
mod camera;
mod depth;
mod estimation;
mod mesh;
mod pipeline;
mod report;
mod synth;
mod util;
mod visibility;
