//! The `sead-bridge` binary's refusals: a bad configuration or a taken address ends it with exit 1 and a
//! message naming the key, before it serves anything.

use std::io::Write;
use std::process::Command;

/// Run the bridge on `config` (written to a file named `name`); its exit code and stderr.
fn bridge(name: &str, config: &str) -> (i32, String) {
    let dir = std::env::temp_dir().join(format!("sead-bridge-cli-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{name}.toml"));
    std::fs::File::create(&path)
        .unwrap()
        .write_all(config.as_bytes())
        .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_sead-bridge"))
        .arg("--config")
        .arg(&path)
        .output()
        .unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_bad_key_is_named_and_nothing_starts() {
    let (code, err) = bridge(
        "decimation",
        "[socket]\npath = \"/tmp/x.sock\"\n[foxglove]\ndecimation = 0\n",
    );
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("foxglove.decimation = 0"), "{err}");
    let (code, err) = bridge(
        "unknown-key",
        "[socket]\npath = \"/tmp/x.sock\"\n[foxglove]\nlisten = \"127.0.0.1:8765\"\nallow_sets = true\n",
    );
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("allow_sets"), "{err}");
}

#[test]
fn a_taken_address_is_refused_naming_foxglove_listen() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    let (code, err) = bridge(
        "taken",
        &format!(
            "[socket]\npath = \"/tmp/no-sead-here.sock\"\n[foxglove]\nlisten = \"127.0.0.1:{port}\"\n"
        ),
    );
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains(&format!("foxglove.listen = 127.0.0.1:{port}")),
        "{err}"
    );
}
