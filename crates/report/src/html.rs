//! HTML fragments that are escaped by construction, and the report's number formats.
//!
//! Every string read from a file enters the page through [`Html::text`], which escapes it;
//! the other constructors take the report's own markup or numbers. So no text from a run
//! folder can open a tag or an attribute, whatever it holds.

use std::fmt::Write;

/// A fragment of HTML that is safe to insert in an element's content or a quoted attribute.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Html(String);

impl Html {
    /// Text, escaped.
    pub fn text(text: &str) -> Html {
        Html(escape(text))
    }

    /// The report's own markup, inserted as it is: only for literals and fragments built here.
    pub(crate) fn markup(markup: impl Into<String>) -> Html {
        Html(markup.into())
    }

    /// The fragment as a string.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// Appends another fragment.
    pub fn push(&mut self, other: Html) {
        self.0.push_str(&other.0);
    }

    /// `<tag class="class">self</tag>`; `class` may be empty.
    pub(crate) fn wrap(self, tag: &str, class: &str) -> Html {
        let class = if class.is_empty() {
            String::new()
        } else {
            format!(" class=\"{class}\"")
        };
        Html(format!("<{tag}{class}>{}</{tag}>", self.0))
    }
}

impl From<&str> for Html {
    /// Text, escaped.
    fn from(text: &str) -> Html {
        Html::text(text)
    }
}

impl From<String> for Html {
    /// Text, escaped.
    fn from(text: String) -> Html {
        Html::text(&text)
    }
}

impl FromIterator<Html> for Html {
    fn from_iter<I: IntoIterator<Item = Html>>(iter: I) -> Html {
        let mut all = Html::default();
        for part in iter {
            all.push(part);
        }
        all
    }
}

/// `text` with `&`, `<`, `>`, `"` and `'` replaced by character references, so it can go in
/// element content and in single- or double-quoted attributes.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// A paragraph of text.
pub(crate) fn p(content: impl Into<Html>) -> Html {
    content.into().wrap("p", "")
}

/// A note that an input is missing and which step writes it.
pub(crate) fn missing(message: &str) -> Html {
    Html::text(message).wrap("p", "missing")
}

/// Text in a monospace font (file names, commands).
pub(crate) fn code(text: &str) -> Html {
    Html::text(text).wrap("code", "")
}

/// A table with a header row; `numeric` columns are right-aligned.
pub(crate) fn table(headers: &[&str], numeric: &[usize], rows: Vec<Vec<Html>>) -> Html {
    let cell = |tag: &str, i: usize, content: &Html| {
        let class = if numeric.contains(&i) {
            " class=\"num\""
        } else {
            ""
        };
        format!("<{tag}{class}>{}</{tag}>", content.as_str())
    };
    let mut s = String::from("<table>\n<thead><tr>");
    for (i, h) in headers.iter().enumerate() {
        s.push_str(&cell("th", i, &Html::text(h)));
    }
    s.push_str("</tr></thead>\n<tbody>\n");
    for row in &rows {
        s.push_str("<tr>");
        for (i, c) in row.iter().enumerate() {
            s.push_str(&cell("td", i, c));
        }
        s.push_str("</tr>\n");
    }
    s.push_str("</tbody>\n</table>\n");
    Html(s)
}

/// A two-column table of named values (the quantity, then its value).
pub(crate) fn facts(rows: Vec<(&str, Html)>) -> Html {
    let mut s = String::from("<table class=\"facts\">\n<tbody>\n");
    for (name, value) in rows {
        let _ = writeln!(
            s,
            "<tr><th scope=\"row\">{}</th><td>{}</td></tr>",
            escape(name),
            value.as_str()
        );
    }
    s.push_str("</tbody>\n</table>\n");
    Html(s)
}

/// A bulleted list of texts.
pub(crate) fn bullets<'a>(items: impl IntoIterator<Item = &'a String>) -> Html {
    items
        .into_iter()
        .map(|item| Html::text(item).wrap("li", ""))
        .collect::<Html>()
        .wrap("ul", "")
}

/// A subsection heading.
pub(crate) fn h3(title: &str) -> Html {
    Html::text(title).wrap("h3", "")
}

/// Side-by-side blocks (tables, figures) that wrap on narrow screens and paper.
pub(crate) fn row(blocks: Vec<Html>) -> Html {
    blocks
        .into_iter()
        .map(|b| b.wrap("div", ""))
        .collect::<Html>()
        .wrap("div", "row")
}

/// Typographic minus instead of the ASCII hyphen of Rust's number formatting.
fn minus(s: &str) -> String {
    s.replace('-', "\u{2212}")
}

/// `v` to `sig` significant digits: plain decimals from 10⁻³ to 10⁶, else `m × 10ⁿ`;
/// "∞" or "n/a" when not finite.
pub(crate) fn num(v: f64, sig: usize) -> Html {
    let sig = sig.max(1);
    if v.is_nan() {
        return Html::markup("n/a");
    }
    if v.is_infinite() {
        return Html::markup(if v > 0.0 { "∞" } else { "\u{2212}∞" });
    }
    if v == 0.0 {
        return Html::markup("0");
    }
    let exp = format!("{:.*e}", sig - 1, v);
    let (mantissa, e) = exp.split_once('e').expect("LowerExp writes an exponent");
    let e: i32 = e.parse().expect("LowerExp writes an integer exponent");
    if (-3..6).contains(&e) {
        let decimals = (sig as i32 - 1 - e).max(0) as usize;
        Html(minus(&format!("{v:.decimals$}")))
    } else {
        Html(format!(
            "{}&#8202;×&#8202;10<sup>{}</sup>",
            minus(mantissa),
            minus(&e.to_string())
        ))
    }
}

