//! The flags' value parsers and the small input files (JSON configs, extrinsics, OpenPose
//! keypoints), with the CLI's meanings.

use std::path::Path;

use serde_json::Value;

use super::CliError;
use crate::cloud::Intrinsics;

/// `FX,FY,CX,CY` in pixels, focal lengths positive.
pub fn intrinsics(s: &str) -> Result<Intrinsics, String> {
    let v = numbers(s)?;
    match v[..] {
        [fx, fy, cx, cy] if fx > 0.0 && fy > 0.0 => Ok(Intrinsics {
            fx: fx as f32,
            fy: fy as f32,
            cx: cx as f32,
            cy: cy as f32,
        }),
        [_, _, _, _] => Err("the focal lengths must be positive".into()),
        _ => Err(format!("expected four numbers FX,FY,CX,CY, found {}", v.len())),
    }
}

/// Comma-separated finite numbers (in f32's range, as the models take them).
pub fn numbers(s: &str) -> Result<Vec<f64>, String> {
    s.split(',')
        .map(|t| {
            t.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && (*v as f32).is_finite())
                .ok_or_else(|| format!("expected finite numbers separated by commas, found {t:?}"))
        })
        .collect()
}

/// Exactly `N` comma-separated numbers.
pub fn exactly<const N: usize>(s: &str) -> Result<[f64; N], String> {
    let v = numbers(s)?;
    v.as_slice()
        .try_into()
        .map_err(|_| format!("expected {N} numbers separated by commas, found {}", v.len()))
}

/// A window size in points.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WindowSize {
    /// Width.
    pub width: f32,
    /// Height.
    pub height: f32,
}

/// `WIDTHxHEIGHT` in points, sides 64 to 16384.
pub fn window_size(s: &str) -> Result<WindowSize, String> {
    let (w, h) = s.split_once('x').ok_or("expected WIDTHxHEIGHT, e.g. 1280x800")?;
    let parse = |v: &str| {
        v.parse::<u32>()
            .ok()
            .filter(|v| (64..=16384).contains(v))
            .map(|v| v as f32)
    };
    match (parse(w), parse(h)) {
        (Some(width), Some(height)) => Ok(WindowSize { width, height }),
        _ => Err("expected WIDTHxHEIGHT with sides 64 to 16384".into()),
    }
}

/// A LiDAR point count: 1 to `posefuse::lidar::MAX_POINTS`.
pub fn num_points(s: &str) -> Result<usize, String> {
    let n: usize = s.trim().parse().map_err(|e| format!("{e}"))?;
    posefuse::pose::check_num_points(n).map_err(|e| e.to_string())?;
    Ok(n)
}

/// A finite number greater than zero.
pub fn positive(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
        _ => Err(format!("expected a finite number > 0, found {s}")),
    }
}

/// A file that must exist (66 otherwise).
pub fn existing(flag: &str, path: &Path) -> Result<(), CliError> {
    if path.exists() {
        Ok(())
    } else {
        Err(CliError::missing(format!("{flag} {}: no such file", path.display())))
    }
}

