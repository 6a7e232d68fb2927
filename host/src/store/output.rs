//! The one write protocol for everything `mcam` writes (acquisition, import and replay stores,
//! RECON.zarr, calibration files, PNG previews, recordings):
//!
//! - **Claimed before any work.** A store (a directory) is claimed by creating it atomically
//!   (`mkdir`, which exactly one of two racing writers wins) and then a writer's lock file
//!   inside it ([`LOCK_FILE`], created exclusively, naming the process and its command),
//!   held for the writer's life. A second writer fails at once, naming the first; a directory
//!   left by a killed writer names its last writer and needs `--force`. A file is claimed by
//!   checking its place (missing parent directories are created) and that nothing is there;
//!   a recording, which is written as it streams, by creating it empty and exclusively.
//! - **Published whole.** A file is written beside its name and then renamed over it (or, where
//!   overwriting was not asked for, hard-linked to it, which fails if the name appeared since),
//!   so a reader sees the old file, the new one or none, never a torn one. Store metadata goes
//!   the same way (`store.rs`).
//! - **Never overwritten unasked.** Without [`Overwrite::Replace`] (`--force`) an existing
//!   output is refused; with it, only an empty directory or a Zarr store (a directory with a
//!   `zarr.json`) is replaced, never any other directory.

use std::io::Write;
use std::path::{Path, PathBuf};

/// The writer's lock file in a store being written.
pub const LOCK_FILE: &str = ".mcam-writer.json";

/// What to do where an output exists already.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Overwrite {
    /// Refuse (the default).
    #[default]
    Refuse,
    /// Replace it (`--force`).
    Replace,
}

impl Overwrite {
    /// [`Overwrite::Replace`] where `force` is set.
    pub fn from_force(force: bool) -> Self {
        if force { Self::Replace } else { Self::Refuse }
    }
}

/// Why an output could not be claimed or written.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// Something is there already and overwriting was not asked for.
    #[error("{path} already exists{holder} (use --force to replace it)")]
    Exists {
        /// The output.
        path: PathBuf,
        /// Who wrote or writes it, where known (", written by ...").
        holder: String,
    },
    /// Another writer holds the store now.
    #[error("{path} is being written by {holder}")]
    Busy {
        /// The store.
        path: PathBuf,
        /// The other writer.
        holder: String,
    },
    /// `--force` was given for something that is not a store.
    #[error("{path} is a directory but not a Zarr store (no zarr.json); not replacing it")]
    NotAStore {
        /// The directory.
        path: PathBuf,
    },
    /// The filesystem refused.
    #[error("{path}: {source}")]
    Io {
        /// The path involved.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
}

