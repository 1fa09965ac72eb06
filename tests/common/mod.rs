//! Helpers the whole-command tests share: running the binary, and comparing folders byte for byte.

#![allow(dead_code, reason = "each test file uses its own subset")]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs `egonav args`.
pub fn egonav(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_egonav")).args(args).output().expect("egonav runs")
}

/// Runs `egonav args`, which must succeed; its stdout.
pub fn ok(args: &[&str]) -> String {
    let out = egonav(args);
    assert!(out.status.success(), "egonav {args:?} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

/// Runs `egonav args`, which must fail; its stderr.
pub fn fails(args: &[&str]) -> String {
    let out = egonav(args);
    assert!(!out.status.success(), "egonav {args:?} should fail");
    String::from_utf8(out.stderr).unwrap()
}

/// Every file under `dir` with its bytes, by relative path (empty when `dir` does not exist).
pub fn files(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.insert(p.strip_prefix(root).unwrap().to_owned(), std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    if dir.exists() {
        walk(dir, dir, &mut out);
    }
    out
}

/// The two folders hold the same files with the same bytes.
pub fn assert_same_tree(a: &Path, b: &Path) {
    let (fa, fb) = (files(a), files(b));
    assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>(), "same files");
    for (k, v) in &fa {
        assert!(v == &fb[k], "{} differs", k.display());
    }
}
