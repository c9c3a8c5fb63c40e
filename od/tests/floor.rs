//! The crate's floor, held by a test: sead-od depends on no part of sead (io, sim, rt, service) and
//! stays small, so every side can read devices the same way.

#[test]
fn sead_od_depends_on_nothing_of_sead() {
    let dir = env!("CARGO_MANIFEST_DIR");
    let manifest = std::fs::read_to_string(format!("{dir}/Cargo.toml")).unwrap_or_default();
    let deps: Vec<&str> = manifest
        .split("[dependencies]")
        .nth(1)
        .and_then(|s| s.split("\n[").next())
        .unwrap_or("")
        .lines()
        .filter(|l| !l.trim_start().starts_with('#') && l.contains('='))
        .filter_map(|l| l.split('=').next().map(str::trim))
        .collect();
    assert_eq!(
        deps,
        ["roxmltree", "thiserror"],
        "new dependencies cost every build: weigh them"
    );
    let mut stack = vec![std::path::PathBuf::from(format!("{dir}/src"))];
    let mut files = 0;
    while let Some(p) = stack.pop() {
        for e in std::fs::read_dir(&p).into_iter().flatten().flatten() {
            let path = e.path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|x| x == "rs") {
                files += 1;
                let text = std::fs::read_to_string(&path).unwrap_or_default();
                for bad in [
                    "sead::",
                    "crate::io",
                    "crate::sim",
                    "crate::rt",
                    "crate::service",
                ] {
                    assert!(!text.contains(bad), "{} names {bad}", path.display());
                }
            }
        }
    }
    assert!(files > 5, "the source tree was found");
}
