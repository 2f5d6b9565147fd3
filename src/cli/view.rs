//! `posefuse view …`: the interactive viewer from the main command.
//!
//! The viewer is its own binary, `posefuse-viewer` (the `viewer/` crate, on eframe / winit),
//! so the CLI keeps no windowing dependency: `view` runs that program with the arguments as
//! given and exits with its exit code. The program is, in order: `$POSEFUSE_VIEWER`, the
//! `posefuse-viewer` beside this executable (where `cargo build` and `cargo install` put both),
//! or the first on `PATH`.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::Command;

use super::error::{CliError, Result};

/// The viewer's program name.
const VIEWER: &str = "posefuse-viewer";

/// `posefuse view`.
#[derive(clap::Args)]
pub struct ViewArgs {
    /// The viewer's arguments, passed as they are (`posefuse view -- --help` shows them).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, value_name = "ARGS")]
    args: Vec<OsString>,
}

/// Where the viewer is: `override_path`, else `beside` (this executable's folder), else the
/// first folder of `path` that has it.
fn find_viewer(override_path: Option<PathBuf>, beside: Option<&Path>, path: Option<OsString>) -> Option<PathBuf> {
    let name = format!("{VIEWER}{}", std::env::consts::EXE_SUFFIX);
    if let Some(p) = override_path.filter(|p| !p.as_os_str().is_empty()) {
        return Some(p);
    }
    let here = beside.map(|d| d.join(&name)).filter(|p| p.is_file());
    here.or_else(|| {
        std::env::split_paths(&path?)
            .map(|d| d.join(&name))
            .find(|p| p.is_file())
    })
}

/// Runs the viewer and exits with its status (a viewer killed by a signal: 128 + the signal,
/// as shells report it). Errors only when it cannot be found or started.
pub fn run(a: ViewArgs) -> Result<()> {
    let exe = std::env::current_exe().ok();
    let viewer = find_viewer(
        std::env::var_os("POSEFUSE_VIEWER").map(PathBuf::from),
        exe.as_deref().and_then(Path::parent),
        std::env::var_os("PATH"),
    )
    .ok_or_else(|| CliError::Program {
        program: VIEWER.into(),
        problem: "not found beside posefuse, on PATH or in $POSEFUSE_VIEWER; build it with \
                  'cargo build --release -p posefuse-viewer' (or install it with \
                  'cargo install --path viewer')"
            .into(),
    })?;
    let status = Command::new(&viewer)
        .args(&a.args)
        .status()
        .map_err(|e| CliError::Program {
            program: viewer.display().to_string(),
            problem: format!("cannot be started: {e}"),
        })?;
    // The viewer printed its own one-line error; its code is ours.
    let code = status.code().unwrap_or_else(|| {
        #[cfg(unix)]
        {
            use std::os::unix::process::ExitStatusExt;
            128 + status.signal().unwrap_or(0)
        }
        #[cfg(not(unix))]
        {
            70
        }
    });
    std::process::exit(code)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_viewer_is_found_by_override_then_beside_then_path() {
        let root = std::env::temp_dir().join(format!("posefuse-view-{}", std::process::id()));
        let (beside, on_path) = (root.join("bin"), root.join("path"));
        for d in [&beside, &on_path] {
            std::fs::create_dir_all(d).unwrap();
        }
        let name = format!("{VIEWER}{}", std::env::consts::EXE_SUFFIX);
        std::fs::write(on_path.join(&name), b"").unwrap();
        let path = std::env::join_paths([root.join("nowhere"), on_path.clone()]).unwrap();
        assert_eq!(
            find_viewer(None, Some(&beside), Some(path.clone())),
            Some(on_path.join(&name))
        );
        std::fs::write(beside.join(&name), b"").unwrap();
        assert_eq!(
            find_viewer(None, Some(&beside), Some(path.clone())),
            Some(beside.join(&name))
        );
        let chosen = PathBuf::from("/opt/viewer");
        assert_eq!(
            find_viewer(Some(chosen.clone()), Some(&beside), Some(path)),
            Some(chosen)
        );
        assert_eq!(find_viewer(None, Some(&root), None), None);
        std::fs::remove_dir_all(&root).unwrap();
    }
}
