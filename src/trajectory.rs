//! Camera trajectories in the file formats localisation tools exchange: TUM RGB-D
//! (`timestamp tx ty tz qx qy qz qw`), KITTI odometry (a row-major 3 × 4 `[R | t]` per line) and
//! CSV (`frame,tx,ty,tz,qw,qx,qy,qz` with that header). Poses are camera-to-world, positions in
//! metres; quaternions are written on the hemisphere w ≥ 0.
//!
//! Readers skip blank lines and `#` comments and report the file and line of anything
//! malformed; writers produce what the readers read back (f64 to 9 significant digits).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use glam::{DMat3, DQuat, DVec3};
use posefuse_geometry::quaternion::canonical;

/// One pose of a trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrajectoryPose {
    /// The timestamp (TUM) or frame index (KITTI, CSV: the line's order).
    pub time: f64,
    /// Camera position in the world.
    pub position: DVec3,
    /// Camera-to-world rotation.
    pub orientation: DQuat,
}

/// A trajectory file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrajectoryFormat {
    /// `timestamp tx ty tz qx qy qz qw` (TUM RGB-D's ground truth).
    Tum,
    /// 12 numbers per line, `[R | t]` row-major (KITTI odometry's poses).
    Kitti,
    /// `frame,tx,ty,tz,qw,qx,qy,qz`, with that header.
    Csv,
}

impl TrajectoryFormat {
    /// The format a file name suggests: `.csv` CSV, `.kitti` KITTI, else TUM.
    pub fn from_path(path: &Path) -> Self {
        match path.extension().and_then(|e| e.to_str()) {
            Some("csv") => TrajectoryFormat::Csv,
            Some("kitti") => TrajectoryFormat::Kitti,
            _ => TrajectoryFormat::Tum,
        }
    }
}

/// Why a trajectory file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum TrajectoryError {
    /// The file cannot be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        #[source]
        source: std::io::Error,
    },
    /// A line does not hold a pose.
    #[error("{}:{line}: expected {expected}, found {found}", path.display())]
    Line {
        /// The file.
        path: PathBuf,
        /// The 1-based line number.
        line: usize,
        /// What the format wants.
        expected: String,
        /// What the line holds.
        found: String,
    },
    /// The file holds no pose.
    #[error("{}: no poses", path.display())]
    Empty {
        /// The file.
        path: PathBuf,
    },
}

/// Reads a trajectory file in `format`.
///
/// # Errors
/// [`TrajectoryError::Io`]; [`TrajectoryError::Line`] for a line with the wrong count of
/// numbers, a non-finite number, a zero quaternion, a rotation that is not one (KITTI, off by
/// more than 1e-3), a CSV file without its header; [`TrajectoryError::Empty`].
pub fn read(path: &Path, format: TrajectoryFormat) -> Result<Vec<TrajectoryPose>, TrajectoryError> {
    let text = std::fs::read_to_string(path).map_err(|source| TrajectoryError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse(&text, format, path)
}

/// [`read`] on text (`path` names it in errors).
///
/// # Errors
/// As [`read`].
pub fn parse(text: &str, format: TrajectoryFormat, path: &Path) -> Result<Vec<TrajectoryPose>, TrajectoryError> {
    let bad = |line: usize, expected: &str, found: String| TrajectoryError::Line {
        path: path.to_path_buf(),
        line,
        expected: expected.into(),
        found,
    };
    let (count, expected) = match format {
        TrajectoryFormat::Tum => (8, "8 numbers: timestamp tx ty tz qx qy qz qw"),
        TrajectoryFormat::Kitti => (12, "12 numbers: a row-major 3 × 4 [R | t]"),
        TrajectoryFormat::Csv => (8, "frame,tx,ty,tz,qw,qx,qy,qz"),
    };
    let mut out = Vec::new();
    let mut header = false;
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        if format == TrajectoryFormat::Csv && !header {
            let names: Vec<&str> = line.split(',').map(str::trim).collect();
            if names != ["frame", "tx", "ty", "tz", "qw", "qx", "qy", "qz"] {
                return Err(bad(i + 1, "the header frame,tx,ty,tz,qw,qx,qy,qz", format!("{line:?}")));
            }
            header = true;
            continue;
        }
        let fields: Vec<&str> = if format == TrajectoryFormat::Csv {
            line.split(',').map(str::trim).collect()
        } else {
            line.split_whitespace().collect()
        };
        let numbers: Option<Vec<f64>> = fields
            .iter()
            .map(|f| f.parse::<f64>().ok().filter(|v| v.is_finite()))
            .collect();
        let v = match numbers {
            Some(v) if v.len() == count => v,
            _ => return Err(bad(i + 1, expected, format!("{line:?}"))),
        };
        let pose = match format {
            TrajectoryFormat::Tum => TrajectoryPose {
                time: v[0],
                position: DVec3::new(v[1], v[2], v[3]),
                orientation: DQuat::from_xyzw(v[4], v[5], v[6], v[7]),
            },
            TrajectoryFormat::Csv => TrajectoryPose {
                time: v[0],
                position: DVec3::new(v[1], v[2], v[3]),
                orientation: DQuat::from_xyzw(v[5], v[6], v[7], v[4]),
            },
            TrajectoryFormat::Kitti => {
                let r = DMat3::from_cols_array(&[v[0], v[4], v[8], v[1], v[5], v[9], v[2], v[6], v[10]]);
                let orthonormal = (r.transpose() * r).abs_diff_eq(DMat3::IDENTITY, 1e-3) && r.determinant() > 0.0;
                if !orthonormal {
                    return Err(bad(i + 1, "a rotation in the first 3 × 3", format!("{line:?}")));
                }
                TrajectoryPose {
                    time: out.len() as f64,
                    position: DVec3::new(v[3], v[7], v[11]),
                    orientation: DQuat::from_mat3(&r),
                }
            }
        };
        let q = canonical(pose.orientation).map_err(|e| bad(i + 1, "a non-zero quaternion", e.to_string()))?;
        out.push(TrajectoryPose { orientation: q, ..pose });
    }
    if out.is_empty() {
        return Err(TrajectoryError::Empty {
            path: path.to_path_buf(),
        });
    }
    Ok(out)
}

