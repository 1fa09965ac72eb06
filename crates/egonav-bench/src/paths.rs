//! Where a scenario or suite file may point: every path inside one (`scene`, `latency.file`,
//! `stack.model`, a suite's `episodes[i].scenario`) resolves against the file that names it and
//! must stay inside the allowed folders, so that a scenario from elsewhere cannot make the bench
//! read files outside them (`/etc/…`, `~/.ssh/…`, `../../..`), by an absolute path, by `..` or
//! through a symbolic link.
//!
//! The allowed folders are the *bench folder* of the file the user named, the nearest folder at
//! or above it that holds a `scenes/` folder (this repository's root for `scenarios/*.toml`), or
//! that file's own folder when none does, plus any the user adds (`--allow-dir` on the CLI).

use std::path::{Path, PathBuf};

use crate::{BenchError, Result};

/// The folders paths inside scenario and suite files may reach (canonical paths).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AllowedRoots {
    roots: Vec<PathBuf>,
}

impl AllowedRoots {
    /// The bench folder of `file` (see the module docs).
    pub fn for_file(file: &Path) -> Self {
        let dir = file.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        let dir = dir.canonicalize().unwrap_or_else(|_| dir.to_path_buf());
        let root = dir.ancestors().find(|a| a.join("scenes").is_dir()).unwrap_or(&dir).to_path_buf();
        Self { roots: vec![root] }
    }

    /// Adds a folder (canonicalised; an error names it when it does not exist).
    pub fn allow(mut self, dir: &Path) -> Result<Self> {
        let canonical =
            dir.canonicalize().map_err(|e| BenchError::Io { file: dir.to_path_buf(), source: e })?;
        if !canonical.is_dir() {
            return Err(BenchError::invalid(
                Path::new("--allow-dir"),
                "dir",
                dir.display().to_string(),
                "an existing folder",
            ));
        }
        if !self.roots.contains(&canonical) {
            self.roots.push(canonical);
        }
        Ok(self)
    }

    /// The folders, canonical.
    pub fn roots(&self) -> &[PathBuf] {
        &self.roots
    }

    /// Resolves `value` (key `key` of `file`) against `file`'s folder and checks that it exists
    /// and lies inside an allowed folder. Returns the joined path as written (reports and
    /// identities do not depend on where the checkout lives); the check is on its canonical form.
    pub fn resolve(&self, file: &Path, key: &str, value: &Path) -> Result<PathBuf> {
        let dir = file.parent().unwrap_or(Path::new("."));
        let joined = dir.join(value);
        let shown = value.display().to_string();
        let canonical = joined
            .canonicalize()
            .map_err(|e| BenchError::invalid(file, key, shown.clone(), &format!("an existing path ({e})")))?;
        if self.roots.iter().any(|r| canonical.starts_with(r)) {
            Ok(joined)
        } else {
            let roots: Vec<String> = self.roots.iter().map(|r| r.display().to_string()).collect();
            Err(BenchError::invalid(
                file,
                key,
                shown,
                &format!(
                    "a path inside {} (it resolves to {}; scenario paths are confined, `--allow-dir DIR` adds a folder)",
                    roots.join(", "),
                    canonical.display()
                ),
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[allow(clippy::unwrap_used)]
    fn tree() -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let bench = dir.path().join("bench");
        std::fs::create_dir_all(bench.join("scenes")).unwrap();
        std::fs::create_dir_all(bench.join("scenarios")).unwrap();
        std::fs::write(bench.join("scenes/a.toml"), "").unwrap();
        std::fs::write(dir.path().join("secret.txt"), "").unwrap();
        (dir, bench)
    }

    #[test]
    #[allow(clippy::unwrap_used)]
    fn the_bench_folder_is_the_nearest_with_scenes() {
        let (_d, bench) = tree();
        let file = bench.join("scenarios/s.toml");
        let roots = AllowedRoots::for_file(&file);
        assert_eq!(roots.roots(), &[bench.canonicalize().unwrap()]);
        let p = roots.resolve(&file, "scene", Path::new("../scenes/a.toml")).unwrap();
        assert_eq!(p, bench.join("scenarios/../scenes/a.toml"));
        // Without a scenes/ folder above, the file's own folder.
        let lone = AllowedRoots::for_file(&bench.join("scenes/x.toml"));
        assert_eq!(lone.roots(), &[bench.canonicalize().unwrap()]);
    }

    #[test]
    #[allow(clippy::unwrap_used)]
    fn escapes_are_refused_with_the_file_key_and_value() {
        let (d, bench) = tree();
        let file = bench.join("scenarios/s.toml");
        let roots = AllowedRoots::for_file(&file);
        let secret = d.path().join("secret.txt");
        for value in [PathBuf::from("../../secret.txt"), secret.clone()] {
            let err = roots.resolve(&file, "latency.file", &value).unwrap_err().to_string();
            assert!(err.contains("s.toml") && err.contains("latency.file"), "{err}");
            assert!(err.contains(&value.display().to_string()) && err.contains("confined"), "{err}");
        }
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(&secret, bench.join("scenes/link.toml")).unwrap();
            let err = roots.resolve(&file, "scene", Path::new("../scenes/link.toml")).unwrap_err();
            assert!(err.to_string().contains("confined"), "{err}");
        }
        let err = roots.resolve(&file, "scene", Path::new("../scenes/missing.toml")).unwrap_err();
        assert!(err.to_string().contains("an existing path"), "{err}");
        // An added folder lets it through.
        let wider = roots.allow(d.path()).unwrap();
        assert!(wider.resolve(&file, "latency.file", &secret).is_ok());
    }
}
