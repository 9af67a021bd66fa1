//! The report's sections, one module each, built from a read [`Run`](crate::run::Run).

pub(crate) mod calibration;
pub(crate) mod depth;
pub(crate) mod lambertian;
pub(crate) mod prediction;
pub(crate) mod scene;
pub(crate) mod site;
pub(crate) mod visibility;

use crate::embed::Embedded;
use crate::error::ReportError;
use crate::html::{self, Html};
use crate::run::Run;

/// One section of the page: its body, and what it could not show.
pub(crate) struct Section {
    /// The anchor of its heading.
    pub id: &'static str,
    /// Its heading.
    pub title: &'static str,
    /// Its content.
    pub body: Html,
    /// Missing inputs, each with the step that writes it (also on the page).
    pub missing: Vec<String>,
    /// Images embedded.
    pub images: usize,
}

impl Section {
    pub fn new(id: &'static str, title: &'static str) -> Section {
        Section {
            id,
            title,
            body: Html::default(),
            missing: Vec::new(),
            images: 0,
        }
    }

    /// Appends content.
    pub fn add(&mut self, html: Html) {
        self.body.push(html);
    }

    /// Says on the page that an input is missing and which step writes it, and records it
    /// for the summary.
    pub fn missing(&mut self, message: String) {
        let note = self.missing_note(message);
        self.add(note);
    }

    /// The note of [`Section::missing`], to place inside other content.
    fn missing_note(&mut self, message: String) -> Html {
        let note = html::missing(&message);
        self.missing.push(message);
        note
    }

    /// A figure of an image already embedded.
    pub fn embedded(&mut self, image: &Embedded, class: &str, alt: &str, caption: Html) -> Html {
        self.images += 1;
        image.figure(class, alt, caption)
    }

    /// A figure of the PNG `relative` to the run folder, or, when it does not exist, a note
    /// that `step` writes it.
    pub fn figure(
        &mut self,
        run: &Run,
        relative: &str,
        class: &str,
        alt: &str,
        caption: Html,
        step: &str,
    ) -> Result<Html, ReportError> {
        Ok(match Embedded::read_png(&run.path(relative))? {
            Some(image) => self.embedded(&image, class, alt, caption),
            None => self.missing_note(format!("{relative} not found: {step} writes it")),
        })
    }
}

/// The note for a section whose input is missing: what, which file and which step writes it.
pub(crate) fn needs(what: &str, file: &str, step: &str) -> String {
    format!("no {what} ({file}): run {step}")
}
