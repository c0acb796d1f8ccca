//! Durable file writes, the one policy of every tool: a file is replaced through a temporary
//! sibling that is synced and then renamed over it, so readers see the old or the complete new
//! content, never a mix, and a crash leaves no half file behind.
//!
//! Folders that are themselves swapped in by a rename (training checkpoints) write their files
//! with [`write_synced`] and make the folder's entries durable with [`sync_dir`] before the swap.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use tempfile::NamedTempFile;

use crate::error::{DataError, Result};

/// Replaces `path` by `bytes` atomically, creating the parent folders: a temporary file in the
/// same folder is written, synced and renamed over `path`, then the folder is synced so that
/// the rename survives a crash. Errors name `path` (or the folder that cannot be created).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let dir = parent_dir(path);
    fs::create_dir_all(&dir).map_err(|e| DataError::io(&dir, e))?;
    let mut tmp = temp_file_in(&dir).map_err(|e| DataError::io(path, e))?;
    tmp.write_all(bytes)
        .and_then(|()| tmp.as_file().sync_all())
        .map_err(|e| DataError::io(path, e))?;
    // On failure the temporary file is dropped, which removes it.
    tmp.persist(path)
        .map_err(|e| DataError::io(path, e.error))?;
    sync_dir(&dir)
}

/// Writes `bytes` to a new or truncated `path` and flushes them to the disk. Not atomic on its
/// own: for files in a folder that is renamed into place once complete.
pub fn write_synced(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut file = fs::File::create(path).map_err(|e| DataError::io(path, e))?;
    file.write_all(bytes)
        .and_then(|()| file.sync_all())
        .map_err(|e| DataError::io(path, e))
}

/// Makes a folder's entries (creations, renames) durable.
pub fn sync_dir(dir: &Path) -> Result<()> {
    fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|e| DataError::io(dir, e))
}

/// Creates the folder `dir` and proves it writable by creating a temporary file in it (named as
/// [`write_atomic`]'s, `.*.tmp`, and removed at once), so that a tool can stop before its work
/// rather than at its first write.
pub fn check_writable(dir: &Path) -> Result<()> {
    fs::create_dir_all(dir).map_err(|e| DataError::io(dir, e))?;
    temp_file_in(dir)
        .map(drop)
        .map_err(|e| DataError::io(dir, e))
}

/// A temporary file in `dir` with the permissions a plainly created file gets (`0o666` less the
/// umask), rather than the owner-only ones of a temporary file: it becomes the result.
fn temp_file_in(dir: &Path) -> std::io::Result<NamedTempFile> {
    let mut builder = tempfile::Builder::new();
    builder.prefix(".").suffix(".tmp");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(fs::Permissions::from_mode(0o666));
    }
    builder.tempfile_in(dir)
}

/// The folder holding `path` (`.` for a bare file name).
fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The names of the entries of `dir`, sorted.
    fn entries(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    #[test]
    fn write_atomic_replaces_creates_folders_and_leaves_no_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        let sub = dir.path().join("a").join("b");
        let path = sub.join("x.txt");
        write_atomic(&path, b"old").unwrap();
        write_atomic(&path, b"new").unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"new");
        assert_eq!(entries(&sub), ["x.txt"]);
    }

    #[cfg(unix)]
    #[test]
    fn written_files_get_ordinary_permissions() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let (atomic, plain) = (dir.path().join("a.txt"), dir.path().join("b.txt"));
        write_atomic(&atomic, b"x").unwrap();
        fs::write(&plain, b"x").unwrap();
        let mode = |p: &Path| fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&atomic), mode(&plain));
    }

    #[test]
    fn a_failed_replace_names_the_file_and_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        // A folder where the file should go makes the rename fail.
        let path = dir.path().join("taken");
        fs::create_dir_all(path.join("inner")).unwrap();
        let err = write_atomic(&path, b"x").unwrap_err().to_string();
        assert!(err.starts_with(&path.display().to_string()), "{err}");
        assert_eq!(entries(dir.path()), ["taken"]);
    }

    #[test]
    fn check_writable_creates_the_folder_and_leaves_it_empty() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("a").join("b");
        check_writable(&out).unwrap();
        assert!(entries(&out).is_empty());
        let file = dir.path().join("file");
        fs::write(&file, b"").unwrap();
        let err = check_writable(&file).unwrap_err().to_string();
        assert!(err.starts_with(&file.display().to_string()), "{err}");
    }

    #[test]
    fn write_synced_errors_name_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("missing").join("x.bin");
        let err = write_synced(&path, b"x").unwrap_err();
        assert!(err.to_string().contains("x.bin"), "{err}");
        write_synced(&dir.path().join("y.bin"), b"y").unwrap();
        sync_dir(dir.path()).unwrap();
        assert_eq!(fs::read(dir.path().join("y.bin")).unwrap(), b"y");
    }
}
