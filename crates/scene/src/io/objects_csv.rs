//! `objects.csv`: what each object id of a scene stands for, to join depth-map ids back to the
//! GIS layer.
//!
//! Columns `id,kind,source,feature_id,base_z,top_z,footprint_area_m2`, header required, one
//! row per object. `kind` is `terrain`, `building` or `added`; heights are metres in the
//! scene's vertical reference, the area square metres. An empty field is "none"; a quoted
//! empty field (`""`) is an empty text. Fields with commas, quotes or line breaks are quoted
//! with `"` and inner quotes doubled (RFC 4180).

use std::path::Path;

use super::{read_error, write_atomic, write_error};
use crate::error::SceneError;
use crate::mesh::{ObjectInfo, ObjectKind, NO_OBJECT};

const HEADER: [&str; 7] = [
    "id",
    "kind",
    "source",
    "feature_id",
    "base_z",
    "top_z",
    "footprint_area_m2",
];

fn kind_name(kind: ObjectKind) -> &'static str {
    match kind {
        ObjectKind::Terrain => "terrain",
        ObjectKind::Building => "building",
        ObjectKind::Added => "added",
    }
}

/// A text field, quoted when it must be, and always when empty so it reads back as text.
fn quote(text: &str) -> String {
    if text.is_empty() || text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_string()
    }
}

/// Numbers in Rust's shortest round-trip form, so they read back to the same `f64`.
fn number(value: Option<f64>) -> String {
    value.map(|v| v.to_string()).unwrap_or_default()
}

/// Writes the object table atomically.
pub fn write_objects_csv(objects: &[ObjectInfo], path: &Path) -> Result<(), SceneError> {
    let mut text = HEADER.join(",");
    text.push('\n');
    for o in objects {
        if let Some(v) = [o.base_z, o.top_z, o.footprint_area_m2]
            .into_iter()
            .flatten()
            .find(|v| !v.is_finite())
        {
            return Err(write_error(
                path,
                format!("object {} has a non-finite value {v}", o.id),
            ));
        }
        let row = [
            o.id.to_string(),
            kind_name(o.kind).to_string(),
            quote(&o.source),
            o.feature_id.as_deref().map(quote).unwrap_or_default(),
            number(o.base_z),
            number(o.top_z),
            number(o.footprint_area_m2),
        ];
        text.push_str(&row.join(","));
        text.push('\n');
    }
    write_atomic(path, text.as_bytes())
}

/// One parsed field: its text and whether it was quoted.
#[derive(Debug)]
struct Field {
    text: String,
    quoted: bool,
}

/// Splits CSV text into records of fields (RFC 4180: quoted fields may hold commas, doubled
/// quotes and line breaks). Returns the 1-based line each record starts on.
fn parse_records(text: &str) -> Result<Vec<(usize, Vec<Field>)>, String> {
    let mut records = Vec::new();
    let mut chars = text.chars().peekable();
    let mut line = 1;
    while chars.peek().is_some() {
        let start_line = line;
        let mut fields = Vec::new();
        loop {
            let mut field = Field {
                text: String::new(),
                quoted: false,
            };
            if chars.peek() == Some(&'"') {
                chars.next();
                field.quoted = true;
                loop {
                    match chars.next() {
                        Some('"') if chars.peek() == Some(&'"') => {
                            chars.next();
                            field.text.push('"');
                        }
                        Some('"') => break,
                        Some(c) => {
                            if c == '\n' {
                                line += 1;
                            }
                            field.text.push(c);
                        }
                        None => {
                            return Err(format!("line {start_line}: unterminated quoted field"))
                        }
                    }
                }
            }
            while let Some(&c) = chars.peek() {
                if c == ',' || c == '\n' || c == '\r' {
                    break;
                }
                if field.quoted {
                    return Err(format!("line {line}: text after a closing quote"));
                }
                field.text.push(c);
                chars.next();
            }
            fields.push(field);
            match chars.next() {
                Some(',') => continue,
                Some('\r') if chars.peek() == Some(&'\n') => {
                    chars.next();
                }
                _ => {}
            }
            line += 1;
            break;
        }
        // Blank lines (a trailing newline pair, say) carry no record.
        if !(fields.len() == 1 && fields[0].text.is_empty() && !fields[0].quoted) {
            records.push((start_line, fields));
        }
    }
    Ok(records)
}

