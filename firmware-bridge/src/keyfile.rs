//! Key files: a robot's pre-shared key as 64 hex digits and a newline,
//! readable by its owner only.
//!
//! [`generate`] draws a key from the operating system's generator;
//! [`write_new`] stores one in a file it creates (never over an existing
//! one) with mode 0600; [`read`] refuses a file that others may read, as
//! `ssh` does with private keys, because whoever reads it can move the
//! robot.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use rand::Rng;

use crate::wire::{KEY_LEN, KeyError, Psk};

/// Why a key file cannot be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum KeyFileError {
    /// It cannot be read, created or written.
    #[error("key file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Group or others may read or write it.
    #[error(
        "key file {path} has mode {mode:03o}: others may read it (and move the robot); \
         `chmod 600 {path}`"
    )]
    Permissions {
        /// The file.
        path: PathBuf,
        /// Its permission bits.
        mode: u32,
    },
    /// Its contents are not a key.
    #[error("key file {path}: {source}")]
    Contents {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        source: KeyError,
    },
}

/// A new key from the operating system's generator.
pub fn generate() -> Psk {
    let mut key = [0u8; KEY_LEN];
    rand::rng().fill_bytes(&mut key);
    Psk::new(key)
}

/// Reads the key in `path`.
///
/// Errors: it cannot be read; group or others have any access to it
/// (Unix); it is not 64 hex digits.
pub fn read(path: impl AsRef<Path>) -> Result<Psk, KeyFileError> {
    let path = path.as_ref();
    let io = |source| KeyFileError::Io {
        path: path.to_path_buf(),
        source,
    };
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = fs::metadata(path).map_err(io)?.permissions().mode() & 0o777;
        if mode & 0o077 != 0 {
            return Err(KeyFileError::Permissions {
                path: path.to_path_buf(),
                mode,
            });
        }
    }
    let text = fs::read_to_string(path).map_err(io)?;
    Psk::from_hex(&text).map_err(|source| KeyFileError::Contents {
        path: path.to_path_buf(),
        source,
    })
}

/// Writes `key` into a new file `path`, mode 0600 (Unix).
///
/// Errors: the file exists (a key is never overwritten: robots provisioned
/// with it would be locked out), or cannot be created or written.
pub fn write_new(path: impl AsRef<Path>, key: &Psk) -> Result<(), KeyFileError> {
    let path = path.as_ref();
    let io = |source| KeyFileError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut options = fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(0o600);
    }
    let mut file = options.open(path).map_err(io)?;
    let mut hex = [0u8; 2 * KEY_LEN];
    key.write_hex(&mut hex);
    file.write_all(&hex).map_err(io)?;
    file.write_all(b"\n").map_err(io)?;
    file.sync_all().map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::format;
    use std::string::ToString;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("tactile-keyfile-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        let _ = fs::remove_file(&p);
        p
    }

    #[test]
    fn a_written_key_reads_back_and_is_never_overwritten() {
        let p = scratch("robot.key");
        let key = generate();
        write_new(&p, &key).unwrap();
        assert_eq!(read(&p).unwrap(), key);
        assert_eq!(fs::read(&p).unwrap().len(), 65);
        let err = write_new(&p, &generate()).unwrap_err();
        assert!(matches!(err, KeyFileError::Io { .. }), "{err}");
        assert_eq!(read(&p).unwrap(), key);
        assert_ne!(generate(), generate());
    }

    #[cfg(unix)]
    #[test]
    fn a_key_file_others_can_read_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let p = scratch("open.key");
        write_new(&p, &generate()).unwrap();
        fs::set_permissions(&p, fs::Permissions::from_mode(0o644)).unwrap();
        let err = read(&p).unwrap_err();
        assert!(
            matches!(err, KeyFileError::Permissions { mode: 0o644, .. }),
            "{err}"
        );
        assert!(err.to_string().contains("chmod 600"), "{err}");
    }

    #[test]
    fn a_file_that_is_not_a_key_says_why() {
        let p = scratch("short.key");
        write_new(&p, &generate()).unwrap();
        #[cfg(unix)]
        {
            use std::os::unix::fs::OpenOptionsExt;
            let _ = fs::remove_file(&p);
            fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .mode(0o600)
                .open(&p)
                .unwrap()
                .write_all(b"abcd\n")
                .unwrap();
        }
        let err = read(&p).unwrap_err();
        assert!(
            matches!(
                err,
                KeyFileError::Contents {
                    source: KeyError::Length { digits: 4 },
                    ..
                }
            ),
            "{err}"
        );
    }
}
