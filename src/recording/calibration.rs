//! The sample format `rodshape calibrate` reads (JSON lines; calib/IDENTIFICATION.md),
//! and the daemon's recordings as samples.
//!
//! Line 1 may be a header, every other non-blank line is one sample:
//!
//! ```text
//! {"rodshape_recording": 1, "length": 1.0, "marker_s": [0.25, 0.5, 0.75, 1.0]}
//! {"t": 0.0, "wrench": [0, 1, 0, 0, 0, 0.5], "tip": {"position": [0.9, 0.3, 0], "rotation": [1,0,0, 0,1,0, 0,0,1]}}
//! {"wrench": [...], "positions": [[0,0,0], ...], "rotations": [[1,0,0,0,1,0,0,0,1], ...]}
//! {"wrench": [...], "markers": [[0.25,0,0], ...]}
//! {"wrench": [...], "actuation": [10.0, 0.0, 1.5], "tip": {"position": [...]}}
//! ```
//!
//! Units SI, everything in the base frame (docs/MODEL.md, frames and signs): `wrench` is
//! `[fx, fy, fz, mx, my, mz]` the rod applies to its base, moment about p0. Rotations
//! are row-major 3x3 (9 numbers) with the local axes as columns; a tip rotation may
//! also be three rows `[[r00, r01, r02], [...], [...]]` as `rodshape shape` prints it.
//! `actuation` is the sample's value of each `[[actuator]]` of the rod, in file order
//! (a tendon's tension in N, a chamber's value in the unit its `curvature` is per).
//! Unknown keys are errors (new keys come with a new version number).

use std::path::{Path, PathBuf};

use crate::BaseWrench;
use crate::identify::{MarkerSample, ShapeSample, TipSample};
use crate::shape::RodShape;
use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

/// The format version this build reads and writes.
pub const VERSION: u32 = 1;

/// Why a recording could not be read as samples, or a sample lacks what is asked of it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SampleError {
    /// The header line is not a header.
    #[error("line {line}: bad header")]
    BadHeader {
        /// The line, 1-based.
        line: usize,
        /// What the JSON reader said.
        #[source]
        source: serde_json::Error,
    },
    /// The header names another format version.
    #[error("line {line}: recording format version {found} (this rodshape reads version {VERSION})")]
    Version {
        /// The line, 1-based.
        line: usize,
        /// The version the header names.
        found: u32,
    },
    /// A line is not a sample.
    #[error("line {line}: not a sample (expected an object with \"wrench\": [6 numbers], see calib/IDENTIFICATION.md)")]
    NotASample {
        /// The line, 1-based.
        line: usize,
        /// What the JSON reader said.
        #[source]
        source: serde_json::Error,
    },
    /// A sample's wrench has a NaN or an infinity.
    #[error("line {line}: wrench {wrench:?} has a value that is not finite")]
    NonFiniteWrench {
        /// The line, 1-based.
        line: usize,
        /// The wrench.
        wrench: [f64; 6],
    },
    /// A daemon recording's raw wrench has a NaN or an infinity.
    #[error("raw sample {index} (seq {seq}): wrench {wrench:?} has a value that is not finite")]
    NonFiniteRawWrench {
        /// The raw sample's place in the recording, 1-based.
        index: usize,
        /// Its sequence number.
        seq: u64,
        /// The wrench.
        wrench: [f64; 6],
    },
    /// No sample at all.
    #[error("the recording has no samples")]
    NoSamples,
    /// A daemon recording that could not be read.
    #[error(transparent)]
    Recording(#[from] super::RecordingError),
    /// A daemon recording whose header's rod is not a rod.
    #[error("the recording header's rod")]
    HeaderRod(#[source] crate::rod::RodError),
    /// The file could not be read.
    #[error("cannot read recording {}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The system's error.
        #[source]
        source: std::io::Error,
    },
    /// What was wrong in a recording file.
    #[error("in recording {}", path.display())]
    In {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        #[source]
        source: Box<SampleError>,
    },
    /// A shape with as many positions as rotations, at least 2, it is not.
    #[error("line {line}: {positions} positions and {rotations} rotations: a shape needs as many of each, at least 2")]
    ShapeSizes {
        /// The line, 1-based.
        line: usize,
        /// Positions given.
        positions: usize,
        /// Rotations given.
        rotations: usize,
    },
    /// Positions without rotations or the other way round.
    #[error("line {line}: a full shape needs both \"positions\" and \"rotations\"")]
    HalfShape {
        /// The line, 1-based.
        line: usize,
    },
    /// A sample without the full shape asked for.
    #[error("line {line}: no full shape (\"positions\" and \"rotations\")")]
    NoShape {
        /// The line, 1-based.
        line: usize,
    },
    /// A sample without the tip asked for.
    #[error("line {line}: no \"tip\"")]
    NoTip {
        /// The line, 1-based.
        line: usize,
    },
    /// Markers, but no marker arc lengths in the header.
    #[error("markers need the header's \"marker_s\" (arc length of each marker, m)")]
    NoMarkerArcLengths,
    /// A sample without the markers asked for.
    #[error("line {line}: no \"markers\"")]
    NoMarkers {
        /// The line, 1-based.
        line: usize,
    },
    /// A sample without the actuation values asked for.
    #[error("line {line}: no \"actuation\" (one value per [[actuator]] of the rod, in file order)")]
    NoActuation {
        /// The line, 1-based.
        line: usize,
    },
    /// A sample whose actuation values are not one per actuator, or not finite.
    #[error("line {line}: \"actuation\" {values:?}: {problem}")]
    BadActuation {
        /// The line, 1-based.
        line: usize,
        /// The values.
        values: Vec<f64>,
        /// What is wrong.
        problem: String,
    },
}