/// `v ± std` and `unit` after them (may be empty): the standard deviation to two significant
/// digits and the value to the same decimal place, in plain decimals down to 10⁻⁸, else both
/// as multiples of the value's power of ten. A zero or non-finite `std` leaves `v` to five
/// significant digits.
pub(crate) fn pm(v: f64, std: f64, unit: &str) -> Html {
    let mut s = if std.is_finite() && std > 0.0 && v.is_finite() {
        let std_exp = std.log10().floor() as i32;
        let decimals = 1 - std_exp;
        if decimals <= 8 {
            let d = decimals.max(0) as usize;
            Html(minus(&format!("{v:.d$} ± {std:.d$}")))
        } else {
            let exp = if v == 0.0 {
                std_exp
            } else {
                v.abs().log10().floor() as i32
            };
            let scale = 10f64.powi(exp);
            let d = (exp - std_exp + 1).max(0) as usize;
            Html(format!(
                "({} ± {:.d$})&#8202;×&#8202;10<sup>{}</sup>",
                minus(&format!("{:.d$}", v / scale)),
                std / scale,
                minus(&exp.to_string())
            ))
        }
    } else {
        let mut s = num(v, 5);
        s.push(Html::markup(" ± "));
        s.push(num(std, 2));
        s
    };
    s.push(with_unit(unit));
    s
}

/// `v` to `sig` significant digits followed by `unit` (may be empty).
pub(crate) fn qty(v: f64, sig: usize, unit: &str) -> Html {
    let mut s = num(v, sig);
    s.push(with_unit(unit));
    s
}

fn with_unit(unit: &str) -> Html {
    if unit.is_empty() {
        Html::default()
    } else {
        Html::text(&format!("\u{a0}{unit}"))
    }
}

/// A fraction as a percentage with one decimal.
pub(crate) fn percent(fraction: f64) -> Html {
    if fraction.is_finite() {
        Html(minus(&format!("{:.1}\u{a0}%", 100.0 * fraction)))
    } else {
        Html::markup("n/a")
    }
}

/// A count with thin spaces between groups of three digits.
pub(crate) fn int(n: u64) -> Html {
    let digits = n.to_string();
    let mut s = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i) % 3 == 0 {
            s.push('\u{202f}');
        }
        s.push(c);
    }
    Html(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_from_files_cannot_open_markup() {
        let hostile = r#"<script>alert("x")</script> & 'quoted' <img src=x onerror=y>"#;
        let html = Html::text(hostile);
        assert_eq!(
            html.as_str(),
            "&lt;script&gt;alert(&quot;x&quot;)&lt;/script&gt; &amp; &#39;quoted&#39; \
             &lt;img src=x onerror=y&gt;"
        );
        assert!(!html.as_str().contains('<') && !html.as_str().contains('"'));
        // Through every helper that takes text.
        let t = table(&["<th>"], &[], vec![vec![Html::from(hostile)]]);
        assert!(!t.as_str().contains("<script") && !t.as_str().contains("<img"));
        assert!(t.as_str().contains("&lt;th&gt;"));
        let f = facts(vec![("<b>", code(hostile))]);
        assert!(!f.as_str().contains("<script") && !f.as_str().contains("<b>"));
        assert!(!missing(hostile).as_str().contains("<script"));
    }

    #[test]
    fn numbers_read_as_people_write_them() {
        assert_eq!(num(0.005617, 4).as_str(), "0.005617");
        assert_eq!(
            num(7.57e-6, 2).as_str(),
            "7.6&#8202;×&#8202;10<sup>−6</sup>"
        );
        assert_eq!(
            num(-1.5e7, 3).as_str(),
            "−1.50&#8202;×&#8202;10<sup>7</sup>"
        );
        assert_eq!(num(1781.26, 5).as_str(), "1781.3");
        assert_eq!(num(9.9996, 4).as_str(), "10.00");
        assert_eq!(num(f64::INFINITY, 3).as_str(), "∞");
        assert_eq!(num(f64::NAN, 3).as_str(), "n/a");
        assert_eq!(pm(0.2537, 0.01, "m").as_str(), "0.254 ± 0.010\u{a0}m");
        assert_eq!(pm(1080.3, 21.041, "").as_str(), "1080 ± 21");
        assert_eq!(pm(-0.14468, 0.02232, "").as_str(), "−0.145 ± 0.022");
        assert_eq!(
            pm(5.604e-9, 6.1e-12, "/m").as_str(),
            "(5.6040 ± 0.0061)&#8202;×&#8202;10<sup>−9</sup>\u{a0}/m"
        );
        assert_eq!(pm(0.5, 0.0, "").as_str(), "0.50000 ± 0");
        assert_eq!(percent(0.2823).as_str(), "28.2\u{a0}%");
        assert_eq!(int(552_465).as_str(), "552\u{202f}465");
        assert_eq!(int(12).as_str(), "12");
    }
}
