//! `posefuse::output` (host code, no GPU): atomic replacement, same-file and duplicate
//! refusal, all-or-nothing commits, and nothing left behind by a set that is dropped.

use std::path::{Path, PathBuf};

use posefuse::output::{write_atomic, FilesRead, OutputError, OutputSet};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("posefuse-output-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn names(d: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn write_atomic_creates_and_replaces_keeping_the_mode() {
    let d = dir("atomic");
    let f = d.join("a.json");
    write_atomic(&f, b"one").unwrap();
    assert_eq!(std::fs::read(&f).unwrap(), b"one");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&f, std::fs::Permissions::from_mode(0o600)).unwrap();
        write_atomic(&f, b"two").unwrap();
        assert_eq!(std::fs::metadata(&f).unwrap().permissions().mode() & 0o777, 0o600);
    }
    write_atomic(&f, b"three").unwrap();
    assert_eq!(std::fs::read(&f).unwrap(), b"three");
    assert_eq!(names(&d), ["a.json"]);
    // A symbolic link at the output path: the file it points to is replaced, the link stays.
    #[cfg(unix)]
    {
        let link = d.join("link.json");
        std::os::unix::fs::symlink(&f, &link).unwrap();
        write_atomic(&link, b"four").unwrap();
        assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
        assert_eq!(std::fs::read(&f).unwrap(), b"four");
    }
    // Not a regular file: written in place.
    #[cfg(unix)]
    write_atomic("/dev/null", b"gone").unwrap();
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn bad_output_paths_are_refused_before_anything_is_written() {
    let d = dir("refuse");
    let input = d.join("in.safetensors");
    std::fs::write(&input, b"input").unwrap();
    let mut reads = FilesRead::new();
    reads
        .add("--input", &input)
        .add("--weights", d.join("missing.safetensors"));
    let mut set = OutputSet::new(reads);
    let e = set.plan(&input).unwrap_err();
    assert!(
        matches!(e, OutputError::SameFile { ref role, .. } if role == "--input"),
        "{e}"
    );
    #[cfg(unix)]
    {
        let hard = d.join("hard.safetensors");
        std::fs::hard_link(&input, &hard).unwrap();
        assert!(matches!(set.plan(&hard), Err(OutputError::SameFile { .. })));
    }
    assert!(matches!(set.plan(&d), Err(OutputError::NotAFile { .. })));
    let e = set.plan(d.join("no").join("out.json")).unwrap_err();
    assert!(
        matches!(&e, OutputError::Directory { dir, problem, .. } if dir == &d.join("no") && problem == "does not exist"),
        "{e}"
    );
    let e = set.plan(input.join("out.json")).unwrap_err();
    assert!(
        matches!(&e, OutputError::Directory { dir, problem, .. } if dir == &input && problem == "is not a directory"),
        "{e}"
    );
    // One file named twice, by two spellings.
    set.plan(d.join("out.json")).unwrap();
    set.plan(d.join("out.json")).unwrap();
    std::fs::create_dir(d.join("sub")).unwrap();
    let e = set.plan(d.join("sub").join("..").join("out.json")).unwrap_err();
    assert!(matches!(e, OutputError::Duplicate { .. }), "{e}");
    assert_eq!(std::fs::read(&input).unwrap(), b"input");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_set_commits_all_files_or_none() {
    let d = dir("set");
    let (a, b) = (d.join("a.safetensors"), d.join("b.obj"));
    std::fs::write(&a, b"old a").unwrap();
    std::fs::write(&b, b"old b").unwrap();
    // Staged, then dropped (a later step failed): nothing replaced, nothing left behind.
    let mut set = OutputSet::new(FilesRead::new());
    set.plan(&a).unwrap();
    set.plan(&b).unwrap();
    set.stage(&a, b"new a").unwrap();
    drop(set);
    assert_eq!(std::fs::read(&a).unwrap(), b"old a");
    assert_eq!(names(&d), ["a.safetensors", "b.obj"]);
    // A second stage that fails (its directory is gone) replaces none either.
    let sub = d.join("sub");
    std::fs::create_dir(&sub).unwrap();
    let mut set = OutputSet::new(FilesRead::new());
    set.plan(&a).unwrap();
    set.plan(sub.join("c.json")).unwrap();
    set.stage(&a, b"new a").unwrap();
    std::fs::remove_dir(&sub).unwrap();
    let e = set.stage(sub.join("c.json"), b"c").unwrap_err();
    assert!(
        matches!(&e, OutputError::Io { output, .. } if output == &sub.join("c.json")),
        "{e}"
    );
    drop(set);
    assert_eq!(std::fs::read(&a).unwrap(), b"old a");
    // Committed: both.
    let mut set = OutputSet::new(FilesRead::new());
    set.stage(&a, b"new a").unwrap();
    set.stage(&b, b"new b").unwrap();
    set.commit().unwrap();
    assert_eq!(std::fs::read(&a).unwrap(), b"new a");
    assert_eq!(std::fs::read(&b).unwrap(), b"new b");
    assert_eq!(names(&d), ["a.safetensors", "b.obj"]);
    std::fs::remove_dir_all(&d).ok();
}