impl SampleError {
    /// This error in the file `path`.
    fn in_file(self, path: &Path) -> Self {
        SampleError::In {
            path: path.to_path_buf(),
            source: Box::new(self),
        }
    }
}

/// The header line.
#[derive(Clone, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Header {
    /// Format version (1).
    pub rodshape_recording: u32,
    /// Rod length, m (used when no rod file is given).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length: Option<f64>,
    /// Arc length of each marker from the base, m, increasing (needed with `markers`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub marker_s: Option<Vec<f64>>,
    /// Free text: where the recording comes from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
}

/// A rotation: 9 numbers row-major, or three rows.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(untagged)]
pub enum Rotation {
    /// `[r00, r01, r02, r10, ..., r22]`.
    Flat([f64; 9]),
    /// `[[r00, r01, r02], [r10, r11, r12], [r20, r21, r22]]`.
    Rows([[f64; 3]; 3]),
}

impl Rotation {
    /// The matrix (glam is column-major: transpose of the rows).
    pub fn matrix(&self) -> DMat3 {
        match self {
            Rotation::Flat(a) => DMat3::from_cols_array(a).transpose(),
            Rotation::Rows(r) => DMat3::from_cols_array_2d(r).transpose(),
        }
    }

    /// Row-major, flat.
    pub fn from_matrix(m: &DMat3) -> Self {
        Rotation::Flat(m.transpose().to_cols_array())
    }
}

/// The tip pose of a sample.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Tip {
    /// Tip position, m.
    pub position: [f64; 3],
    /// Tip frame, if the tracker gives it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation: Option<Rotation>,
}

/// One sample line.
#[derive(Clone, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Sample {
    /// Time, s (informative).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t: Option<f64>,
    /// Base wrench `[fx, fy, fz, mx, my, mz]`, N and N·m.
    pub wrench: [f64; 6],
    /// Full shape: `n + 1` evenly spaced points base (first) to tip, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub positions: Option<Vec<[f64; 3]>>,
    /// The frames at those points, row-major.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotations: Option<Vec<[f64; 9]>>,
    /// Tip pose.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tip: Option<Tip>,
    /// Marker positions, m, in the order of the header's `marker_s`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub markers: Option<Vec<[f64; 3]>>,
    /// Relative weight (inverse variance), default 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight: Option<f64>,
    /// The value of each `[[actuator]]` of the rod, in file order (a tendon's tension in
    /// N, a chamber's value in the unit its `curvature` is per).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actuation: Option<Vec<f64>>,
}

