//! Result tables of `mpsim eval`: one row per run (named by `--label`), printed as Markdown and
//! written as CSV/JSON, optionally appended to an existing file so runs can be compared.

use crate::error::{Error, Result};
use crate::eval::cloud_metrics::{CloudMetrics, Outliers};
use crate::eval::depth_eval::DepthEvaluation;
use crate::table::Table;
use std::path::Path;

fn num(v: f64, decimals: usize) -> String {
    if v.is_finite() {
        format!("{v:.decimals$}")
    } else {
        "n/a".into()
    }
}

fn pct(share: f64) -> String {
    num(100.0 * share, 3)
}

/// A number without trailing zeros, at most 6 decimals ("0.01", "5", "1315.164835").
fn short(v: f64) -> String {
    let s = format!("{v:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s.is_empty() || s == "-" {
        "0".into()
    } else {
        s.to_string()
    }
}

fn unit_suffix(unit: &str) -> String {
    if unit.is_empty() || unit == "arbitrary" {
        String::new()
    } else {
        format!(" [{unit}]")
    }
}

/// One row per evaluation; all must share plane steps and thresholds (the header).
pub fn depth_table(rows: &[(&str, &DepthEvaluation)]) -> Table {
    let Some((_, first)) = rows.first() else {
        return Table::new(Vec::<String>::new());
    };
    let u = unit_suffix(&first.unit);
    let mut headers: Vec<String> = vec![
        "label".into(),
        "ref".into(),
        "size".into(),
        "scale".into(),
        "planes".into(),
        "GT px".into(),
        "coverage %".into(),
        format!("MAE{u}"),
        format!("RMSE{u}"),
        format!("median{u}"),
        "mean Δplane".into(),
    ];
    for (k, _) in &first.metrics.within_planes {
        headers.push(format!("≤{} plane{} %", short(*k), if *k == 1.0 { "" } else { "s" }));
    }
    for (t, _) in &first.metrics.within_abs {
        headers.push(format!(
            "≤{}{} %",
            short(*t),
            if u.is_empty() {
                String::new()
            } else {
                format!(" {}", first.unit)
            }
        ));
    }
    for (pc, _) in &first.metrics.within_rel {
        headers.push(format!("≤{}% of depth %", short(*pc)));
    }
    let mut table = Table::new(headers);
    for (label, e) in rows {
        let m = &e.metrics;
        let mut row = vec![
            label.to_string(),
            e.reference.clone(),
            format!("{}×{}", m.width, m.height),
            short(e.scale),
            e.planes
                .as_ref()
                .map(|p| p.len().to_string())
                .unwrap_or_else(|| "n/a".into()),
            m.gt_pixels.to_string(),
            pct(m.coverage),
            num(m.mae, 4),
            num(m.rmse, 4),
            num(m.median_abs, 4),
            m.mean_plane_error.map(|v| num(v, 4)).unwrap_or_else(|| "n/a".into()),
        ];
        row.extend(m.within_planes.iter().map(|(_, s)| pct(*s)));
        row.extend(m.within_abs.iter().map(|(_, s)| pct(*s)));
        row.extend(m.within_rel.iter().map(|(_, s)| pct(*s)));
        table.push(row);
    }
    table
}

/// The footnote printed under a depth table.
pub fn depth_notes(e: &DepthEvaluation) -> Vec<String> {
    let mut notes = vec![
        "MAE/RMSE/median and mean Δplane: over pixels where GT and prediction are both valid. \
         ≤ shares: over all GT-valid pixels; pixels without a valid prediction count as misses."
            .to_string(),
    ];
    if let Some(p) = &e.planes {
        let r = p.range();
        notes.push(format!(
            "Plane steps: {} planes uniform in inverse depth, {} .. {} ({}).",
            p.len(),
            short(r.min),
            short(r.max),
            e.planes_source
        ));
    }
    notes.extend(e.notes.iter().cloned());
    notes
}

pub fn cloud_table(rows: &[(&str, &CloudMetrics)], unit: &str) -> Table {
    let u = unit_suffix(unit);
    let max = rows.first().map(|(_, m)| short(m.max_dist)).unwrap_or_default();
    let headers: Vec<String> = vec![
        "label".into(),
        "points".into(),
        "reduced".into(),
        "in mask".into(),
        "GT points".into(),
        "GT evaluated".into(),
        format!("accuracy mean{u}"),
        format!("accuracy median{u}"),
        format!("completeness mean{u}"),
        format!("completeness median{u}"),
        format!("overall{u}"),
        format!("acc <{max} %"),
        format!("comp <{max} %"),
    ];
    let mut table = Table::new(headers);
    for (label, m) in rows {
        table.push([
            label.to_string(),
            m.data_points.to_string(),
            m.reduced_points.to_string(),
            m.data_in_mask.to_string(),
            m.gt_points.to_string(),
            m.gt_evaluated.to_string(),
            num(m.accuracy.mean, 4),
            num(m.accuracy.median, 4),
            num(m.completeness.mean, 4),
            num(m.completeness.median, 4),
            num(m.overall, 4),
            pct(m.accuracy.inlier_share),
            pct(m.completeness.inlier_share),
        ]);
    }
    table
}

