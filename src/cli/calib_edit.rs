//! Editing a sensor calibration file in place (`rodshape calibrate tare --calib FILE`):
//! format-preserving (`toml_edit`: the user's comments, order and layout stay), the old
//! file kept as a new backup (`FILE.bak`, else `FILE.bak.1`, ...: never one written
//! over), the new one written atomically ([`rodshape::files`]), every changed key printed.

use std::path::{Path, PathBuf};

use anyhow::Context;
use rodshape::sensor::mounting::{Calibration, TareSource};
use toml_edit::{Array, DocumentMut, Item, Table, Value};

/// One key set: its dotted name, what it was (as written) and what it is now.
#[derive(Clone, Debug, PartialEq)]
pub struct Change {
    /// `tare.force`, `noise.covariance`, ...
    pub key: String,
    /// The old value as written in the file, `None` when the key was absent.
    pub old: Option<String>,
    /// The new value as written.
    pub new: String,
}

/// The values to set in a calibration file.
#[derive(Clone, Debug, Default)]
pub struct Edits {
    /// `[tare] force`, N, sensor axes.
    pub tare_force: Option<[f64; 3]>,
    /// `[tare] moment`, N·m, sensor axes.
    pub tare_moment: Option<[f64; 3]>,
    /// `[noise] covariance`, sensor axes (replaces a `sigma` there).
    pub noise_covariance: Option<[[f64; 6]; 6]>,
    /// `[tare_source]`: the recording the tare came from and the tare it was mounted with.
    pub tare_source: Option<TareSource>,
}

fn number_array(values: &[f64]) -> Array {
    values.iter().copied().collect()
}

/// The 6 x 6 as an array of rows, one row a line.
fn matrix_array(m: &[[f64; 6]; 6]) -> Array {
    let mut rows = Array::new();
    for r in m {
        rows.push(number_array(r));
    }
    for v in rows.iter_mut() {
        v.decor_mut().set_prefix("\n    ");
    }
    rows.set_trailing("\n");
    rows.set_trailing_comma(true);
    rows
}

/// Sets `table[key] = value`, keeping the key's decoration (a trailing comment) when it
/// was there. Returns the old value's text.
fn set(table: &mut Table, key: &str, value: Value) -> Option<String> {
    match table.get_mut(key).and_then(Item::as_value_mut) {
        Some(old) => {
            let mut bare = old.clone();
            bare.decor_mut().clear();
            let text = bare.to_string().trim().to_owned();
            let decor = old.decor().clone();
            *old = value;
            *old.decor_mut() = decor;
            Some(text)
        }
        None => {
            table.insert(key, toml_edit::value(value));
            None
        }
    }
}

fn table<'a>(doc: &'a mut DocumentMut, name: &str) -> anyhow::Result<&'a mut Table> {
    if !doc.contains_key(name) {
        doc.insert(name, Item::Table(Table::new()));
    }
    doc[name]
        .as_table_mut()
        .with_context(|| format!("`{name}` is not a table"))
}

/// Applies `edits` to the text of a calibration file, keeping everything else as it
/// is; the result is checked as a calibration file. Returns the new text and the changes.
pub fn edit_text(text: &str, edits: &Edits) -> anyhow::Result<(String, Vec<Change>)> {
    let mut doc: DocumentMut = text.parse().context("not a TOML document")?;
    let mut changes = Vec::new();
    let record = |changes: &mut Vec<Change>, key: &str, old: Option<String>, new: &Value| {
        changes.push(Change {
            key: key.to_owned(),
            old,
            new: new.to_string().trim().to_owned(),
        });
    };
    if edits.tare_force.is_some() || edits.tare_moment.is_some() {
        let t = table(&mut doc, "tare")?;
        for (key, v) in [("force", edits.tare_force), ("moment", edits.tare_moment)] {
            if let Some(v) = v {
                let value = Value::Array(number_array(&v));
                let old = set(t, key, value.clone());
                record(&mut changes, &format!("tare.{key}"), old, &value);
            }
        }
    }
    if let Some(c) = &edits.noise_covariance {
        let t = table(&mut doc, "noise")?;
        if let Some(old) = t.remove("sigma") {
            let mut bare = old.clone();
            if let Some(v) = bare.as_value_mut() {
                v.decor_mut().clear();
            }
            changes.push(Change {
                key: "noise.sigma".into(),
                old: Some(bare.to_string().trim().to_owned()),
                new: "(removed: replaced by noise.covariance)".into(),
            });
        }
        let value = Value::Array(matrix_array(c));
        let old = set(t, "covariance", value.clone());
        record(&mut changes, "noise.covariance", old, &value);
    }
    if let Some(src) = &edits.tare_source {
        let fresh = !doc.contains_key("tare_source");
        let t = table(&mut doc, "tare_source")?;
        if fresh {
            t.decor_mut().set_prefix(
                "\n# Written by `rodshape calibrate tare --calib`: the recording the [tare] comes from\n\
                 # and the tare its wrenches were mounted with (a second run on it gives this file again).\n",
            );
        }
        for (key, value) in [
            ("recording", Value::from(src.recording.as_str())),
            ("force", Value::Array(number_array(&src.force))),
            ("moment", Value::Array(number_array(&src.moment))),
        ] {
            let old = set(t, key, value.clone());
            record(&mut changes, &format!("tare_source.{key}"), old, &value);
        }
    }
    let out = doc.to_string();
    Calibration::from_toml_str(&out).context("the edited calibration does not check (a bug: nothing was written)")?;
    Ok((out, changes))
}

