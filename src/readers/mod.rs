//! Scene readers, one file per on-disk layout. [`load_scene`] detects the layout from the folder
//! (or takes `--format`), and every reader validates what it reads and names the file at fault.

pub mod middlebury2005;

use crate::error::{Error, Result};
use crate::scene::Scene;
use std::path::Path;

/// Every layout mpsim reads. The string form is what `--format` accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// Middlebury 2005 7-view (`view0..6.png`, `disp1.png`, `disp5.png`, `dmin.txt`); metric (mm).
    Middlebury2005,
}

impl Format {
    pub const ALL: &'static [Format] = &[Format::Middlebury2005];

    pub fn name(self) -> &'static str {
        match self {
            Format::Middlebury2005 => "middlebury2005",
        }
    }

    pub fn parse(s: &str) -> Result<Format> {
        Format::ALL.iter().copied().find(|f| f.name() == s).ok_or_else(|| {
            let names: Vec<&str> = Format::ALL.iter().map(|f| f.name()).collect();
            Error::config(format!(
                "unknown scene format '{s}'; known formats: {}",
                names.join(", ")
            ))
        })
    }

    /// Whether `dir` looks like this layout (cheap: file names only).
    fn matches(self, dir: &Path) -> bool {
        match self {
            Format::Middlebury2005 => dir.join("view1.png").is_file() && dir.join("dmin.txt").is_file(),
        }
    }

    fn load(self, dir: &Path) -> Result<Scene> {
        match self {
            Format::Middlebury2005 => middlebury2005::load(dir),
        }
    }
}

/// Detects the layout of `dir`.
pub fn detect(dir: &Path) -> Result<Format> {
    if !dir.is_dir() {
        return Err(Error::invalid(dir, "scene folder does not exist or is not a folder"));
    }
    Format::ALL.iter().copied().find(|f| f.matches(dir)).ok_or_else(|| {
        let names: Vec<&str> = Format::ALL.iter().map(|f| f.name()).collect();
        Error::invalid(
            dir,
            format!(
                "no known scene layout found (looked for: {}); name one with --format",
                names.join(", ")
            ),
        )
    })
}

/// Loads the scene in `dir`, with the layout named by `format` or detected.
pub fn load_scene(dir: &Path, format: Option<&str>) -> Result<Scene> {
    let f = match format {
        Some(name) => Format::parse(name)?,
        None => detect(dir)?,
    };
    let scene = f.load(dir)?;
    if scene.views.is_empty() {
        return Err(Error::invalid(dir, "scene has no views"));
    }
    Ok(scene)
}

/// Reads a whole text file, naming it on failure.
pub(crate) fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::io(path, e))
}

/// Parses every whitespace-separated token of `text` as f64, naming the file and line of a bad one.
pub(crate) fn parse_numbers(path: &Path, text: &str) -> Result<Vec<f64>> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        for tok in line.split_whitespace() {
            let v: f64 = tok
                .parse()
                .map_err(|_| Error::parse(path, i + 1, format!("'{tok}' is not a number")))?;
            if !v.is_finite() {
                return Err(Error::parse(path, i + 1, format!("non-finite value '{tok}'")));
            }
            out.push(v);
        }
    }
    Ok(out)
}