/// A recording read from a file: header and samples, with their line numbers.
#[derive(Clone, Debug, Default)]
pub struct Recording {
    /// The header (a default one when the file has none).
    pub header: Header,
    /// The samples.
    pub samples: Vec<Sample>,
    /// Line number (1-based) of each sample, for messages.
    pub lines: Vec<usize>,
    /// Set when the file (a daemon recording) was cut: its incomplete last record was dropped.
    pub truncated: Option<super::Truncation>,
}

impl Recording {
    /// Parses the text of a recording.
    pub fn parse(text: &str) -> Result<Self, SampleError> {
        let mut rec = Recording {
            header: Header {
                rodshape_recording: VERSION,
                ..Header::default()
            },
            ..Recording::default()
        };
        // A recording of `rodshape run --record`: its header gives the length, its raw
        // wrench lines are samples; its shape lines are estimates, not measurements.
        if text.trim_start().starts_with("{\"type\":") {
            return Self::from_daemon(&super::jsonl::parse(text, "the recording")?);
        }
        for (i, line) in text.lines().enumerate() {
            let number = i + 1;
            let line = line.trim();
            if line.is_empty() {
                continue;
            }
            if rec.samples.is_empty() && line.contains("\"rodshape_recording\"") {
                let header: Header =
                    serde_json::from_str(line).map_err(|source| SampleError::BadHeader { line: number, source })?;
                if header.rodshape_recording != VERSION {
                    return Err(SampleError::Version {
                        line: number,
                        found: header.rodshape_recording,
                    });
                }
                rec.header = header;
                continue;
            }
            let sample: Sample =
                serde_json::from_str(line).map_err(|source| SampleError::NotASample { line: number, source })?;
            if !sample.wrench.iter().all(|v| v.is_finite()) {
                return Err(SampleError::NonFiniteWrench {
                    line: number,
                    wrench: sample.wrench,
                });
            }
            rec.samples.push(sample);
            rec.lines.push(number);
        }
        if rec.samples.is_empty() {
            return Err(SampleError::NoSamples);
        }
        Ok(rec)
    }

    /// Reads and parses a recording file (this format, or one written by
    /// `rodshape run --record`, JSON lines or MCAP).
    pub fn read(path: &Path) -> Result<Self, SampleError> {
        if super::Format::of(path) == super::Format::Mcap {
            let rec = super::read(path)?;
            return Self::from_daemon(&rec).map_err(|e| e.in_file(path));
        }
        let text = crate::files::read_to_string_bounded(path, crate::files::MAX_SAMPLES_FILE).map_err(|source| {
            SampleError::Read {
                path: path.to_path_buf(),
                source,
            }
        })?;
        Self::parse(&text).map_err(|e| e.in_file(path))
    }

    /// The samples of a daemon recording: its raw wrenches (a non-finite one is an
    /// error: the daemon rejected it), the length from its rod.
    pub fn from_daemon(daemon: &super::Recording) -> Result<Self, SampleError> {
        let mut rec = Recording {
            header: Header {
                rodshape_recording: VERSION,
                source: Some("rodshape run --record".into()),
                ..Header::default()
            },
            ..Recording::default()
        };
        if let Some(toml) = &daemon.rod {
            let rod = crate::Rod::from_toml_str(toml).map_err(SampleError::HeaderRod)?;
            rec.header.length = Some(rod.length);
        }
        for (i, w) in daemon.wrenches.iter().enumerate() {
            if !w.wrench.iter().all(|x| x.is_finite()) {
                return Err(SampleError::NonFiniteRawWrench {
                    index: i + 1,
                    seq: w.seq,
                    wrench: w.wrench,
                });
            }
            rec.samples.push(Sample {
                t: Some(w.host_time),
                wrench: w.wrench,
                ..Sample::default()
            });
            rec.lines.push(i + 1);
        }
        if rec.samples.is_empty() {
            return Err(SampleError::NoSamples);
        }
        rec.truncated = daemon.truncated.clone();
        Ok(rec)
    }

    /// The text of a recording (header line, then one line per sample).
    pub fn to_jsonl(&self) -> String {
        let mut out = serde_json::to_string(&self.header).expect("a header serialises");
        out.push('\n');
        for s in &self.samples {
            out.push_str(&serde_json::to_string(s).expect("a sample serialises"));
            out.push('\n');
        }
        out
    }

