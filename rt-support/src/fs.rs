//! Files written at shutdown (never in a real-time loop).

use std::path::{Path, PathBuf};

/// Writes `bytes` to `path` through a temporary file and a rename, so that a reader never sees
/// a half-written file, whatever the exit path.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}

/// A directory made for one run of a tool, removed with its contents when dropped: on every way
/// out of the function that holds it (its end, an early return on an error, a panic unwinding).
#[derive(Debug)]
pub struct OwnedDir(PathBuf);

impl OwnedDir {
    /// Creates `path` (and its parents). The path should be the caller's own (its pid in the
    /// name): whatever is there already is removed with it.
    pub fn create(path: PathBuf) -> std::io::Result<Self> {
        std::fs::create_dir_all(&path)?;
        Ok(Self(path))
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for OwnedDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn an_atomic_write_leaves_no_temporary_file() {
        let dir = std::env::temp_dir().join(format!("rt_support_fs_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("s.json");
        super::write_atomically(&path, b"{}").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"{}");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_owned_directory_and_its_contents_go_on_an_early_return() {
        let path = std::env::temp_dir().join(format!("rt_support_owned_{}", std::process::id()));
        let early = || -> Result<(), String> {
            let dir = super::OwnedDir::create(path.join("run")).map_err(|e| e.to_string())?;
            std::fs::write(dir.path().join("summary.json"), b"{}").map_err(|e| e.to_string())?;
            Err("a child could not start".into())
        };
        assert!(early().is_err());
        assert!(path.is_dir(), "the parent it created stays");
        assert!(!path.join("run").exists(), "the owned directory is gone");
        std::fs::remove_dir_all(&path).unwrap();
    }
}