impl OutputError {
    /// What is wrong, without the path (for messages that name it already).
    pub fn reason(&self) -> String {
        match self {
            Self::Exists { holder, .. } => {
                format!("already exists{holder} (use --force to replace it)")
            }
            Self::Busy { holder, .. } => format!("is being written by {holder}"),
            Self::NotAStore { .. } => {
                "is a directory but not a Zarr store (no zarr.json); not replacing it".into()
            }
            Self::Io { path, source } => format!("{}: {source}", path.display()),
        }
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Whether a lock's writer still runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Liveness {
    /// On this machine, running (or this machine cannot tell).
    Running,
    /// On this machine, ended.
    Ended,
    /// On another machine: unknown here.
    Elsewhere,
}

/// A lock file's writer and whether it runs.
fn lock_holder(lock: &Path) -> Option<(crate::schema::writer::WriterLock, Liveness)> {
    let text = std::fs::read_to_string(lock).ok()?;
    let record = crate::schema::writer::WriterLock::parse(&text)?;
    let here = crate::schema::writer::this_host();
    if record.host.is_some() && here.is_some() && record.host != here {
        return Some((record, Liveness::Elsewhere));
    }
    let ended =
        Path::new("/proc").exists() && !Path::new(&format!("/proc/{}", record.pid)).exists();
    let state = if ended {
        Liveness::Ended
    } else {
        Liveness::Running
    };
    Some((record, state))
}

/// Who holds a lock file, in words ("pid 123 (mcam acquire ...)"; ", no longer running"
/// where it ran on this machine and has ended; " on HOST" where it runs on another).
fn holder(lock: &Path) -> Option<String> {
    let (record, state) = lock_holder(lock)?;
    let (pid, command) = (record.pid, &record.command);
    Some(match state {
        Liveness::Running => format!("pid {pid} ({command})"),
        Liveness::Ended => format!("pid {pid} ({command}), no longer running"),
        Liveness::Elsewhere => format!(
            "pid {pid} on {} ({command})",
            record.host.as_deref().unwrap_or("another machine")
        ),
    })
}

/// A part writer ([`PartClaim`]) running on this machine in the store at `path`, in words.
fn live_part(path: &Path) -> Option<String> {
    let entries = std::fs::read_dir(path).ok()?;
    entries.flatten().find_map(|e| {
        let name = e.file_name();
        let lock = path.join(&name);
        (name.to_string_lossy().starts_with(PART_LOCK_PREFIX)
            && matches!(lock_holder(&lock), Some((_, Liveness::Running))))
        .then(|| holder(&lock))
        .flatten()
    })
}

/// The prefix of a part writer's lock file ([`PartClaim`]).
pub const PART_LOCK_PREFIX: &str = ".mcam-part-";

/// Frames of an existing store claimed by one of several writers ([`crate::reconstruction::part`]):
/// refused while the store's own writer ([`LOCK_FILE`]) runs (its lock, left by a writer that
/// ended on this machine, is removed), or while another process on this machine holds the same
/// part; a part lock left by a process that ended, or by one on another machine (a scheduler
/// runs one task per part), is taken over. Dropping it removes the lock.
#[derive(Debug)]
pub struct PartClaim {
    lock: PathBuf,
}

impl PartClaim {
    /// Claim part `name` (a file-name-safe tag such as `frames-2-4`) of the store at `path`.
    pub fn new(path: &Path, name: &str) -> Result<Self, OutputError> {
        let main = path.join(LOCK_FILE);
        match lock_holder(&main) {
            Some((_, Liveness::Running | Liveness::Elsewhere)) => {
                return Err(OutputError::Busy {
                    path: path.to_path_buf(),
                    holder: holder(&main).unwrap_or_else(|| "another writer".into()),
                });
            }
            // The store's writer was killed here: its lock says nothing true any more.
            Some((_, Liveness::Ended)) => {
                let _ = std::fs::remove_file(&main);
            }
            None => {}
        }
        let lock = path.join(format!("{PART_LOCK_PREFIX}{name}.json"));
        if let Some((record, Liveness::Running)) = lock_holder(&lock)
            && record.pid != std::process::id()
        {
            return Err(OutputError::Busy {
                path: path.to_path_buf(),
                holder: holder(&lock).unwrap_or_else(|| "another writer".into()),
            });
        }
        let record = crate::schema::writer::WriterLock::of_this_process();
        let text = serde_json::to_string(&record).unwrap_or_default();
        publish(&lock, text.as_bytes(), Overwrite::Replace)?;
        Ok(Self { lock })
    }
}

impl Drop for PartClaim {
    fn drop(&mut self) {
        // A lock left behind names its writer, which is not running.
        let _ = std::fs::remove_file(&self.lock);
    }
}

/// Create the missing parent directories of `path`.
fn make_parent(path: &Path) -> Result<(), OutputError> {
    match path.parent().filter(|p| !p.as_os_str().is_empty()) {
        Some(parent) => std::fs::create_dir_all(parent).map_err(io(parent)),
        None => Ok(()),
    }
}

/// A store directory claimed for writing: created (or found empty) and locked. Dropping it
/// removes the lock (the store's own attributes say whether the writer finished), and the
/// directory too if the claim created it and nothing was written into it.
#[derive(Debug)]
pub struct StoreClaim {
    path: PathBuf,
    lock: PathBuf,
    created: bool,
}

impl StoreClaim {
    /// Claim the store directory `path` (missing parents are created); the lock names this
    /// process and its command line.
    pub fn new(path: &Path, overwrite: Overwrite) -> Result<Self, OutputError> {
        make_parent(path)?;
        let lock = path.join(LOCK_FILE);
        let mut created = true;
        match std::fs::create_dir(path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                if !path.is_dir() {
                    return Err(OutputError::Exists {
                        path: path.to_path_buf(),
                        holder: " (a file)".into(),
                    });
                }
                let empty = std::fs::read_dir(path).map_err(io(path))?.next().is_none();
                // An empty directory the user made stays theirs; a replaced store is remade.
                created = !empty;
                if !empty {
                    // A writer running here blocks; one named on another machine cannot be
                    // asked, so only `--force` passes it (the user says it has ended).
                    let blocking = match lock_holder(&lock) {
                        Some((_, Liveness::Running)) => true,
                        Some((_, Liveness::Elsewhere)) => overwrite == Overwrite::Refuse,
                        _ => false,
                    };
                    if blocking {
                        return Err(OutputError::Busy {
                            path: path.to_path_buf(),
                            holder: holder(&lock).unwrap_or_else(|| "another writer".into()),
                        });
                    }
                    if let Some(h) = live_part(path) {
                        return Err(OutputError::Busy {
                            path: path.to_path_buf(),
                            holder: h,
                        });
                    }
                    if overwrite == Overwrite::Refuse {
                        return Err(OutputError::Exists {
                            path: path.to_path_buf(),
                            holder: holder(&lock)
                                .map(|h| format!(", left by {h}"))
                                .unwrap_or_default(),
                        });
                    }
                    if !path.join("zarr.json").is_file() {
                        return Err(OutputError::NotAStore {
                            path: path.to_path_buf(),
                        });
                    }
                    // Moved aside first, so that the name is free in one step, then removed.
                    let aside =
                        path.with_extension(format!("mcam-replaced-{}", std::process::id()));
                    std::fs::rename(path, &aside).map_err(io(path))?;
                    std::fs::remove_dir_all(&aside).map_err(io(&aside))?;
                    std::fs::create_dir(path).map_err(io(path))?;
                }
            }
            Err(e) => return Err(io(path)(e)),
        }
        let mut file = match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&lock)
        {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                return Err(OutputError::Busy {
                    path: path.to_path_buf(),
                    holder: holder(&lock).unwrap_or_else(|| "another writer".into()),
                });
            }
            Err(e) => return Err(io(&lock)(e)),
        };
        let record = crate::schema::writer::WriterLock::of_this_process();
        let text = serde_json::to_string(&record).unwrap_or_default();
        file.write_all(text.as_bytes()).map_err(io(&lock))?;
        Ok(Self {
            path: path.to_path_buf(),
            lock,
            created,
        })
    }

    /// The store's directory.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for StoreClaim {
    fn drop(&mut self) {
        // Nothing to report it to: a lock left behind names its writer, which is not running.
        let _ = std::fs::remove_file(&self.lock);
        if self.created {
            // Removes only an empty directory: a claim whose writer failed before writing.
            let _ = std::fs::remove_dir(&self.path);
        }
    }
}