    /// True when every sample has a full shape.
    pub fn all_have_shapes(&self) -> bool {
        self.samples
            .iter()
            .all(|s| s.positions.is_some() && s.rotations.is_some())
    }

    /// True when every sample has a tip pose (or a full shape, whose tip it is).
    pub fn all_have_tips(&self) -> bool {
        self.samples.iter().all(|s| s.tip.is_some())
    }

    /// True when every sample has markers.
    pub fn all_have_markers(&self) -> bool {
        self.samples.iter().all(|s| s.markers.is_some())
    }

    fn weight(&self, i: usize) -> f64 {
        self.samples[i].weight.unwrap_or(1.0)
    }

    /// The sample's wrench minus the bias.
    pub fn wrench(&self, i: usize, bias: &[f64; 6]) -> BaseWrench {
        let w = self.samples[i].wrench;
        BaseWrench::from_array(std::array::from_fn(|k| w[k] - bias[k]))
    }

    /// The sample's full shape, if it has one.
    pub fn shape(&self, i: usize) -> Result<Option<RodShape>, SampleError> {
        let s = &self.samples[i];
        match (&s.positions, &s.rotations) {
            (None, None) => Ok(None),
            (Some(p), Some(r)) if p.len() == r.len() && p.len() >= 2 => Ok(Some(RodShape {
                positions: p.iter().map(|v| DVec3::from_array(*v)).collect(),
                rotations: r.iter().map(|m| Rotation::Flat(*m).matrix()).collect(),
            })),
            (Some(p), Some(r)) => Err(SampleError::ShapeSizes {
                line: self.lines[i],
                positions: p.len(),
                rotations: r.len(),
            }),
            _ => Err(SampleError::HalfShape { line: self.lines[i] }),
        }
    }

    /// Full-shape samples (every sample must have one).
    pub fn shape_samples(&self, bias: &[f64; 6]) -> Result<Vec<ShapeSample>, SampleError> {
        (0..self.samples.len())
            .map(|i| {
                let shape = self.shape(i)?.ok_or(SampleError::NoShape { line: self.lines[i] })?;
                Ok(ShapeSample {
                    wrench: self.wrench(i, bias),
                    shape,
                    weight: self.weight(i),
                })
            })
            .collect()
    }

    /// Tip samples (every sample must have a tip).
    pub fn tip_samples(&self, bias: &[f64; 6]) -> Result<Vec<TipSample>, SampleError> {
        (0..self.samples.len())
            .map(|i| {
                let tip = self.samples[i]
                    .tip
                    .as_ref()
                    .ok_or(SampleError::NoTip { line: self.lines[i] })?;
                Ok(TipSample {
                    wrench: self.wrench(i, bias),
                    position: DVec3::from_array(tip.position),
                    rotation: tip.rotation.as_ref().map(Rotation::matrix),
                    weight: self.weight(i),
                })
            })
            .collect()
    }

    /// Every sample's actuation values, `count` of them each (the rod's actuators), finite.
    pub fn actuation(&self, count: usize) -> Result<Vec<Vec<f64>>, SampleError> {
        (0..self.samples.len())
            .map(|i| {
                let line = self.lines[i];
                let values = self.samples[i]
                    .actuation
                    .clone()
                    .ok_or(SampleError::NoActuation { line })?;
                let problem = if values.len() != count {
                    format!(
                        "{} values for the rod's {count} actuators (one per [[actuator]] table, in file order)",
                        values.len()
                    )
                } else if !values.iter().all(|v| v.is_finite()) {
                    "a value is not finite".into()
                } else {
                    return Ok(values);
                };
                Err(SampleError::BadActuation { line, values, problem })
            })
            .collect()
    }

