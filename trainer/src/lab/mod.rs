//! The results lab: grids of training runs ([`experiment`]), their results page and the
//! `perch plot` figures ([`report`]), the drawing both use ([`plot`]), and the paper they
//! reproduce as data ([`paper`]: its grid, figures and reported numbers), PER's parts one
//! at a time as data ([`ablations`]), and the task grid beyond the paper's pendulum as
//! data ([`tasks`]).
//!
//! Contract: the lab works on run folders, through the learner's own types for them
//! ([`crate::runlog`], [`crate::config`], the file names of [`crate::train`]), and may
//! call the learner; nothing in the learner refers to the lab. The direction is checked
//! by a test here that reads every source file outside `lab/` (and the command line,
//! which is the one place allowed to name both), so a learner module that imports the
//! lab fails the suite rather than a review.

pub mod ablations;
pub mod experiment;
pub mod paper;
pub mod plot;
pub mod report;
pub mod tasks;

#[cfg(test)]
mod tests {
    use std::path::{Path, PathBuf};

    /// Every `.rs` file under `dir`, recursively.
    fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                sources(&path, out);
            } else if path.extension().is_some_and(|e| e == "rs") {
                out.push(path);
            }
        }
    }

    #[test]
    fn no_learner_module_refers_to_the_lab() {
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
        let mut files = Vec::new();
        sources(&src, &mut files);
        let lab = src.join("lab");
        // The binary's command line (main.rs, cli.rs) dispatches to both halves.
        let cli = [src.join("main.rs"), src.join("cli.rs")];
        let learner: Vec<&PathBuf> = files
            .iter()
            .filter(|f| !f.starts_with(&lab) && !cli.contains(f))
            .collect();
        assert!(learner.len() > 10, "{learner:?}");
        for file in learner {
            let text = std::fs::read_to_string(file).unwrap();
            for needle in ["crate::lab", "lab::", "mod lab"] {
                let hit = text.lines().find(|l| l.contains(needle));
                let allowed = file.ends_with("lib.rs") && needle == "mod lab";
                assert!(
                    allowed || hit.is_none(),
                    "{} refers to the lab: {hit:?}",
                    file.display()
                );
            }
        }
    }
}
