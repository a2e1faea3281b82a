//! The README's two commands, `cargo run --release` (the bin: normal dependencies only) and
//! `cargo test --release --workspace` (every member, dev-dependencies too), must resolve every
//! crate they share to the same feature set, or the second one compiles burn's dependency tree
//! again (issue 11, item 8). Cargo.toml names the features the dev-dependencies would add; this
//! test fails when a new or updated dependency brings in another one, naming the crate.

use std::collections::BTreeMap;
use std::process::Command;

/// `package version` → its enabled features, as `cargo tree` resolves them for `args`.
fn features(args: &[&str]) -> BTreeMap<String, String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "tree",
            "--locked",
            "--offline",
            "--prefix",
            "none",
            "--format",
            "{p}|{f}",
        ])
        .args(args)
        .output()
        .expect("cargo runs");
    assert!(
        out.status.success(),
        "cargo tree {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut map = BTreeMap::new();
    for line in String::from_utf8(out.stdout).unwrap().lines() {
        let Some((pkg, feats)) = line.split_once('|') else {
            continue;
        };
        // "name vX.Y.Z (path)" or "name vX.Y.Z (*)": the name and version identify the crate.
        let key: Vec<&str> = pkg.split_whitespace().take(2).collect();
        let feats = feats.trim_end_matches(" (*)").to_string();
        let old = map.insert(key.join(" "), feats.clone());
        // A crate built both for the host (build scripts, proc macros) and the target may
        // differ between the two; keep the union so the comparison is symmetric.
        if let Some(old) = old
            && old != feats
        {
            let mut all: Vec<&str> = old
                .split(',')
                .chain(feats.split(','))
                .filter(|f| !f.is_empty())
                .collect();
            all.sort_unstable();
            all.dedup();
            map.insert(key.join(" "), all.join(","));
        }
    }
    map
}

#[test]
fn run_and_workspace_tests_resolve_the_same_features() {
    let bin = features(&["-p", "mpsim", "-e", "normal,build"]);
    let tests = features(&["--workspace", "-e", "normal,build,dev"]);
    assert!(bin.keys().any(|k| k.starts_with("burn-core ")), "{bin:?}");
    let differ: Vec<String> = bin
        .iter()
        .filter_map(|(pkg, f)| {
            let t = tests.get(pkg)?;
            (t != f).then(|| format!("{pkg}: run [{f}] vs test [{t}]"))
        })
        .collect();
    assert!(
        differ.is_empty(),
        "`cargo run --release` and `cargo test --release --workspace` resolve different features, \
         so the second rebuilds every crate above these; add the test side's features to the \
         normal dependencies in Cargo.toml:\n{}",
        differ.join("\n")
    );
}
