//! Output files that are never destroyed or half-written: every file the `posefuse` binary
//! writes (safetensors, OBJ/PLY meshes, JSON) goes through this module.
//!
//! - [`FilesRead`] records the files a command reads (device and inode on Unix, canonical
//!   path elsewhere). [`OutputSet::plan`] refuses, before any work is done, an output that is
//!   one of them (also through a symbolic or hard link), an output named twice, an output
//!   path that is a directory, and an output whose directory is missing, not a directory or
//!   not writable.
//! - [`OutputSet::stage`] writes the complete contents to a temporary file in the output's
//!   own directory, then flushes and fsyncs it. On Linux the temporary file has no name
//!   (`O_TMPFILE`) until it is complete, so even a killed process (SIGKILL, SIGXFSZ) leaves
//!   nothing behind; elsewhere, or on a file system without `O_TMPFILE`, it is
//!   `.NAME.posefuse-PID-N.tmp`, removed on any error.
//! - [`OutputSet::commit`] renames every staged file over its final name only once all of them
//!   are staged, then fsyncs the directories: a command whose second file fails replaces none
//!   of the existing ones.
//!
//! A reader of a final name therefore sees the previous file or the complete new one, never a
//! mix or a truncated file. The new file takes the permission bits of the file it replaces. An
//! output path that is a symbolic link replaces the file the link points to. An existing
//! output that is not a regular file (`/dev/null`, `/dev/stdout`, a FIFO) cannot be replaced
//! atomically and is written in place, at commit.
//!
//! A write past `ulimit -f` raises SIGXFSZ, which kills the process unless it is ignored; the
//! `posefuse` binary ignores it, so such a write fails with EFBIG and a one-line error.

use std::ffi::OsString;
use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Errors from checking or writing an output file. None of them leaves a partial file under
/// the final name.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// The output is a file the command reads.
    #[error("{output}: is the same file as {role} {input}, which this command reads: refusing to write over it")]
    SameFile {
        /// The output path.
        output: PathBuf,
        /// What the input is (a flag such as `--weights`).
        role: String,
        /// The input path.
        input: PathBuf,
    },
    /// Two outputs of one command are the same file.
    #[error("{output}: named twice as an output of this command (also as {other})")]
    Duplicate {
        /// The output path.
        output: PathBuf,
        /// The other output naming the same file.
        other: PathBuf,
    },
    /// The output path names a directory (or nothing a file can be written to).
    #[error("{output}: {problem}: expected the path of a file")]
    NotAFile {
        /// The output path.
        output: PathBuf,
        /// What it is.
        problem: &'static str,
    },
    /// The output's directory cannot take the file.
    #[error("{output}: output directory {dir} {problem}")]
    Directory {
        /// The output path.
        output: PathBuf,
        /// Its directory.
        dir: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// Writing, syncing or renaming failed.
    #[error("{output}: {op}: {source}")]
    Io {
        /// The output path.
        output: PathBuf,
        /// What failed, and what that left.
        op: &'static str,
        /// The OS error.
        source: io::Error,
    },
}

/// A file's identity: device and inode on Unix (hard and symbolic links compare equal),
/// the canonical path elsewhere.
#[derive(Clone, Debug, PartialEq, Eq)]
struct FileId {
    #[cfg(unix)]
    dev_ino: (u64, u64),
    #[cfg(not(unix))]
    canonical: PathBuf,
}

/// The identity of an existing file (following symbolic links); `None` if it does not exist.
fn file_id(path: &Path) -> Option<FileId> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        let m = fs::metadata(path).ok()?;
        Some(FileId {
            dev_ino: (m.dev(), m.ino()),
        })
    }
    #[cfg(not(unix))]
    {
        Some(FileId {
            canonical: fs::canonicalize(path).ok()?,
        })
    }
}

/// The files a command reads, so that no output overwrites one of them.
#[derive(Clone, Debug, Default)]
pub struct FilesRead {
    files: Vec<(String, PathBuf, FileId)>,
}

