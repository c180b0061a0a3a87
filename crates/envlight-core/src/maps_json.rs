//! The `maps.json` index of a map folder (written by `envlight convolve`, the web app's export and
//! the Python package's `Maps.save`): which file holds which lobe (paper §3.2's irradiance and Phong
//! maps). One parser for every reader (`render`, `export`, fuzzing), with the checks a folder from
//! elsewhere needs: bounded size and entry count, valid lobes, file names that stay in the folder,
//! one irradiance map, no lobe listed twice with different files.

use crate::Lobe;

/// Largest maps.json accepted (envlight writes a few kB; per-lobe reports stay far below this).
pub const MAX_BYTES: usize = 16 << 20;

/// Most lobe entries accepted.
pub const MAX_LOBES: usize = 256;

/// One lobe and the file (a plain name in the folder) that holds its map.
#[derive(Clone, Debug, PartialEq)]
pub struct LobeFile {
    /// The lobe.
    pub lobe: Lobe,
    /// File name inside the folder.
    pub file: String,
}

/// What a maps.json says about its folder.
#[derive(Clone, Debug)]
pub struct MapsIndex {
    /// Lobes in file order, irradiance included.
    pub lobes: Vec<LobeFile>,
    /// `output.frame` if present ("z-up" for envlight's own folders).
    pub frame: Option<String>,
    /// The whole document (reports, method, input) for callers that want more.
    pub json: serde_json::Value,
}

/// Why a maps.json was refused.
#[derive(Debug, thiserror::Error)]
pub enum MapsJsonError {
    /// Above [`MAX_BYTES`].
    #[error("{0} bytes, more than the {MAX_BYTES} accepted for a maps.json")]
    TooLarge(usize),
    /// Not JSON.
    #[error("not valid JSON ({0})")]
    Json(String),
    /// JSON, but not a maps index.
    #[error("{0}")]
    Invalid(String),
}

impl MapsIndex {
    /// The irradiance map's file.
    pub fn irradiance_file(&self) -> &str {
        self.lobes
            .iter()
            .find(|l| l.lobe == Lobe::Irradiance)
            .map(|l| l.file.as_str())
            .expect("parse guarantees an irradiance entry")
    }

    /// The Phong lobes' (shininess, file) in file order.
    pub fn phong(&self) -> impl Iterator<Item = (f64, &str)> {
        self.lobes.iter().filter_map(|l| match l.lobe {
            Lobe::Phong { shininess } => Some((shininess, l.file.as_str())),
            Lobe::Irradiance => None,
        })
    }
}

/// True for a name that stays inside its folder on every platform.
fn plain_name(f: &str) -> bool {
    !f.is_empty() && f.len() <= 255 && !f.starts_with('.') && !f.contains(['/', '\\', '\0', ':'])
}

