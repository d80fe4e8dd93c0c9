//! Running a blob on a task, on a host: bounded reads of blob (and other input) files,
//! the task a blob runs on, and the check that its actor fits that task.
//!
//! Contracts: no read goes more than one byte past its bound, whatever the source (a
//! device, a pipe, a growing file); a blob runs only on the task it names (or on a task
//! given explicitly when it names none), and only if its actor's shape is that task's.

use std::io::Read;
use std::path::Path;

use perch_core::blob::{self, Header};
use perch_core::shipped::shipped_shapes;

use crate::{Error, Task};

/// The shipped shapes of `task`'s actors (its observation and action sizes fixed).
fn task_shapes(task: Task) -> &'static [perch_core::mlp::Shape] {
    crate::with_task_dims!(task, |OBS, ACT| shipped_shapes::<OBS, ACT>())
}

/// The largest blob any shipped shape of any task encodes to: the bound on a blob file's
/// size. Derived from perch-core's shipped shapes and its blob layout (for the pendulum,
/// the 4-400-300-1 actor with normalisation and the longest header).
pub fn max_blob_len() -> u64 {
    Task::ALL
        .iter()
        .flat_map(|t| task_shapes(*t))
        .map(|s| u64::try_from(blob::max_encoded_len(*s)).unwrap_or(u64::MAX))
        .max()
        .unwrap_or(0)
}

/// How [`read_input`] names standard input.
pub const STDIN_NAME: &str = "stdin";

/// Reads all of `path` (`-` is standard input), at most `limit` bytes.
///
/// Reads at most `limit + 1` bytes whatever the source (a device such as `/dev/zero`, a
/// pipe, a growing file), so it never reads without bound.
///
/// # Errors
/// [`Error::Io`] naming the file (or `stdin`): a folder, an unreadable file, or more than
/// `limit` bytes (the message names the bound and `what` the file should be).
pub fn read_input(path: &Path, limit: u64, what: &str) -> Result<Vec<u8>, Error> {
    if path.as_os_str() == "-" {
        return read_limited(io_stdin(), Path::new(STDIN_NAME), limit, what);
    }
    if path.is_dir() {
        return Err(Error::Io {
            path: path.to_path_buf(),
            message: format!("is a folder, not a {what}"),
        });
    }
    let file = std::fs::File::open(path).map_err(Error::io(path))?;
    read_limited(file, path, limit, what)
}

fn io_stdin() -> std::io::StdinLock<'static> {
    std::io::stdin().lock()
}

