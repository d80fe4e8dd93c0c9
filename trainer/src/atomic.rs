//! Crash-safe file writes: write a temporary file beside the target, `fsync` it, rename
//! it over the target, then `fsync` the folder. A reader sees either the old complete
//! file or the new complete file, never a torn one, whatever moment the process dies.
//! A process that dies mid-write may leave its temporary, `.{name}.tmp{pid}`, behind
//! ([`is_temporary`] recognises one); it never replaces anything.

use std::fs::{self, File};
use std::io::{self, Write};
use std::path::Path;

/// Replaces `path` with `bytes` atomically.
pub fn write(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, "path has no file name"))?;
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(".tmp{}", std::process::id()));
    let tmp = dir.join(tmp_name);
    let result = (|| {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        fs::rename(&tmp, path)?;
        File::open(dir)?.sync_all()
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// Whether `name` is a temporary [`write`] makes for target `target`:
/// `.{target}.tmp{pid}`.
pub fn is_temporary(name: &std::ffi::OsStr, target: &str) -> bool {
    name.to_str()
        .and_then(|n| n.strip_prefix('.'))
        .and_then(|n| n.strip_prefix(target))
        .and_then(|n| n.strip_prefix(".tmp"))
        .is_some_and(|pid| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temporaries_are_recognised_by_their_whole_name() {
        let t = |n: &str| is_temporary(std::ffi::OsStr::new(n), "episodes.csv");
        assert!(t(".episodes.csv.tmp4021"));
        for other in [
            "episodes.csv",
            ".episodes.csv.tmp",
            ".episodes.csv.tmp12x",
            "episodes.csv.tmp12",
            ".evals.csv.tmp12",
            ".episodes.csv.tmp12.bak",
        ] {
            assert!(!t(other), "{other}");
        }
    }

    #[test]
    fn replaces_the_file_and_leaves_no_temporary_behind() {
        let dir = std::env::temp_dir().join(format!("perch-atomic-{}", std::process::id()));
        fs::create_dir_all(&dir).unwrap();
        let target = dir.join("blob.perch");
        write(&target, b"first").unwrap();
        write(&target, b"second, longer").unwrap();
        assert_eq!(fs::read(&target).unwrap(), b"second, longer");
        let names: Vec<_> = fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("blob.perch")]);
        fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_missing_folder_is_an_error_not_a_partial_file() {
        let target = std::env::temp_dir().join("perch-no-such-dir-xyz").join("f");
        assert!(write(&target, b"x").is_err());
        assert!(!target.exists());
    }
}