    /// Marker samples and the marker arc lengths (every sample must have markers).
    pub fn marker_samples(&self, bias: &[f64; 6]) -> Result<(Vec<f64>, Vec<MarkerSample>), SampleError> {
        let s = self.header.marker_s.clone().ok_or(SampleError::NoMarkerArcLengths)?;
        let samples = (0..self.samples.len())
            .map(|i| {
                let m = self.samples[i]
                    .markers
                    .as_ref()
                    .ok_or(SampleError::NoMarkers { line: self.lines[i] })?;
                Ok(MarkerSample {
                    wrench: self.wrench(i, bias),
                    positions: m.iter().map(|p| DVec3::from_array(*p)).collect(),
                    weight: self.weight(i),
                })
            })
            .collect::<Result<_, SampleError>>()?;
        Ok((s, samples))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_header_samples_and_both_rotation_forms() {
        let text = r#"{"rodshape_recording": 1, "length": 0.5, "marker_s": [0.25, 0.5]}
{"wrench": [0, 1, 0, 0, 0, 0.5], "tip": {"position": [0.4, 0.1, 0], "rotation": [[1,0,0],[0,1,0],[0,0,1]]}}

{"t": 0.1, "wrench": [0, 1, 0, 0, 0, 0.5], "markers": [[0.2,0,0],[0.4,0,0]], "weight": 2}
"#;
        let rec = Recording::parse(text).unwrap();
        assert_eq!(rec.header.length, Some(0.5));
        assert_eq!(rec.samples.len(), 2);
        assert_eq!(rec.lines, vec![2, 4]);
        assert_eq!(
            rec.samples[0].tip.as_ref().unwrap().rotation.as_ref().unwrap().matrix(),
            DMat3::IDENTITY
        );
        let back = Recording::parse(&rec.to_jsonl()).unwrap();
        assert_eq!(back.samples, rec.samples);
    }

    #[test]
    fn row_major_means_rows() {
        let m = Rotation::Flat([0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]).matrix();
        // Row 0 is (0, -1, 0): the local y-axis (column 1) has base x component -1.
        assert_eq!(m.y_axis.x, -1.0);
        assert_eq!(Rotation::from_matrix(&m).matrix(), m);
    }

    #[test]
    fn errors_name_the_line() {
        let text = |e: SampleError| super::super::chain(&e);
        let e = text(Recording::parse("{\"wrench\": [1,2,3]}\n").unwrap_err());
        assert!(e.contains("line 1"), "{e}");
        let e = text(Recording::parse("{\"wrench\": [0,0,0,0,0,0], \"colour\": 1}\n").unwrap_err());
        assert!(e.contains("colour"), "{e}");
        let e = text(Recording::parse("{\"rodshape_recording\": 2}\n{\"wrench\": [0,0,0,0,0,0]}").unwrap_err());
        assert!(e.contains("version 2"), "{e}");
        assert!(Recording::parse("\n").is_err());
    }

    /// The errors are typed: a caller can tell what is missing, and where.
    #[test]
    fn errors_are_typed() {
        let e = Recording::parse("{\"rodshape_recording\": 2}\n{\"wrench\": [0,0,0,0,0,0]}").unwrap_err();
        assert!(matches!(e, SampleError::Version { line: 1, found: 2 }), "{e:?}");
        assert!(matches!(Recording::parse("\n"), Err(SampleError::NoSamples)));
        let e = Recording::parse("{\"wrench\": [0,0,0,0,0,NaN]}\n").unwrap_err();
        assert!(matches!(e, SampleError::NotASample { line: 1, .. }), "{e:?}");
        let text = "{\"rodshape_recording\": 1}\n\n{\"wrench\": [0,0,0,0,0,0]}\n";
        let rec = Recording::parse(text).unwrap();
        let bias = [0.0; 6];
        assert!(matches!(rec.tip_samples(&bias), Err(SampleError::NoTip { line: 3 })));
        assert!(matches!(
            rec.shape_samples(&bias),
            Err(SampleError::NoShape { line: 3 })
        ));
        assert!(matches!(
            rec.marker_samples(&bias),
            Err(SampleError::NoMarkerArcLengths)
        ));
        let half = "{\"wrench\": [0,0,0,0,0,0], \"positions\": [[0,0,0],[1,0,0]]}\n";
        let rec = Recording::parse(half).unwrap();
        assert!(matches!(rec.shape(0), Err(SampleError::HalfShape { line: 1 })));
        let e = Recording::read(Path::new("/nonexistent/rodshape-recording.jsonl")).unwrap_err();
        assert!(
            matches!(&e, SampleError::Read { path, .. } if path.ends_with("rodshape-recording.jsonl")),
            "{e:?}"
        );
    }
}
