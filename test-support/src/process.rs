//! The shipped binaries as processes: a temp directory, a shipped config with its control socket moved
//! into it, `sead` started and waited for (SIGKILLed if the test ends without stopping it), `seactl` and raw
//! socket requests, `sea-sim` as a child, and a copy of a binary that another user can execute.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output};
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use serde_json::Value;

/// How long any wait here may take: a bound against a hang (this machine is shared and slow at times), not a
/// speed check; tests that judge time measure it themselves.
pub const WAIT_BOUND: Duration = Duration::from_secs(120);

/// The package's binary `name` (`sead`, `seactl`, `sea-sim`) beside the running test or bench: cargo puts
/// the binaries in the profile's folder and the test executables in its `deps/` (what `CARGO_BIN_EXE_*`
/// name at compile time).
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("the test's executable");
    let mut dir = exe.parent().expect("its folder").to_path_buf();
    if dir.ends_with("deps") {
        dir.pop();
    }
    let path = dir.join(name);
    assert!(path.exists(), "no {} (built by cargo test)", path.display());
    path
}

/// A fresh `sead-<name>-<pid>` in the temp folder (an old one of that name removed first).
pub fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sead-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// `config` (a TOML text) with its `[socket]` table's `path` set to `sock`.
pub fn with_socket(config: &str, sock: &Path) -> String {
    let mut text = String::with_capacity(config.len() + 64);
    let mut table = "";
    for l in config.lines() {
        if l.starts_with('[') {
            table = l.trim();
        }
        if table == "[socket]" && l.split('=').next().map(str::trim) == Some("path") {
            text.push_str(&format!("path = \"{}\"", sock.display()));
        } else {
            text.push_str(l);
        }
        text.push('\n');
    }
    assert!(
        text.contains(&format!("path = \"{}\"", sock.display())),
        "the config has no [socket] path to move"
    );
    text
}

/// `config` written to `dir/<name>.toml` with its socket at `dir/<name>.sock`: (config file, socket).
pub fn config_in(dir: &Path, name: &str, config: &str) -> (PathBuf, PathBuf) {
    let sock = dir.join(format!("{name}.sock"));
    let cfg = dir.join(format!("{name}.toml"));
    std::fs::write(&cfg, with_socket(config, &sock)).expect("config");
    (cfg, sock)
}

/// `seactl --socket SOCK ARGS...`.
pub fn seactl(sock: &Path, args: &[&str]) -> Output {
    Command::new(bin("seactl"))
        .arg("--socket")
        .arg(sock)
        .args(args)
        .output()
        .expect("seactl")
}