impl FilesRead {
    /// No files.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records a file the command reads, `role` naming it in errors (e.g. `--weights`). A
    /// path that does not exist is skipped: it cannot be an output's file, and reading it
    /// fails with its own error.
    pub fn add(&mut self, role: &str, path: impl AsRef<Path>) -> &mut Self {
        let path = path.as_ref();
        if let Some(id) = file_id(path) {
            self.files.push((role.to_string(), path.to_path_buf(), id));
        }
        self
    }

    /// Refuses `output` if it is (or links to) one of the recorded files.
    pub fn check(&self, output: &Path) -> Result<(), OutputError> {
        let Some(id) = file_id(output) else {
            return Ok(());
        };
        match self.files.iter().find(|(_, _, f)| *f == id) {
            Some((role, input, _)) => Err(OutputError::SameFile {
                output: output.to_path_buf(),
                role: role.clone(),
                input: input.clone(),
            }),
            None => Ok(()),
        }
    }
}

/// An output checked by [`OutputSet::plan`].
#[derive(Debug)]
struct Planned {
    /// As given.
    path: PathBuf,
    /// The file replaced: `path`, or what a symbolic link at `path` points to.
    dest: PathBuf,
    dir: PathBuf,
    name: OsString,
    /// Canonical directory + name: two outputs with the same key are one file.
    key: PathBuf,
    /// Present when the file exists.
    id: Option<FileId>,
    /// An existing file that is not a regular file: written in place at commit.
    special: bool,
}

/// A temporary file in the output's directory; removed (or, unnamed, simply closed) unless
/// it was renamed into place.
#[derive(Debug)]
struct Temp {
    file: Option<File>,
    /// Its name in the directory, once it has one.
    named: Option<PathBuf>,
}

static COUNTER: AtomicUsize = AtomicUsize::new(0);

fn temp_name(dir: &Path, name: &OsString) -> PathBuf {
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    dir.join(format!(
        ".{}.posefuse-{}-{n}.tmp",
        name.to_string_lossy(),
        std::process::id()
    ))
}

impl Temp {
    /// An unnamed file (Linux `O_TMPFILE`, when the file system has it and `/proc` can link
    /// it), else a new named one.
    fn create(dir: &Path, name: &OsString) -> io::Result<Temp> {
        #[cfg(target_os = "linux")]
        {
            use std::os::unix::fs::OpenOptionsExt;
            use std::os::unix::io::AsRawFd;
            if let Ok(file) = OpenOptions::new()
                .write(true)
                .mode(0o666)
                .custom_flags(libc::O_TMPFILE)
                .open(dir)
            {
                if Path::new(&format!("/proc/self/fd/{}", file.as_raw_fd())).exists() {
                    return Ok(Temp {
                        file: Some(file),
                        named: None,
                    });
                }
            }
        }
        let mut tries = 0;
        loop {
            let path = temp_name(dir, name);
            match OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(file) => {
                    return Ok(Temp {
                        file: Some(file),
                        named: Some(path),
                    })
                }
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists && tries < 100 => tries += 1,
                Err(e) => return Err(e),
            }
        }
    }

    fn file(&mut self) -> &mut File {
        self.file.as_mut().expect("open until linked")
    }

    /// Gives an unnamed file a (temporary) name in `dir`, then closes it.
    fn link(&mut self, dir: &Path, name: &OsString) -> io::Result<PathBuf> {
        if let Some(p) = &self.named {
            self.file = None;
            return Ok(p.clone());
        }
        #[cfg(target_os = "linux")]
        {
            use std::os::unix::ffi::OsStrExt;
            use std::os::unix::io::AsRawFd;
            let fd = self.file().as_raw_fd();
            let from = std::ffi::CString::new(format!("/proc/self/fd/{fd}")).expect("no NUL");
            loop {
                let to = temp_name(dir, name);
                let to_c = std::ffi::CString::new(to.as_os_str().as_bytes())
                    .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, "NUL in the path"))?;
                // SAFETY: both are valid NUL-terminated paths; linkat reads them only.
                let r = unsafe {
                    libc::linkat(
                        libc::AT_FDCWD,
                        from.as_ptr(),
                        libc::AT_FDCWD,
                        to_c.as_ptr(),
                        libc::AT_SYMLINK_FOLLOW,
                    )
                };
                if r == 0 {
                    self.named = Some(to.clone());
                    self.file = None;
                    return Ok(to);
                }
                let e = io::Error::last_os_error();
                if e.kind() != io::ErrorKind::AlreadyExists {
                    return Err(e);
                }
            }
        }
        #[cfg(not(target_os = "linux"))]
        {
            let _ = (dir, name);
            unreachable!("unnamed temporary files exist only on Linux")
        }
    }
}