/// A JSON file.
pub fn read_json(flag: &str, path: &Path) -> Result<Value, CliError> {
    existing(flag, path)?;
    let text = std::fs::read_to_string(path).map_err(|e| CliError::bad_input(format!("{}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| CliError::bad_input(format!("{}: {e}", path.display())))
}

/// `--extrinsics`: 16 comma-separated numbers, or a JSON file of 4 rows of 4 numbers or 16
/// numbers; row-major, rigid.
pub fn extrinsics(s: &str) -> Result<[[f32; 4]; 4], CliError> {
    let values: Vec<f64> = match numbers(s) {
        Ok(v) => v,
        Err(_) => {
            let path = Path::new(s);
            let json = read_json("--extrinsics", path)?;
            let flat: Vec<&Value> = match json.as_array() {
                Some(rows) if rows.iter().all(Value::is_array) => {
                    rows.iter().flat_map(|r| r.as_array().into_iter().flatten()).collect()
                }
                Some(items) => items.iter().collect(),
                None => Vec::new(),
            };
            let rows_ok = json.as_array().is_some_and(|r| {
                !r.iter().any(Value::is_array)
                    || (r.len() == 4 && r.iter().all(|x| x.as_array().is_some_and(|x| x.len() == 4)))
            });
            flat.iter()
                .map(|x| x.as_f64().filter(|v| v.is_finite()))
                .collect::<Option<Vec<f64>>>()
                .filter(|v| rows_ok && v.len() == 16)
                .ok_or_else(|| {
                    CliError::bad_input(format!(
                        "{}: expected a 4x4 matrix (4 rows of 4 numbers, or 16 numbers, row-major)",
                        path.display()
                    ))
                })?
        }
    };
    if values.len() != 16 {
        return Err(CliError::usage(format!(
            "--extrinsics: expected 16 comma-separated numbers (a row-major 4x4 matrix) or a JSON file, found {} numbers",
            values.len()
        )));
    }
    let mut m = [[0f32; 4]; 4];
    for (i, x) in values.iter().enumerate() {
        m[i / 4][i % 4] = *x as f32;
    }
    posefuse::lidar::check_extrinsic(&m).map_err(|e| CliError::usage(format!("--extrinsics: {e}")))?;
    Ok(m)
}

/// `pose-rgbd --keypoints`: OpenPose's `{"people": [{"pose_keypoints_2d": [u, v, c, …]}]}` or
/// `{"people": [{"keypoints": [[u, v, c], …]}]}`, K keypoints each; `null` is a missing keypoint
/// (NaN, confidence 0).
pub fn people(path: &Path, k: usize) -> Result<Vec<Vec<[f32; 3]>>, CliError> {
    let v = read_json("--keypoints", path)?;
    let bad = |what: String| CliError::bad_input(format!("{}: {what}", path.display()));
    let value = |x: &Value| {
        if x.is_null() {
            Some(f32::NAN)
        } else {
            x.as_f64().map(|v| v as f32).filter(|v| v.is_finite())
        }
    };
    let people = v
        .get("people")
        .and_then(Value::as_array)
        .ok_or_else(|| bad("expected {\"people\": [...]}".into()))?;
    people
        .iter()
        .enumerate()
        .map(|(i, person)| {
            let flat: Vec<&Value> = match (person.get("pose_keypoints_2d"), person.get("keypoints")) {
                (Some(Value::Array(flat)), _) => flat.iter().collect(),
                (None, Some(Value::Array(rows))) if rows.iter().all(|r| r.as_array().is_some_and(|r| r.len() == 3)) => {
                    rows.iter().flat_map(|r| r.as_array().into_iter().flatten()).collect()
                }
                _ => {
                    return Err(bad(format!(
                        "person {i}: expected pose_keypoints_2d (numbers) or keypoints ([u, v, c] rows)"
                    )))
                }
            };
            let numbers: Vec<f32> = flat.iter().map(|x| value(x)).collect::<Option<_>>().ok_or_else(|| {
                bad(format!(
                    "person {i}: expected finite numbers (or null for a missing keypoint)"
                ))
            })?;
            if Some(numbers.len()) != k.checked_mul(3) {
                return Err(bad(format!(
                    "person {i}: expected {k} keypoints (u, v, confidence), found {} numbers",
                    numbers.len()
                )));
            }
            Ok(numbers.chunks(3).map(|c| [c[0], c[1], c[2]]).collect())
        })
        .collect()
}

/// A playback rate: a number in (0, 1000] frames per second.
pub fn fps(s: &str) -> Result<f32, String> {
    match s.trim().parse::<f32>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 1000.0 => Ok(v),
        _ => Err(format!("expected frames per second in (0, 1000], found {s:?}")),
    }
}