fn read_limited(source: impl Read, name: &Path, limit: u64, what: &str) -> Result<Vec<u8>, Error> {
    let mut bytes = Vec::new();
    source
        .take(limit.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(Error::io(name))?;
    if bytes.len() as u64 > limit {
        return Err(Error::Io {
            path: name.to_path_buf(),
            message: format!("larger than {limit} bytes, the most a {what} can be"),
        });
    }
    Ok(bytes)
}

/// Reads a blob file, bounded by [`max_blob_len`].
///
/// # Errors
/// As [`read_input`].
pub fn read_blob(path: &Path) -> Result<Vec<u8>, Error> {
    read_input(path, max_blob_len(), "perch blob of a shipped shape")
}

/// The task to run a blob on: the blob's own (`header.meta.task`), or `requested` if given.
///
/// # Errors
/// [`Error::UnknownTask`] if the task (`requested`, else the blob's) is not one this
/// build knows; [`Error::BlobTask`] if `requested` differs from the blob's task (naming
/// both), or if neither names a task.
pub fn blob_task(header: &Header, requested: Option<&str>) -> Result<Task, Error> {
    let own = header.meta.task.as_str();
    match requested {
        Some(name) => {
            // A name this build does not know is that, whatever the blob says.
            let task = Task::from_name(name)?;
            if !own.is_empty() && own != name {
                return Err(Error::BlobTask {
                    why: format!(
                        "the blob was trained on `{own}`, not `{name}`; leave --task out to \
                         use the blob's task"
                    ),
                });
            }
            Ok(task)
        }
        None if own.is_empty() => Err(Error::BlobTask {
            why: "the blob names no task; give one with --task".to_owned(),
        }),
        None => Task::from_name(own),
    }
}

/// Refuses a blob whose actor does not take `task`'s observations or give its actions,
/// naming the blob's shape and the task's sizes.
pub fn check_shape(header: &Header, task: Task) -> Result<(), Error> {
    let spec = task.spec();
    if header.shape.obs == spec.obs_dim && header.shape.act == spec.action_dim {
        return Ok(());
    }
    Err(Error::BlobTask {
        why: format!(
            "the blob's actor is {}, but task {} has {} observations and {} actions",
            header.shape, spec.name, spec.obs_dim, spec.action_dim
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use perch_core::blob::{Meta, encode_actor, max_encoded_len};
    use perch_core::mlp::{Actor, Shape};

    fn header(task: &str) -> Header {
        type A = Actor<4, 16, 16, 1>;
        let meta = Meta::new(task, 0, 0).unwrap();
        let mut buf = vec![0u8; max_encoded_len(A::SHAPE)];
        let n = encode_actor(&A::zeroed(), &meta, &mut buf).unwrap();
        blob::decode_header(&buf[..n]).unwrap()
    }

    /// A pendulum-shaped blob that names the double pendulum is refused with both
    /// shapes named, before anything runs.
    #[test]
    fn a_blob_of_another_shape_than_its_task_is_refused_naming_both() {
        let wrong = header("inverted-double-pendulum");
        let task = Task::from_name("inverted-double-pendulum").unwrap();
        let err = check_shape(&wrong, task).unwrap_err().to_string();
        assert!(
            err.contains("4-16-16-1")
                && err.contains("inverted-double-pendulum has 9 observations"),
            "{err}"
        );
        assert!(check_shape(&header("inverted-pendulum"), Task::InvertedPendulum).is_ok());
    }

    #[test]
    fn the_blob_bound_is_the_largest_shipped_blob() {
        let largest = Task::ALL
            .iter()
            .map(|t| {
                let spec = t.spec();
                max_encoded_len(Shape::new(spec.obs_dim, 400, 300, spec.action_dim)) as u64
            })
            .max();
        assert_eq!(Some(max_blob_len()), largest);
    }

    #[test]
    fn the_task_is_the_blobs_unless_a_matching_one_is_given() {
        let own = header("inverted-pendulum");
        assert_eq!(blob_task(&own, None), Ok(Task::InvertedPendulum));
        assert_eq!(
            blob_task(&own, Some("inverted-pendulum")),
            Ok(Task::InvertedPendulum)
        );
        let other = header("walker2d");
        let e = blob_task(&other, Some("inverted-pendulum")).unwrap_err();
        assert!(matches!(e, Error::BlobTask { .. }), "{e:?}");
        assert!(
            e.to_string()
                .contains("`walker2d`, not `inverted-pendulum`"),
            "{e}"
        );
        assert!(matches!(
            blob_task(&other, None),
            Err(Error::UnknownTask { .. })
        ));
        // An unknown --task is named as unknown, not as another task than the blob's.
        for blob in [&own, &other] {
            let e = blob_task(blob, Some("bogus")).unwrap_err();
            assert!(matches!(e, Error::UnknownTask { .. }), "{e:?}");
        }
        let nameless = header("");
        assert!(blob_task(&nameless, None).is_err());
        assert_eq!(
            blob_task(&nameless, Some("inverted-pendulum")),
            Ok(Task::InvertedPendulum)
        );
    }

    #[test]
    fn reads_stop_one_byte_past_the_limit() {
        let e = read_limited(std::io::repeat(0), Path::new("zeros"), 10, "thing").unwrap_err();
        assert_eq!(
            e.to_string(),
            "zeros: larger than 10 bytes, the most a thing can be"
        );
        let ok = read_limited(&[1u8; 10][..], Path::new("ten"), 10, "thing").unwrap();
        assert_eq!(ok.len(), 10);
    }
}