impl Drop for Temp {
    fn drop(&mut self) {
        self.file = None;
        if let Some(p) = self.named.take() {
            let _ = fs::remove_file(p);
        }
    }
}

#[derive(Debug)]
enum Contents {
    Temp(Temp),
    /// For a special file: written in place at commit.
    Bytes(Vec<u8>),
}

#[derive(Debug)]
struct Staged {
    planned: usize,
    contents: Contents,
}

/// The files one command writes: checked up front ([`plan`](Self::plan)), written to
/// temporary files ([`stage`](Self::stage)) and renamed into place together
/// ([`commit`](Self::commit)). Dropping the set before `commit` removes every temporary
/// file and replaces nothing.
#[derive(Debug)]
pub struct OutputSet {
    reads: FilesRead,
    planned: Vec<Planned>,
    staged: Vec<Staged>,
}

fn io_error<'a>(output: &'a Path, op: &'static str) -> impl FnOnce(io::Error) -> OutputError + 'a {
    move |source| OutputError::Io {
        output: output.to_path_buf(),
        op,
        source,
    }
}

impl OutputSet {
    /// Outputs of a command that reads `reads`.
    pub fn new(reads: FilesRead) -> Self {
        OutputSet {
            reads,
            planned: Vec::new(),
            staged: Vec::new(),
        }
    }

