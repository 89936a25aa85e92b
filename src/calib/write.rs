//! `--write-config FILE`: set calibration keys in a config file in place,
//! keeping the rest of the file (comments, order, other keys) as it was,
//! and refuse to write anything that does not validate as a config.

use std::path::Path;

use toml_edit::{Array, DocumentMut, InlineTable, Item, Table, Value};

use super::CalibError;
use crate::config::Config;

/// A float array value.
pub fn floats(v: &[f64]) -> Value {
    Value::Array(v.iter().copied().collect::<Array>())
}

/// A 3×3 matrix as an array of row arrays.
pub fn matrix(m: &[[f64; 3]; 3]) -> Value {
    Value::Array(m.iter().map(|r| floats(r)).collect::<Array>())
}

/// `{ matrix = [[..], [..], [..]] }`.
pub fn rotation_matrix(m: &[[f64; 3]; 3]) -> Value {
    let mut t = InlineTable::new();
    t.insert("matrix", matrix(m));
    Value::InlineTable(t)
}

/// `{ key = { a = .., b = .. } }` style nested inline table.
pub fn inline(pairs: &[(&str, Value)]) -> Value {
    let mut t = InlineTable::new();
    for (k, v) in pairs {
        t.insert(*k, v.clone());
    }
    Value::InlineTable(t)
}

/// Set each dotted key (`camera.intrinsics.fx`) to its value in `text`;
/// missing tables are created. Returns the new text.
pub fn set_keys(text: &str, origin: &str, edits: &[(&str, Value)]) -> Result<String, CalibError> {
    let mut doc: DocumentMut =
        text.parse()
            .map_err(|e: toml_edit::TomlError| CalibError::Invalid {
                what: origin.to_string(),
                reason: format!("not valid TOML: {e}"),
            })?;
    for (path, value) in edits {
        let parts: Vec<&str> = path.split('.').collect();
        let (last, tables) = parts.split_last().ok_or_else(|| CalibError::Invalid {
            what: "config key".into(),
            reason: "empty key".into(),
        })?;
        let mut table: &mut Table = doc.as_table_mut();
        for (i, t) in tables.iter().enumerate() {
            let entry = table.entry(t).or_insert_with(|| {
                let mut nt = Table::new();
                nt.set_implicit(true);
                Item::Table(nt)
            });
            table = entry.as_table_mut().ok_or_else(|| CalibError::Invalid {
                what: format!("{origin}: key {}", tables[..=i].join(".")),
                reason: "is not a table; cannot set calibration keys under it".into(),
            })?;
        }
        table.insert(last, Item::Value(value.clone()));
    }
    Ok(doc.to_string())
}

/// Set `edits` in the config file at `path` (created if missing), check
/// that the result is a valid config, and replace the file atomically.
pub fn update_config_file(path: &Path, edits: &[(&str, Value)]) -> Result<Config, CalibError> {
    let origin = path.display().to_string();
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(source) => {
            return Err(CalibError::Io {
                path: origin,
                source,
            });
        }
    };
    let new = set_keys(&text, &origin, edits)?;
    let config = Config::from_str(&new, &origin)?;
    let tmp = path.with_extension("toml.tmp");
    let io = |source| CalibError::Io {
        path: tmp.display().to_string(),
        source,
    };
    std::fs::write(&tmp, &new).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(|source| CalibError::Io {
        path: origin.clone(),
        source,
    })?;
    Ok(config)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_comments_and_other_keys() {
        let text = "# my robot\n[servo]\nbackend = \"serial\" # U2D2\n";
        let out = set_keys(
            text,
            "t.toml",
            &[
                ("camera.intrinsics.fx", Value::from(700.5)),
                ("robot.camera_mount.translation", floats(&[0.1, 0.2, 0.3])),
            ],
        )
        .unwrap();
        assert!(
            out.contains("# my robot") && out.contains("# U2D2"),
            "{out}"
        );
        assert!(
            out.contains("[camera.intrinsics]") && out.contains("fx = 700.5"),
            "{out}"
        );
        let again = set_keys(
            &out,
            "t.toml",
            &[("camera.intrinsics.fx", Value::from(701.0))],
        )
        .unwrap();
        assert!(
            again.contains("fx = 701.0") && !again.contains("700.5"),
            "{again}"
        );
        let bad = set_keys("servo = 3\n", "t.toml", &[("servo.port", Value::from("x"))]);
        assert!(bad.is_err());
    }

    #[test]
    fn refuses_to_write_an_invalid_config() {
        let dir = std::env::temp_dir().join(format!("ibvsd-write-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("c.toml");
        std::fs::write(&p, "").unwrap();
        // fx alone (without fy, u0 ...) is an incomplete intrinsics table.
        let r = update_config_file(&p, &[("camera.intrinsics.fx", Value::from(700.0))]);
        assert!(r.is_err());
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
