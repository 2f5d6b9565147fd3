//! Point-cloud readers, LIF-Net preprocessing and mesh export (host code: no GPU).

use std::path::PathBuf;

use posefuse::lidar::{self, PointCloudError, Preprocess};
use posefuse::mesh::{self, MeshError};

/// The (what, found) of a format error in `path`.
fn format_error(path: &std::path::Path) -> (String, String) {
    match lidar::read_point_cloud(path) {
        Err(PointCloudError::Format {
            path: p, what, found, ..
        }) if p == path => (what, found),
        other => panic!(
            "{}: expected a format error naming the file, got {other:?}",
            path.display()
        ),
    }
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("posefuse-lidar-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

const POINTS: [[f32; 3]; 3] = [[1.0, 2.0, 3.0], [-0.5, 0.25, 8.0], [4.0, -1.0, 0.125]];
const INTENSITY: [f32; 3] = [0.1, 0.5, 0.9];

#[test]
fn reads_kitti_bin() {
    let p = temp("cloud.bin");
    let bytes: Vec<u8> = POINTS
        .iter()
        .zip(INTENSITY)
        .flat_map(|(p, i)| [p[0], p[1], p[2], i])
        .flat_map(f32::to_le_bytes)
        .collect();
    std::fs::write(&p, &bytes).unwrap();
    let pc = lidar::read_point_cloud(&p).unwrap();
    assert_eq!(pc.points, POINTS);
    assert_eq!(pc.intensity.unwrap(), INTENSITY);
    std::fs::write(&p, &bytes[..30]).unwrap();
    assert_eq!(format_error(&p), ("size".into(), "30 bytes".into()));
}

#[test]
fn reads_ply_ascii_and_binary_with_extra_properties() {
    let p = temp("ascii.ply");
    let mut text = String::from(
        "ply\nformat ascii 1.0\ncomment test\nelement vertex 3\nproperty float intensity\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nelement face 0\nproperty list uchar int vertex_indices\nend_header\n",
    );
    for (p, i) in POINTS.iter().zip(INTENSITY) {
        text += &format!("{i} {} {} {} 255\n", p[0], p[1], p[2]);
    }
    std::fs::write(&p, text).unwrap();
    let pc = lidar::read_point_cloud(&p).unwrap();
    assert_eq!(pc.points, POINTS);
    assert_eq!(pc.intensity.unwrap(), INTENSITY);

    let p = temp("binary.ply");
    let mut bytes = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty double x\nproperty double y\nproperty double z\nproperty ushort ring\nend_header\n".to_vec();
    for (k, p) in POINTS.iter().enumerate() {
        for x in p {
            bytes.extend_from_slice(&(*x as f64).to_le_bytes());
        }
        bytes.extend_from_slice(&(k as u16).to_le_bytes());
    }
    std::fs::write(&p, &bytes).unwrap();
    let pc = lidar::read_point_cloud(&p).unwrap();
    assert_eq!(pc.points, POINTS);
    assert!(pc.intensity.is_none());
    // Truncated body, missing z, big-endian: each a clear error naming the file.
    std::fs::write(&p, &bytes[..bytes.len() - 5]).unwrap();
    assert_eq!(
        format_error(&p),
        ("vertex data".into(), "73 bytes after the header".into())
    );
    std::fs::write(
        &p,
        b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n",
    )
    .unwrap();
    assert_eq!(format_error(&p), ("vertex properties".into(), "x y".into()));
    std::fs::write(&p, b"ply\nformat binary_big_endian 1.0\nelement vertex 0\nend_header\n").unwrap();
    assert_eq!(format_error(&p), ("format".into(), "binary_big_endian".into()));
}

fn npy(descr: &str, shape: &str, data: &[u8]) -> Vec<u8> {
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

#[test]
fn reads_npy_f32_and_f64() {
    let p = temp("cloud.npy");
    let f32s: Vec<u8> = POINTS.iter().flatten().flat_map(|x| x.to_le_bytes()).collect();
    std::fs::write(&p, npy("<f4", "(3, 3)", &f32s)).unwrap();
    assert_eq!(lidar::read_point_cloud(&p).unwrap().points, POINTS);
    let f64s: Vec<u8> = POINTS
        .iter()
        .zip(INTENSITY)
        .flat_map(|(p, i)| [p[0], p[1], p[2], i])
        .flat_map(|x| (x as f64).to_le_bytes())
        .collect();
    std::fs::write(&p, npy("<f8", "(3, 4)", &f64s)).unwrap();
    let pc = lidar::read_point_cloud(&p).unwrap();
    assert_eq!(pc.points, POINTS);
    assert_eq!(pc.intensity.unwrap(), INTENSITY);
    std::fs::write(&p, npy("<i4", "(3, 3)", &f32s)).unwrap();
    assert_eq!(format_error(&p), ("dtype".into(), "'<i4'".into()));
    std::fs::write(&p, npy("<f4", "(9,)", &f32s)).unwrap();
    assert_eq!(format_error(&p), ("shape".into(), "(9,)".into()));
    let err = lidar::read_point_cloud(temp("cloud.xyz")).unwrap_err();
    assert!(matches!(err, PointCloudError::Format { .. }), "{err}");
    let err = lidar::read_point_cloud(temp("missing.ply")).unwrap_err();
    assert!(
        matches!(&err, PointCloudError::Io { path, source } if path == &temp("missing.ply") && source.kind() == std::io::ErrorKind::NotFound),
        "{err}"
    );
}

fn cloud(n: usize) -> Vec<[f32; 3]> {
    (0..n).map(|i| [i as f32, (i * 2) as f32, 0.5]).collect()
}

#[test]
fn preprocessing_transforms_centres_and_samples_reproducibly() {
    // Rotate 90° about z, translate by (1, 2, 3), centre on (1, 2, 3): p -> (-y, x, z).
    let settings = Preprocess {
        extrinsic: [
            [0.0, -1.0, 0.0, 1.0],
            [1.0, 0.0, 0.0, 2.0],
            [0.0, 0.0, 1.0, 3.0],
            [0.0, 0.0, 0.0, 1.0],
        ],
        root: [1.0, 2.0, 3.0],
        num_points: 4,
        ..Default::default()
    };
    let input = cloud(4);
    let out = lidar::preprocess(&input, &settings).unwrap();
    let want: Vec<[f32; 3]> = input.iter().map(|p| [-p[1], p[0], p[2]]).collect();
    assert_eq!(out.points, want);
    assert_eq!(out.padded, 0);

    // More points: a subset of exactly N, in input order, the same for the same seed.
    let big = cloud(1000);
    let s = Preprocess {
        num_points: 512,
        seed: 7,
        ..Default::default()
    };
    let a = lidar::preprocess(&big, &s).unwrap().points;
    assert_eq!(a.len(), 512);
    assert!(
        a.windows(2).all(|w| w[0][0] < w[1][0]),
        "kept in input order, no repeats"
    );
    assert_eq!(a, lidar::preprocess(&big, &s).unwrap().points);
    let other = lidar::preprocess(&big, &Preprocess { seed: 8, ..s.clone() })
        .unwrap()
        .points;
    assert_ne!(a, other);
}

#[test]
fn preprocessing_pads_with_noisy_copies_and_drops_non_finite_points() {
    let mut small = cloud(100);
    small.push([f32::NAN, 0.0, 0.0]);
    let out = lidar::preprocess(&small, &Preprocess::default()).unwrap();
    assert_eq!(out.points.len(), 512);
    assert_eq!((out.padded, out.dropped_non_finite), (412, 1));
    assert_eq!(&out.points[..100], &small[..100]);
    // Each padded point is some input point plus N(0, 0.01²) noise: the offsets to the nearest
    // source have a standard deviation near 0.01 and mean near 0.
    let offsets: Vec<f32> = out.points[100..]
        .iter()
        .flat_map(|p| {
            let src = small[..100]
                .iter()
                .min_by(|a, b| dist(a, p).total_cmp(&dist(b, p)))
                .unwrap();
            [p[0] - src[0], p[1] - src[1], p[2] - src[2]]
        })
        .collect();
    let mean = offsets.iter().sum::<f32>() / offsets.len() as f32;
    let sd = (offsets.iter().map(|x| (x - mean) * (x - mean)).sum::<f32>() / offsets.len() as f32).sqrt();
    assert!(mean.abs() < 0.002 && (sd - 0.01).abs() < 0.0015, "mean {mean}, sd {sd}");

    let err = lidar::preprocess(&[[f32::NAN; 3]], &Preprocess::default()).unwrap_err();
    assert!(
        matches!(&err, PointCloudError::Preprocess { what, expected, found }
            if what == "points" && expected == "at least one finite point" && found == "1 points, 1 of them non-finite"),
        "{err:?}"
    );
    let err = lidar::preprocess(
        &cloud(3),
        &Preprocess {
            num_points: 0,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(
        matches!(&err, PointCloudError::Preprocess { what, found, .. } if what == "num_points" && found == "0"),
        "{err:?}"
    );
}

fn dist(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    (0..3).map(|i| (a[i] - b[i]) * (a[i] - b[i])).sum()
}

#[test]
fn meshes_export_as_obj_and_ply() {
    let vertices = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.5];
    let faces = [0, 1, 2];
    let obj = temp("tri.obj");
    mesh::write_mesh(&obj, &vertices, &faces).unwrap();
    let text = std::fs::read_to_string(&obj).unwrap();
    assert_eq!(text, "v 0 0 0\nv 1 0 0\nv 0 1 0.5\nf 1 2 3\n");
    let ply = temp("tri.ply");
    mesh::write_mesh(&ply, &vertices, &faces).unwrap();
    // Our own reader takes the vertices back.
    let pc = lidar::read_point_cloud(&ply).unwrap();
    assert_eq!(pc.points, [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.5]]);
    let bytes = std::fs::read(&ply).unwrap();
    assert_eq!(&bytes[bytes.len() - 13..], &[3, 0, 0, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0]);
    let err = mesh::write_mesh(&obj, &vertices, &[0, 1, 3]).unwrap_err();
    assert!(
        matches!(&err, MeshError::Invalid { what: "faces", expected, found }
            if expected == "vertex indices in [0, 3)" && found == "3 at index 2"),
        "{err}"
    );
    assert!(matches!(
        mesh::write_mesh(temp("tri.stl"), &vertices, &faces),
        Err(MeshError::Extension { path }) if path == temp("tri.stl")
    ));
}