    /// Checks `path` as an output of this command before any work: a file path (not a
    /// directory), in an existing, writable directory, not one of the files read, not
    /// another output of this set. Planning the same path again is a no-op.
    pub fn plan(&mut self, path: impl AsRef<Path>) -> Result<(), OutputError> {
        let path = path.as_ref();
        if self.find(path).is_some() {
            return Ok(());
        }
        let not_a_file = |problem| OutputError::NotAFile {
            output: path.to_path_buf(),
            problem,
        };
        let is_link = fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink());
        // A dangling link is replaced itself.
        let dest = if is_link {
            fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf())
        } else {
            path.to_path_buf()
        };
        let name = dest
            .file_name()
            .ok_or_else(|| not_a_file("names a directory"))?
            .to_os_string();
        let dir = match dest.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let dir_error = |problem: String| OutputError::Directory {
            output: path.to_path_buf(),
            dir: dir.clone(),
            problem,
        };
        match fs::metadata(&dir) {
            Ok(m) if m.is_dir() => {}
            Ok(_) => return Err(dir_error("is not a directory".into())),
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Err(dir_error("does not exist".into())),
            Err(e) => return Err(dir_error(format!("cannot be read: {e}"))),
        }
        let meta = fs::metadata(&dest).ok();
        if meta.as_ref().is_some_and(|m| m.is_dir()) {
            return Err(not_a_file("is a directory"));
        }
        let special = meta.as_ref().is_some_and(|m| !m.is_file());
        self.reads.check(path)?;
        let id = file_id(&dest);
        let key = fs::canonicalize(&dir).unwrap_or_else(|_| dir.clone()).join(&name);
        if let Some(other) = self
            .planned
            .iter()
            .find(|p| p.key == key || (id.is_some() && p.id == id))
        {
            return Err(OutputError::Duplicate {
                output: path.to_path_buf(),
                other: other.path.clone(),
            });
        }
        if !special {
            // The probe is what staging will do; an unnamed probe leaves no trace.
            Temp::create(&dir, &name).map_err(|e| dir_error(format!("is not writable: {e}")))?;
        }
        self.planned.push(Planned {
            path: path.to_path_buf(),
            dest,
            dir,
            name,
            key,
            id,
            special,
        });
        Ok(())
    }

    fn find(&self, path: &Path) -> Option<usize> {
        self.planned.iter().position(|p| p.path == path)
    }

    /// Writes `bytes` as the new contents of `path` (planning it first if it was not) to a
    /// temporary file, flushed and fsynced; no existing file changes until
    /// [`commit`](Self::commit).
    pub fn stage(&mut self, path: impl AsRef<Path>, bytes: &[u8]) -> Result<(), OutputError> {
        let path = path.as_ref();
        self.plan(path)?;
        let i = self.find(path).expect("planned above");
        if self.staged.iter().any(|s| s.planned == i) {
            return Err(OutputError::Duplicate {
                output: path.to_path_buf(),
                other: path.to_path_buf(),
            });
        }
        let p = &self.planned[i];
        if p.special {
            self.staged.push(Staged {
                planned: i,
                contents: Contents::Bytes(bytes.to_vec()),
            });
            return Ok(());
        }
        let op = "writing the temporary file (nothing was replaced)";
        let mut temp = Temp::create(&p.dir, &p.name).map_err(io_error(path, op))?;
        if let Ok(m) = fs::metadata(&p.dest) {
            // Best effort: a file we cannot chmod keeps the default mode.
            let _ = temp.file().set_permissions(m.permissions());
        }
        // In pieces, so that a large file is interruptible between writes.
        for chunk in bytes.chunks(1 << 20) {
            temp.file().write_all(chunk).map_err(io_error(path, op))?;
        }
        temp.file().flush().map_err(io_error(path, op))?;
        temp.file()
            .sync_all()
            .map_err(io_error(path, "syncing the temporary file (nothing was replaced)"))?;
        self.staged.push(Staged {
            planned: i,
            contents: Contents::Temp(temp),
        });
        Ok(())
    }

    /// Moves every staged file into place: special files are written in place, temporary
    /// files get a name in their directory, then each is renamed over its final name, then
    /// the directories are fsynced. Only a failing `rename(2)` itself (after every file was
    /// written) can leave some outputs replaced and others not; the error says so.
    pub fn commit(mut self) -> Result<(), OutputError> {
        let staged = std::mem::take(&mut self.staged);
        for s in &staged {
            if let Contents::Bytes(bytes) = &s.contents {
                let p = &self.planned[s.planned];
                let op = "writing in place (not a regular file)";
                let mut f = OpenOptions::new()
                    .write(true)
                    .truncate(true)
                    .open(&p.dest)
                    .map_err(io_error(&p.path, op))?;
                f.write_all(bytes)
                    .and_then(|_| f.flush())
                    .map_err(io_error(&p.path, op))?;
            }
        }
        let mut named = Vec::new();
        let mut temps = Vec::new();
        for s in staged {
            if let Contents::Temp(mut t) = s.contents {
                let p = &self.planned[s.planned];
                let from = t
                    .link(&p.dir, &p.name)
                    .map_err(io_error(&p.path, "naming the temporary file (nothing was replaced)"))?;
                named.push((s.planned, from));
                temps.push(t);
            }
        }
        for (done, ((i, from), t)) in named.iter().zip(temps.iter_mut()).enumerate() {
            let p = &self.planned[*i];
            let op = if done == 0 {
                "renaming into place (nothing was replaced)"
            } else {
                "renaming into place (the outputs before it were replaced)"
            };
            fs::rename(from, &p.dest).map_err(io_error(&p.path, op))?;
            t.named = None;
        }
        let mut dirs: Vec<&Path> = named.iter().map(|(i, _)| self.planned[*i].dir.as_path()).collect();
        dirs.sort();
        dirs.dedup();
        for dir in dirs {
            if let Err(e) = File::open(dir).and_then(|d| d.sync_all()) {
                log::warn!("{}: fsync of the directory failed: {e}", dir.display());
            }
        }
        Ok(())
    }
}

/// Writes one file atomically (temporary file, fsync, rename, fsync of the directory): the
/// previous file stays whole until the new one is complete.
pub fn write_atomic(path: impl AsRef<Path>, bytes: &[u8]) -> Result<(), OutputError> {
    let mut set = OutputSet::new(FilesRead::new());
    set.stage(path, bytes)?;
    set.commit()
}