/// What [`edit_file`] did.
#[derive(Debug)]
pub struct Edited {
    /// The backup of the old file; `None` when nothing changed (nothing written).
    pub backup: Option<PathBuf>,
    /// The keys set (a key set to the value it had is listed too).
    pub changes: Vec<Change>,
}

/// Edits the calibration file at `path` in place: when the text changes, the old file is
/// kept as a new backup ([`rodshape::files::create_backup`]: `path.bak`, else
/// `path.bak.1`, ...), then the new text is written atomically. An unchanged text is not
/// written at all.
pub fn edit_file(path: &Path, edits: &Edits) -> anyhow::Result<Edited> {
    use rodshape::files;
    let text = files::read_to_string_bounded(path, files::MAX_SMALL_FILE)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let (out, changes) = edit_text(&text, edits).with_context(|| format!("in {}", path.display()))?;
    if out == text {
        return Ok(Edited { backup: None, changes });
    }
    let backup = files::create_backup(path, text.as_bytes())
        .with_context(|| format!("cannot keep a backup of {} (nothing written)", path.display()))?;
    files::write_atomic(path, out.as_bytes()).with_context(|| {
        format!(
            "cannot write {} (it is as it was; its backup is {})",
            path.display(),
            backup.display()
        )
    })?;
    Ok(Edited {
        backup: Some(backup),
        changes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = "# My sensor, mounted on the arm.\n[mounting]\n# the rod leaves along z\nrotation = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]\nsign = \"on-sensor\"  # checked with a push\n\n[tare]\nforce = [0.1, 0.2, 0.3]   # N\nmoment = [0, 0, 0] # N·m\n";

    #[test]
    fn edits_keep_comments_and_layout() {
        let mut cov = [[0.0; 6]; 6];
        for (i, row) in cov.iter_mut().enumerate() {
            row[i] = 1e-4 * (i + 1) as f64;
        }
        cov[0][1] = 2e-5;
        cov[1][0] = 2e-5;
        let edits = Edits {
            tare_force: Some([1.5, -0.25, 3.0]),
            tare_moment: Some([0.001, 0.0, -0.002]),
            noise_covariance: Some(cov),
            tare_source: None,
        };
        let (out, changes) = edit_text(FILE, &edits).unwrap();
        for comment in [
            "# My sensor",
            "# the rod leaves along z",
            "# checked with a push",
            "# N\n",
            "# N·m",
        ] {
            assert!(out.contains(comment), "{comment:?} lost:\n{out}");
        }
        let c = Calibration::from_toml_str(&out).unwrap();
        assert_eq!(c.tare.force, [1.5, -0.25, 3.0]);
        assert_eq!(c.noise.unwrap().covariance.unwrap(), cov);
        assert_eq!(changes.len(), 3);
        assert_eq!(changes[0].key, "tare.force");
        assert_eq!(changes[0].old.as_deref(), Some("[0.1, 0.2, 0.3]"));
        assert_eq!(changes[2].old, None);
        // A sigma given by hand is replaced, and said.
        let with_sigma = format!("{FILE}[noise]\nsigma = [1, 1, 1, 1, 1, 1]\n");
        let (out, changes) = edit_text(&with_sigma, &edits).unwrap();
        assert!(changes.iter().any(|c| c.key == "noise.sigma"));
        assert!(Calibration::from_toml_str(&out).unwrap().noise.unwrap().sigma.is_none());
    }
}