pub fn cloud_notes(m: &CloudMetrics, density: f64, masked: bool, plane: bool) -> Vec<String> {
    let outliers = match m.outliers {
        Outliers::Discard => format!(
            "distances ≥ {} left out of mean/median (official DTU)",
            short(m.max_dist)
        ),
        Outliers::Clamp => format!("distances clamped at {}", short(m.max_dist)),
    };
    vec![format!(
        "DTU protocol: reconstruction reduced to {} minimum spacing; accuracy over reduced points {}; \
         completeness over GT points{}; {outliers}; '<{}' shares are over all evaluated points.",
        short(density),
        if masked { "inside the ObsMask" } else { "(no ObsMask)" },
        if plane {
            " above the ground plane"
        } else {
            " (no ground plane)"
        },
        short(m.max_dist)
    )]
}

/// Writes `table` to `path` (CSV, or JSON by extension); with `append`, rows already in the
/// file come first (their columns must be the same).
pub fn write_table(path: &Path, table: &Table, append: bool) -> Result<()> {
    let mut out = table.clone();
    if append && path.is_file() {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let existing = if path.extension().is_some_and(|e| e == "json") {
            parse_json_rows(path, &text, &table.headers)?
        } else {
            parse_csv(path, &text)?
        };
        if existing.headers != table.headers {
            return Err(Error::invalid(
                path,
                format!(
                    "cannot append: its columns ({}) differ from this run's ({})",
                    existing.headers.join(", "),
                    table.headers.join(", ")
                ),
            ));
        }
        out.rows = existing.rows.into_iter().chain(table.rows.iter().cloned()).collect();
    }
    out.write(path)
}

/// Parses the CSV `Table::to_csv` writes (RFC 4180 quoting).
pub fn parse_csv(path: &Path, text: &str) -> Result<Table> {
    let mut records: Vec<Vec<String>> = Vec::new();
    let (mut field, mut record, mut quoted, mut at_start) = (String::new(), Vec::new(), false, true);
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (true, '"') if chars.peek() == Some(&'"') => {
                chars.next();
                field.push('"');
            }
            (true, '"') => quoted = false,
            (true, c) => field.push(c),
            (false, '"') if at_start => quoted = true,
            (false, ',') => {
                record.push(std::mem::take(&mut field));
                at_start = true;
                continue;
            }
            (false, '\n') => {
                record.push(std::mem::take(&mut field));
                records.push(std::mem::take(&mut record));
                at_start = true;
                continue;
            }
            (false, '\r') => {}
            (false, c) => field.push(c),
        }
        at_start = false;
    }
    if quoted {
        return Err(Error::parse(path, records.len() + 1, "unterminated quoted field"));
    }
    if !field.is_empty() || !record.is_empty() {
        record.push(field);
        records.push(record);
    }
    let mut it = records.into_iter();
    let headers = it.next().ok_or_else(|| Error::invalid(path, "empty CSV file"))?;
    let mut table = Table::new(headers);
    for (i, row) in it.enumerate() {
        if row.len() != table.headers.len() {
            return Err(Error::parse(
                path,
                i + 2,
                format!("{} fields, the header has {}", row.len(), table.headers.len()),
            ));
        }
        table.rows.push(row);
    }
    Ok(table)
}

/// Rows of a JSON array of objects, in the column order `headers` (the keys must be exactly those).
fn parse_json_rows(path: &Path, text: &str, headers: &[String]) -> Result<Table> {
    let rows: Vec<serde_json::Map<String, serde_json::Value>> = serde_json::from_str(text)
        .map_err(|e| Error::parse(path, e.line(), format!("not a JSON array of result rows: {e}")))?;
    let mut table = Table::new(headers.to_vec());
    for (i, obj) in rows.into_iter().enumerate() {
        let mut keys: Vec<&String> = obj.keys().collect();
        keys.sort();
        let mut want: Vec<&String> = headers.iter().collect();
        want.sort();
        if keys != want {
            let found: Vec<&str> = obj.keys().map(String::as_str).collect();
            return Err(Error::invalid(
                path,
                format!(
                    "cannot append: row {} has columns ({}) that differ from this run's ({})",
                    i + 1,
                    found.join(", "),
                    headers.join(", ")
                ),
            ));
        }
        table.rows.push(
            headers
                .iter()
                .map(|h| match &obj[h] {
                    serde_json::Value::String(s) => s.clone(),
                    other => other.to_string(),
                })
                .collect(),
        );
    }
    Ok(table)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_round_trip_and_append() {
        let dir = tempfile::tempdir().unwrap();
        let mut t = Table::new(["label", "value"]);
        t.push(["a, \"quoted\"", "1"]);
        let back = parse_csv(Path::new("t.csv"), &t.to_csv()).unwrap();
        assert_eq!(back.rows, t.rows);
        for name in ["r.csv", "r.json"] {
            let p = dir.path().join(name);
            write_table(&p, &t, true).unwrap();
            let mut u = Table::new(["label", "value"]);
            u.push(["b", "2"]);
            write_table(&p, &u, true).unwrap();
            let text = std::fs::read_to_string(&p).unwrap();
            assert!(text.contains("quoted") && text.contains('b'), "{text}");
            let other = Table::new(["label", "other"]);
            let e = write_table(&p, &other, true).unwrap_err().to_string();
            assert!(e.contains(name) && e.contains("cannot append"), "{e}");
        }
        let csv = std::fs::read_to_string(dir.path().join("r.csv")).unwrap();
        assert_eq!(csv, "label,value\n\"a, \"\"quoted\"\"\",1\nb,2\n");
    }
}