/// A file output checked before any work, written by [`FileClaim::publish`].
#[derive(Debug, Clone)]
pub struct FileClaim {
    path: PathBuf,
    overwrite: Overwrite,
}

impl FileClaim {
    /// Claim `path` (missing parent directories are created): it must not exist unless
    /// `overwrite` replaces it, and must not be a directory.
    pub fn new(path: &Path, overwrite: Overwrite) -> Result<Self, OutputError> {
        make_parent(path)?;
        if path.is_dir() {
            return Err(OutputError::Exists {
                path: path.to_path_buf(),
                holder: " (a directory)".into(),
            });
        }
        if path.exists() && overwrite == Overwrite::Refuse {
            return Err(OutputError::Exists {
                path: path.to_path_buf(),
                holder: String::new(),
            });
        }
        Ok(Self {
            path: path.to_path_buf(),
            overwrite,
        })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Write `bytes` whole under the claimed name.
    pub fn publish(&self, bytes: &[u8]) -> Result<(), OutputError> {
        publish(&self.path, bytes, self.overwrite)
    }
}

/// A raw link recording (`acquire --record-raw`) claimed before the acquisition: the file is
/// created empty (exclusively, unless replacing), so a second writer, an existing recording
/// or an unwritable place fails before any store is made, and its sidecar's name is claimed
/// with it. Dropped before [`keep`](Self::keep), it removes the empty file it created.
#[derive(Debug)]
pub struct RecordingClaim {
    path: PathBuf,
    sidecar: FileClaim,
    kept: bool,
}

impl RecordingClaim {
    /// Claim the recording `path` and its `sidecar`.
    pub fn new(path: &Path, sidecar: &Path, overwrite: Overwrite) -> Result<Self, OutputError> {
        let sidecar = FileClaim::new(sidecar, overwrite)?;
        make_parent(path)?;
        if path.is_dir() {
            return Err(OutputError::Exists {
                path: path.to_path_buf(),
                holder: " (a directory)".into(),
            });
        }
        let mut options = std::fs::OpenOptions::new();
        options.write(true);
        match overwrite {
            Overwrite::Refuse => options.create_new(true),
            Overwrite::Replace => options.create(true).truncate(true),
        };
        match options.open(path) {
            Ok(_) => Ok(Self {
                path: path.to_path_buf(),
                sidecar,
                kept: false,
            }),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Err(OutputError::Exists {
                path: path.to_path_buf(),
                holder: String::new(),
            }),
            Err(e) => Err(io(path)(e)),
        }
    }

