//! The threads of one run (`perch train --threads N`): a rayon pool that the calling
//! thread joins as its thread 0, so that each update's large products (split by their
//! output columns, `nn::matmul`) and Adam passes (split by parameter ranges, `nn::adam`)
//! run on all of them, while everything else (environment steps, replay, logs) stays on
//! the calling thread in its order.
//!
//! Contract: the thread count changes speed only. No result depends on it: a product's
//! element is one FMA chain over `k` whichever thread computes it, and an element-wise
//! pass computes each scalar alone. The pool's threads flush subnormals like the
//! training thread (`fpu`), so a split pass computes what the training thread would.
//!
//! Invariants: [`check`] refuses 0 and more than [`max_threads`] before any work; a
//! thread that has joined a pool stays in it for the life of the process (rayon's
//! `use_current_thread` leaks the registry), and a later [`Threads::start`] of the same
//! size on that thread reuses it.

use crate::error::Error;

/// The largest `--threads`: four per core.
pub fn max_threads() -> usize {
    std::thread::available_parallelism().map_or(1, std::num::NonZero::get) * 4
}

/// Whether `threads` is a thread count a run may use (1 ..= [`max_threads`]).
pub fn check(threads: usize) -> Result<(), Error> {
    let max = max_threads();
    if threads == 0 || threads > max {
        return Err(Error::InvalidConfig {
            flag: "--threads",
            why: format!("must be 1 to {max} (four per core on this machine), got {threads}"),
        });
    }
    Ok(())
}

/// The threads a pass started on the calling thread may be split across: the pool's
/// size when the thread is in one, else 1.
pub(crate) fn parts() -> usize {
    if rayon::current_thread_index().is_some() {
        rayon::current_num_threads()
    } else {
        1
    }
}

/// The calling thread's share in a pool of `n` threads, for as long as it is held.
#[derive(Debug)]
pub struct Threads {
    _pool: Option<rayon::ThreadPool>,
    n: usize,
}

impl Threads {
    /// Makes the calling thread thread 0 of a pool of `threads` (none for 1).
    pub fn start(threads: usize) -> Result<Threads, Error> {
        check(threads)?;
        if threads == 1 {
            return Ok(Threads { _pool: None, n: 1 });
        }
        if rayon::current_thread_index().is_some() {
            let have = rayon::current_num_threads();
            if have == threads {
                return Ok(Threads {
                    _pool: None,
                    n: threads,
                });
            }
            return Err(Error::InvalidConfig {
                flag: "--threads",
                why: format!("this thread already runs with {have} threads, not {threads}"),
            });
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .use_current_thread()
            .thread_name(|i| format!("perch-{i}"))
            .start_handler(|_| crate::fpu::flush_subnormals())
            .build()
            .map_err(|e| Error::InvalidConfig {
                flag: "--threads",
                why: format!("cannot start {threads} threads: {e}"),
            })?;
        Ok(Threads {
            _pool: Some(pool),
            n: threads,
        })
    }

    /// The number of threads.
    pub fn count(&self) -> usize {
        self.n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_and_too_many_threads_are_refused() {
        assert!(check(1).is_ok());
        assert!(check(max_threads()).is_ok());
        for bad in [0, max_threads() + 1] {
            let e = check(bad).unwrap_err().to_string();
            assert!(e.starts_with("--threads: must be 1 to "), "{e}");
        }
    }
}
