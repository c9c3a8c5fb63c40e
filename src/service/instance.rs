//! Service side. One sead per configuration: an exclusive `flock` on a lock file next to the control socket
//! (`<socket>.lock`), taken before the socket or the bus is touched and held for the life of the process
//! (the kernel drops it when the process dies, however it dies). The file holds the holder's PID, so a
//! second sead can say who runs.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum InstanceError {
    #[error(
        "another sead (PID {holder}) already runs with control socket {socket} (it holds {lock}); \
         refusing to start: this process touched neither the socket nor the bus"
    )]
    Held {
        holder: String,
        socket: PathBuf,
        lock: PathBuf,
    },
    #[error("instance lock {lock}: {source}")]
    Io {
        lock: PathBuf,
        source: std::io::Error,
    },
}

/// Held while the process runs; dropping it (or the process ending) releases the lock.
#[derive(Debug)]
pub struct InstanceLock {
    _file: File,
    path: PathBuf,
}

impl InstanceLock {
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// The lock file of the instance serving `socket`.
pub fn lock_path(socket: &Path) -> PathBuf {
    let mut name = socket.file_name().unwrap_or_default().to_os_string();
    name.push(".lock");
    socket.with_file_name(name)
}

/// Take the instance lock of `socket`, or say which process holds it.
pub fn acquire(socket: &Path) -> Result<InstanceLock, InstanceError> {
    let lock = lock_path(socket);
    let io = |source| InstanceError::Io {
        lock: lock.clone(),
        source,
    };
    let mut file = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .mode(0o644)
        .open(&lock)
        .map_err(io)?;
    // SAFETY: flock on a file descriptor this function owns; no memory is passed.
    let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if rc != 0 {
        let err = std::io::Error::last_os_error();
        if err.raw_os_error() != Some(libc::EWOULDBLOCK) {
            return Err(io(err));
        }
        let mut text = String::new();
        let _ = file.read_to_string(&mut text);
        let holder = match text.trim() {
            "" => "unknown".to_string(),
            pid => pid.to_string(),
        };
        return Err(InstanceError::Held {
            holder,
            socket: socket.to_path_buf(),
            lock,
        });
    }
    file.set_len(0).map_err(io)?;
    file.rewind().map_err(io)?;
    writeln!(file, "{}", std::process::id()).map_err(io)?;
    Ok(InstanceLock {
        _file: file,
        path: lock,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lock_file_sits_next_to_the_socket() {
        assert_eq!(
            lock_path(Path::new("/run/sead/sead.sock")),
            PathBuf::from("/run/sead/sead.sock.lock")
        );
    }

    #[test]
    fn a_second_holder_is_refused_with_the_first_ones_pid_until_it_lets_go() {
        let dir = std::env::temp_dir().join(format!("sead-lock-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let sock = dir.join("a.sock");
        let first = acquire(&sock).expect("first");
        // flock locks belong to the open file description: a second open in this process conflicts too.
        let err = acquire(&sock).expect_err("second");
        let text = err.to_string();
        assert!(
            text.contains(&format!("PID {}", std::process::id())),
            "{text}"
        );
        assert!(text.contains("a.sock"), "{text}");
        assert!(!sock.exists(), "the socket path is not touched");
        drop(first);
        let again = acquire(&sock).expect("free again");
        assert_eq!(again.path(), lock_path(&sock));
        std::fs::remove_dir_all(&dir).expect("cleanup");
    }
}