    /// The recording's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The sidecar's claim.
    pub fn sidecar(&self) -> &FileClaim {
        &self.sidecar
    }

    /// The acquisition has started writing it: keep the file whatever happens next.
    pub fn keep(mut self) {
        self.kept = true;
    }
}

impl Drop for RecordingClaim {
    fn drop(&mut self) {
        if !self.kept && std::fs::metadata(&self.path).is_ok_and(|m| m.len() == 0) {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// Write `bytes` to `path` whole: into a temporary file beside it, then renamed over it
/// ([`Overwrite::Replace`]) or hard-linked to it, which fails if `path` exists
/// ([`Overwrite::Refuse`]).
pub fn publish(path: &Path, bytes: &[u8], overwrite: Overwrite) -> Result<(), OutputError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(io(&tmp))?;
    let done = match overwrite {
        Overwrite::Replace => std::fs::rename(&tmp, path),
        Overwrite::Refuse => std::fs::hard_link(&tmp, path),
    };
    let _ = std::fs::remove_file(&tmp);
    match done {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Err(OutputError::Exists {
            path: path.to_path_buf(),
            holder: String::new(),
        }),
        Err(e) => Err(io(path)(e)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_writer_is_refused_at_once_naming_the_first() {
        let dir = tempfile::tempdir().unwrap();
        let store = dir.path().join("a/b/s.zarr");
        let first = StoreClaim::new(&store, Overwrite::Refuse).unwrap();
        for overwrite in [Overwrite::Refuse, Overwrite::Replace] {
            let e = StoreClaim::new(&store, overwrite).unwrap_err().to_string();
            let me = format!("is being written by pid {}", std::process::id());
            assert!(e.contains(&me), "{e}");
        }
        std::fs::write(store.join("zarr.json"), "{}").unwrap();
        drop(first);
        // Released, the store is an ordinary existing output.
        let e = StoreClaim::new(&store, Overwrite::Refuse).unwrap_err();
        assert!(matches!(e, OutputError::Exists { .. }), "{e}");
        let again = StoreClaim::new(&store, Overwrite::Replace).unwrap();
        assert!(!again.path().join("zarr.json").exists());
    }

    #[test]
    fn force_replaces_only_stores_and_empty_directories() {
        let dir = tempfile::tempdir().unwrap();
        let home = dir.path().join("home");
        std::fs::create_dir(&home).unwrap();
        std::fs::write(home.join("thesis.tex"), "precious").unwrap();
        let e = StoreClaim::new(&home, Overwrite::Replace).unwrap_err();
        assert!(matches!(e, OutputError::NotAStore { .. }), "{e}");
        assert!(home.join("thesis.tex").exists());
        let empty = dir.path().join("empty");
        std::fs::create_dir(&empty).unwrap();
        drop(StoreClaim::new(&empty, Overwrite::Refuse).unwrap());
        assert!(empty.is_dir(), "a directory the user made stays");
        // One the claim made and nothing was written into goes with the claim.
        let unused = dir.path().join("unused.zarr");
        drop(StoreClaim::new(&unused, Overwrite::Refuse).unwrap());
        assert!(!unused.exists());
    }

    #[test]
    fn files_are_published_whole_and_not_over_what_exists() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("new/dir/cal.json");
        let claim = FileClaim::new(&f, Overwrite::Refuse).unwrap();
        claim.publish(b"one").unwrap();
        assert_eq!(std::fs::read(&f).unwrap(), b"one");
        // Appeared after the claim: still not overwritten.
        let e = claim.publish(b"two").unwrap_err();
        assert!(matches!(e, OutputError::Exists { .. }), "{e}");
        assert!(FileClaim::new(&f, Overwrite::Refuse).is_err());
        FileClaim::new(&f, Overwrite::Replace)
            .unwrap()
            .publish(b"three")
            .unwrap();
        assert_eq!(std::fs::read(&f).unwrap(), b"three");
        // No temporary file is left beside it.
        assert_eq!(std::fs::read_dir(f.parent().unwrap()).unwrap().count(), 1);
        assert!(FileClaim::new(dir.path(), Overwrite::Replace).is_err());
    }
}