/// The text of `poses` in `format` (quaternions normalised onto w ≥ 0).
pub fn format(poses: &[TrajectoryPose], format: TrajectoryFormat) -> String {
    let mut s = String::new();
    if format == TrajectoryFormat::Csv {
        s.push_str("frame,tx,ty,tz,qw,qx,qy,qz\n");
    }
    for p in poses {
        let q = canonical(p.orientation).unwrap_or(DQuat::IDENTITY);
        let t = p.position;
        let _ = match format {
            TrajectoryFormat::Tum => writeln!(
                s,
                "{:.6} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}",
                p.time, t.x, t.y, t.z, q.x, q.y, q.z, q.w
            ),
            TrajectoryFormat::Csv => writeln!(
                s,
                "{},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9},{:.9}",
                p.time, t.x, t.y, t.z, q.w, q.x, q.y, q.z
            ),
            TrajectoryFormat::Kitti => {
                let r = DMat3::from_quat(q);
                let row = |i: usize| [r.row(i).x, r.row(i).y, r.row(i).z, t[i]];
                let v: Vec<String> = (0..3).flat_map(row).map(|x| format!("{x:.9e}")).collect();
                writeln!(s, "{}", v.join(" "))
            }
        };
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn poses() -> Vec<TrajectoryPose> {
        (0..4)
            .map(|i| TrajectoryPose {
                time: i as f64,
                position: DVec3::new(0.5 * i as f64, -0.25, 1.0 + i as f64),
                orientation: DQuat::from_axis_angle(DVec3::new(0.3, 1.0, -0.2).normalize(), 0.4 * i as f64 - 0.5),
            })
            .collect()
    }

    #[test]
    fn every_format_reads_back_what_it_writes() {
        let path = Path::new("traj");
        for f in [TrajectoryFormat::Tum, TrajectoryFormat::Kitti, TrajectoryFormat::Csv] {
            let back = parse(&format(&poses(), f), f, path).unwrap();
            assert_eq!(back.len(), 4, "{f:?}");
            for (a, b) in back.iter().zip(poses()) {
                assert!(a.position.abs_diff_eq(b.position, 1e-8), "{f:?}");
                let q = canonical(b.orientation).unwrap();
                assert!(a.orientation.abs_diff_eq(q, 1e-8), "{f:?}: {} vs {q}", a.orientation);
                assert!(a.orientation.w >= 0.0);
                assert_eq!(a.time, b.time, "{f:?}");
            }
        }
    }

    #[test]
    fn malformed_lines_name_the_file_and_line() {
        let path = Path::new("gt.txt");
        let cases = [
            ("# c\n1 2 3\n", TrajectoryFormat::Tum, 2),
            ("0 0 0 0 0 0 0 0\n", TrajectoryFormat::Tum, 1),
            ("0 1 0 0 0 0 0 nan\n", TrajectoryFormat::Tum, 1),
            ("2 0 0 0 0 1 0 0 0 0 1 0\n", TrajectoryFormat::Kitti, 1),
            ("frame,x\n", TrajectoryFormat::Csv, 1),
        ];
        for (text, f, line) in cases {
            match parse(text, f, path) {
                Err(TrajectoryError::Line { line: l, .. }) => assert_eq!(l, line, "{text:?}"),
                other => panic!("{text:?}: {other:?}"),
            }
        }
        assert!(matches!(
            parse("# only\n", TrajectoryFormat::Tum, path),
            Err(TrajectoryError::Empty { .. })
        ));
        assert_eq!(TrajectoryFormat::from_path(Path::new("a.csv")), TrajectoryFormat::Csv);
    }
}