/// `seactl` that must succeed (its stderr in the message otherwise); its output.
pub fn seactl_ok(sock: &Path, args: &[&str]) -> Output {
    let out = seactl(sock, args);
    assert!(
        out.status.success(),
        "seactl {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// `seactl status --json` parsed (`None` while nobody answers).
pub fn status(sock: &Path) -> Option<Value> {
    let out = seactl(sock, &["status", "--json"]);
    out.status
        .success()
        .then(|| serde_json::from_slice(&out.stdout).expect("status JSON"))
}

/// One request line on the control socket, its reply as JSON (`None` while nobody listens).
pub fn request(sock: &Path, line: &str) -> Option<Value> {
    use std::io::{BufRead, BufReader, Write};
    let mut s = std::os::unix::net::UnixStream::connect(sock).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    writeln!(s, "{line}").ok()?;
    let mut reply = String::new();
    BufReader::new(s).read_line(&mut reply).ok()?;
    serde_json::from_str(&reply).ok()
}

/// Sends `signal` to the process `pid`.
pub fn signal(pid: u32, signal: Signal) {
    kill(Pid::from_raw(pid as i32), signal).unwrap_or_else(|e| panic!("{signal} to {pid}: {e}"));
}

/// A child process SIGKILLed (and reaped) when dropped, unless the test waited for it already.
pub struct Killed(pub Option<Child>);

impl Killed {
    pub fn child(&mut self) -> &mut Child {
        self.0.as_mut().expect("the child is still ours")
    }

    /// Takes the child over (it is no longer killed on drop).
    pub fn take(&mut self) -> Child {
        self.0.take().expect("the child is still ours")
    }
}

impl Drop for Killed {
    fn drop(&mut self) {
        if let Some(c) = &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A child process ended when dropped: SIGTERM, then SIGKILL after `grace` (a simulator that must leave the
/// bus, a candump).
pub struct Terminated {
    pub child: Child,
    grace: Duration,
}

impl Terminated {
    pub fn new(child: Child, grace: Duration) -> Self {
        Self { child, grace }
    }

    /// SIGKILL now (the process vanishes mid-run).
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Terminated {
    fn drop(&mut self) {
        let _ = kill(Pid::from_raw(self.child.id() as i32), Signal::SIGTERM);
        let t = Instant::now();
        while t.elapsed() < self.grace {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        self.kill();
    }
}

/// A running `sead` with its socket and its log (its stderr), SIGKILLed when dropped unless stopped.
pub struct Sead {
    process: Killed,
    pub sock: PathBuf,
    pub log: PathBuf,
    poll: Duration,
}

impl Sead {
    /// `sead --config CFG` (serving `sock`), its stderr into `log`, without systemd's `NOTIFY_SOCKET`.
    pub fn spawn(cfg: &Path, sock: &Path, log: &Path) -> Self {
        Self::spawn_with(cfg, sock, log, |_| {})
    }

    /// As [`Sead::spawn`], with `edit` applied to the command last (environment, arguments).
    pub fn spawn_with(
        cfg: &Path,
        sock: &Path,
        log: &Path,
        edit: impl FnOnce(&mut Command),
    ) -> Self {
        let mut c = Command::new(bin("sead"));
        c.arg("--config")
            .arg(cfg)
            .env_remove("NOTIFY_SOCKET")
            .stderr(std::fs::File::create(log).expect("log file"));
        edit(&mut c);
        Self {
            process: Killed(Some(c.spawn().expect("spawn sead"))),
            sock: sock.to_path_buf(),
            log: log.to_path_buf(),
            poll: Duration::from_millis(20),
        }
    }

    /// Status polls `every` apart from now on (an emulated guest wants fewer `seactl` runs).
    pub fn polling(mut self, every: Duration) -> Self {
        self.poll = every;
        self
    }

    /// `config` in `dir` as `<name>.toml` with its own socket, `sead` on it logging to `<name>.log`.
    pub fn on_config(dir: &Path, name: &str, config: &str) -> Self {
        let (cfg, sock) = config_in(dir, name, config);
        Self::spawn(&cfg, &sock, &dir.join(format!("{name}.log")))
    }

    pub fn id(&self) -> u32 {
        self.process.0.as_ref().expect("running").id()
    }

    pub fn child(&mut self) -> &mut Child {
        self.process.child()
    }

    /// Sends `signal` to sead.
    pub fn signal(&self, sig: Signal) {
        signal(self.id(), sig);
    }

    /// Its log so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    pub fn seactl(&self, args: &[&str]) -> Output {
        seactl(&self.sock, args)
    }

    pub fn seactl_ok(&self, args: &[&str]) -> Output {
        seactl_ok(&self.sock, args)
    }

    /// `seactl status --json` (`None` while it does not answer).
    pub fn status(&self) -> Option<Value> {
        status(&self.sock)
    }

    /// Polls the status until `done` holds and returns it; fails if sead exits first or within
    /// [`WAIT_BOUND`] it does not hold (`what` and the last status in the message).
    pub fn wait_for(&mut self, what: &str, done: impl Fn(&Value) -> bool) -> Value {
        let t = Instant::now();
        loop {
            if let Some(st) = self.child().try_wait().expect("wait") {
                panic!("sead exited ({st}) before {what}: {}", self.log_text());
            }
            let s = self.status();
            if let Some(s) = s.as_ref().filter(|s| done(s)) {
                return s.clone();
            }
            assert!(t.elapsed() < WAIT_BOUND, "{what}: {s:?}");
            std::thread::sleep(self.poll);
        }
    }

    /// Waits until it is enabled and past 1000 cycles; that status.
    pub fn wait_enabled(&mut self) -> Value {
        self.wait_for("enabled past 1000 cycles", |s| {
            s["state"] == "enabled" && s["cycles"].as_u64().is_some_and(|c| c > 1000)
        })
    }

    /// Waits (bounded) for it to exit by itself: its exit status and log.
    pub fn wait_exit(mut self) -> (ExitStatus, String) {
        let t = Instant::now();
        loop {
            if self.child().try_wait().expect("wait").is_some() {
                // Reaped already: `wait` hands back the status it kept.
                let st = self.process.take().wait().expect("exit status");
                return (st, self.log_text());
            }
            assert!(
                t.elapsed() < WAIT_BOUND,
                "sead did not exit: {}",
                self.log_text()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// SIGTERM, then (bounded) its exit status and log.
    pub fn stop(self) -> (ExitStatus, String) {
        self.signal(Signal::SIGTERM);
        self.wait_exit()
    }

    /// SIGKILL now (the process vanishes mid-run); its exit status.
    pub fn kill(mut self) -> ExitStatus {
        let mut c = self.process.take();
        c.kill().expect("SIGKILL");
        c.wait().expect("reaped")
    }
}

/// A copy of a binary that another user (uid 65534) can execute: the build's own may lie under a folder
/// only its owner may enter (a clone in root's home, in `mktemp -d`: mode 0700), where exec as another user
/// fails with EACCES. A fresh folder in /tmp, mode 0755, the binary 0755; both removed on drop.
pub struct ReachableCopy {
    dir: PathBuf,
    pub path: PathBuf,
}

impl ReachableCopy {
    pub fn of(binary: &Path) -> Self {
        let mut template = *b"/tmp/sead-bin-XXXXXX\0";
        // SAFETY: a writable NUL-terminated template, as mkdtemp(3) requires.
        let made = unsafe { libc::mkdtemp(template.as_mut_ptr().cast()) };
        assert!(
            !made.is_null(),
            "mkdtemp: {}",
            std::io::Error::last_os_error()
        );
        let dir =
            PathBuf::from(std::str::from_utf8(&template[..template.len() - 1]).expect("path"));
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).expect("chmod dir");
        let path = dir.join(binary.file_name().expect("a file"));
        std::fs::copy(binary, &path).expect("copy the binary");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).expect("chmod bin");
        Self { dir, path }
    }
}

impl Drop for ReachableCopy {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// `sead --check --config FILE` on `text` (written to a temp folder of its own, `name` in its name,
/// removed after): exit success, stdout, stderr.
pub fn sead_check(name: &str, text: &str) -> (bool, String, String) {
    let dir = temp_dir(&format!("check-{name}"));
    let path = dir.join("sead.toml");
    std::fs::write(&path, text).expect("write");
    let out = Command::new(bin("sead"))
        .args(["--check", "--config"])
        .arg(&path)
        .env_remove("RUST_BACKTRACE")
        .output()
        .expect("run sead");
    std::fs::remove_dir_all(&dir).expect("cleanup");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// `sea-sim ARGS...` run to its end: exit code (`None`: a signal) and stderr.
pub fn sea_sim(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(bin("sea-sim"))
        .args(args)
        .output()
        .expect("spawn sea-sim");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// `sea-sim replay ARGS...` run to its end: whether it succeeded, and its stdout then stderr.
pub fn sea_sim_replay<S: AsRef<std::ffi::OsStr>>(args: &[S]) -> (bool, String) {
    let out = Command::new(bin("sea-sim"))
        .arg("replay")
        .args(args)
        .output()
        .expect("sea-sim");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), text)
}