/// Reads an object table written by [`write_objects_csv`] (or by hand, with the same header).
/// Ids must be unique and > 0, numbers finite.
pub fn read_objects_csv(path: &Path) -> Result<Vec<ObjectInfo>, SceneError> {
    let text = std::fs::read_to_string(path).map_err(|e| read_error(path, e.to_string()))?;
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let records = parse_records(text).map_err(|e| read_error(path, e))?;
    let Some(((_, header), rows)) = records.split_first() else {
        return Err(read_error(path, "empty file: expected a header line"));
    };
    let names: Vec<&str> = header.iter().map(|f| f.text.trim()).collect();
    if names != HEADER {
        return Err(read_error(
            path,
            format!(
                "line 1: expected the header '{}', got '{}'",
                HEADER.join(","),
                names.join(",")
            ),
        ));
    }
    let mut objects: Vec<ObjectInfo> = Vec::with_capacity(rows.len());
    for (line, fields) in rows {
        let object =
            parse_row(fields).map_err(|e| read_error(path, format!("line {line}: {e}")))?;
        if objects.iter().any(|o| o.id == object.id) {
            return Err(read_error(
                path,
                format!("line {line}: object id {} appears twice", object.id),
            ));
        }
        objects.push(object);
    }
    Ok(objects)
}

fn parse_row(fields: &[Field]) -> Result<ObjectInfo, String> {
    if fields.len() != HEADER.len() {
        return Err(format!(
            "{} fields, expected {}",
            fields.len(),
            HEADER.len()
        ));
    }
    let id: u32 = fields[0]
        .text
        .trim()
        .parse()
        .map_err(|_| format!("id '{}' is not a positive integer", fields[0].text))?;
    if id == NO_OBJECT {
        return Err("id 0 is reserved for 'no object'".into());
    }
    let kind = match fields[1].text.trim() {
        "terrain" => ObjectKind::Terrain,
        "building" => ObjectKind::Building,
        "added" => ObjectKind::Added,
        other => {
            return Err(format!(
                "kind '{other}' is not one of terrain, building, added"
            ))
        }
    };
    let optional_text = |f: &Field| (f.quoted || !f.text.is_empty()).then(|| f.text.clone());
    let optional_number = |f: &Field, name: &str| -> Result<Option<f64>, String> {
        let t = f.text.trim();
        if t.is_empty() {
            return Ok(None);
        }
        match t.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(Some(v)),
            _ => Err(format!("{name} '{t}' is not a finite number")),
        }
    };
    Ok(ObjectInfo {
        id,
        kind,
        source: fields[2].text.clone(),
        feature_id: optional_text(&fields[3]),
        base_z: optional_number(&fields[4], "base_z")?,
        top_z: optional_number(&fields[5], "top_z")?,
        footprint_area_m2: optional_number(&fields[6], "footprint_area_m2")?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoted_fields_keep_commas_quotes_and_line_breaks() {
        let records = parse_records("a,\"b,\"\"c\"\"\nd\",,\"\"\r\nx,y,z,w\n").unwrap();
        assert_eq!(records.len(), 2);
        let (line, fields) = &records[0];
        assert_eq!(*line, 1);
        assert_eq!(fields[1].text, "b,\"c\"\nd");
        assert!(!fields[2].quoted && fields[2].text.is_empty());
        assert!(fields[3].quoted && fields[3].text.is_empty());
        assert_eq!(records[1].0, 3);
    }

    #[test]
    fn broken_quotes_are_errors_with_the_line() {
        assert!(parse_records("a,\"b\n").unwrap_err().contains("line 1"));
        assert!(parse_records("x\n\"a\"b\n").unwrap_err().contains("line 2"));
    }
}