/// Parses and checks a maps.json.
pub fn parse(text: &str) -> Result<MapsIndex, MapsJsonError> {
    if text.len() > MAX_BYTES {
        return Err(MapsJsonError::TooLarge(text.len()));
    }
    let json: serde_json::Value =
        serde_json::from_str(text).map_err(|e| MapsJsonError::Json(e.to_string()))?;
    let bad = |m: String| Err(MapsJsonError::Invalid(m));
    let Some(list) = json.get("lobes").and_then(|l| l.as_array()) else {
        return bad("no \"lobes\" list (not written by envlight convolve)".into());
    };
    if list.len() > MAX_LOBES {
        return bad(format!(
            "{} lobe entries, more than the {MAX_LOBES} accepted",
            list.len()
        ));
    }
    let mut lobes: Vec<LobeFile> = Vec::with_capacity(list.len());
    for (i, e) in list.iter().enumerate() {
        let Some(lv) = e.get("lobe") else {
            return bad(format!("lobe entry {i} has no \"lobe\""));
        };
        let lobe: Lobe = match serde_json::from_value(lv.clone()) {
            Ok(l) => l,
            Err(err) => return bad(format!("lobe entry {i}: {err}")),
        };
        if let Lobe::Phong { shininess } = lobe {
            if !(shininess.is_finite() && shininess >= 0.0) {
                return bad(format!("lobe entry {i}: shininess {shininess} is not ≥ 0"));
            }
        }
        let Some(file) = e.get("file").and_then(|f| f.as_str()) else {
            return bad(format!("lobe entry {i} has no \"file\""));
        };
        if !plain_name(file) {
            return bad(format!(
                "lobe entry {i}: file '{}' must be a plain name in the folder",
                file.chars().take(80).collect::<String>()
            ));
        }
        if let Some(prev) = lobes.iter().find(|l| l.lobe == lobe) {
            if prev.file != file {
                return bad(format!(
                    "lobe entry {i} lists {} again, in '{file}' besides '{}'",
                    lobe.file_stem(),
                    prev.file
                ));
            }
            continue;
        }
        lobes.push(LobeFile {
            lobe,
            file: file.to_string(),
        });
    }
    if !lobes.iter().any(|l| l.lobe == Lobe::Irradiance) {
        return bad("no irradiance map listed".into());
    }
    let frame = json
        .get("output")
        .and_then(|o| o.get("frame"))
        .and_then(|f| f.as_str())
        .map(str::to_string);
    Ok(MapsIndex { lobes, frame, json })
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"{"lobes":[{"lobe":{"kind":"irradiance"},"file":"irradiance.exr"},
        {"lobe":{"kind":"phong","shininess":20.0},"file":"specular_s20.exr"}],
        "output":{"frame":"z-up"}}"#;

    #[test]
    fn reads_envlights_own_index() {
        let m = parse(GOOD).unwrap();
        assert_eq!(m.irradiance_file(), "irradiance.exr");
        assert_eq!(
            m.phong().collect::<Vec<_>>(),
            vec![(20.0, "specular_s20.exr")]
        );
        assert_eq!(m.frame.as_deref(), Some("z-up"));
    }

    #[test]
    fn refuses_what_a_hostile_folder_could_hold() {
        let cases = [
            ("[]", "lobes"),
            ("{\"lobes\":[]}", "irradiance"),
            ("not json", "JSON"),
            (
                r#"{"lobes":[{"lobe":{"kind":"irradiance"},"file":"../x.exr"}]}"#,
                "plain",
            ),
            (
                r#"{"lobes":[{"lobe":{"kind":"irradiance"},"file":"/etc/x"}]}"#,
                "plain",
            ),
            (
                r#"{"lobes":[{"lobe":{"kind":"irradiance"},"file":"c:x"}]}"#,
                "plain",
            ),
            (r#"{"lobes":[{"lobe":{"kind":"irradiance"}}]}"#, "file"),
            (
                r#"{"lobes":[{"lobe":{"kind":"disco"},"file":"a.exr"}]}"#,
                "lobe entry 0",
            ),
            (
                r#"{"lobes":[{"lobe":{"kind":"phong","shininess":-1},"file":"a.exr"}]}"#,
                "shininess",
            ),
            (
                r#"{"lobes":[{"lobe":{"kind":"irradiance"},"file":"a.exr"},{"lobe":{"kind":"irradiance"},"file":"b.exr"}]}"#,
                "again",
            ),
        ];
        for (text, want) in cases {
            let e = parse(text).expect_err(text).to_string();
            assert!(e.contains(want), "{text}: {e}");
        }
        let many = format!(
            "{{\"lobes\":[{}]}}",
            vec![r#"{"lobe":{"kind":"irradiance"},"file":"a.exr"}"#; MAX_LOBES + 1].join(",")
        );
        assert!(parse(&many).unwrap_err().to_string().contains("entries"));
        assert!(matches!(
            parse(&" ".repeat(MAX_BYTES + 1)),
            Err(MapsJsonError::TooLarge(_))
        ));
    }
}
