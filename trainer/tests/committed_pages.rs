//! The committed results pages are what `perch report` makes of the committed records,
//! byte for byte: `docs/results.md` of `docs/runs/paper` and `docs/results-tasks.md` of
//! `docs/runs/tasks`, and every figure they link in `docs/figures` (which holds no other).
//!
//! Contract checked: a page, a figure or a record changed without the others fails here,
//! so no committed number or figure lacks the records that make it. The report runs
//! with the font that drew the committed figures (`PERCH_FONT` set to DejaVu Sans,
//! which `scripts/setup.sh` installs), and figure bytes are compared only where that
//! font is there; without it the report runs with no font, whose one line of note is
//! the page's only difference. Every figure a page makes must be committed either way.

use std::path::{Path, PathBuf};
use std::process::Command;

const EXE: &str = env!("CARGO_BIN_EXE_perch");
const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
/// The first font `perch report` looks for, which drew the committed figures.
const FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// `perch report records --out dir/page` from the repository's root (the page names
/// the folder as given), returning the page written.
fn report(records: &str, dir: &Path, page: &str, font: &str) -> PathBuf {
    let out = dir.join(page);
    let done = Command::new(EXE)
        .current_dir(ROOT)
        .env("PERCH_FONT", font)
        .arg("report")
        .arg(records)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        done.status.success(),
        "perch report {records}: {}",
        String::from_utf8_lossy(&done.stderr)
    );
    out
}

#[test]
fn the_committed_pages_and_figures_are_the_reports_of_the_committed_records() {
    let docs = Path::new(ROOT).join("docs");
    let tmp = std::env::temp_dir().join(format!("perch-committed-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let same_font = Path::new(FONT).is_file();
    let font = if same_font { FONT } else { "none" };
    let mut made_names = Vec::new();
    for (records, page) in [
        ("runs/paper", "results.md"),
        ("runs/tasks", "results-tasks.md"),
    ] {
        let dir = tmp.join(page.trim_end_matches(".md"));
        let made = report(&format!("docs/{records}"), &dir, page, font);
        let committed = std::fs::read_to_string(docs.join(page)).unwrap();
        let mut fresh = std::fs::read_to_string(&made).unwrap();
        if !same_font {
            // The no-font note (a line and the blank line after it) is not on the page.
            let note = fresh
                .lines()
                .find(|l| l.starts_with("**Note:** no TrueType font"))
                .map(|l| format!("{l}\n\n"));
            if let Some(note) = note {
                fresh = fresh.replacen(&note, "", 1);
            }
        }
        assert!(
            fresh == committed,
            "docs/{page} is not what `perch report docs/{records} --out docs/{page}` makes"
        );
        let figures: Vec<PathBuf> = std::fs::read_dir(dir.join("figures"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        assert!(!figures.is_empty(), "{page}: no figures");
        for figure in figures {
            let name = figure.file_name().unwrap().to_string_lossy().into_owned();
            made_names.push(name.clone());
            if name.ends_with(".svg") {
                assert!(
                    committed.contains(&format!("(figures/{name})")),
                    "{page} does not link {name}"
                );
            }
            let kept = std::fs::read(docs.join("figures").join(&name))
                .unwrap_or_else(|_| panic!("docs/figures/{name} is not committed"));
            if same_font {
                assert!(
                    std::fs::read(&figure).unwrap() == kept,
                    "docs/figures/{name} is not what `perch report docs/{records}` draws"
                );
            }
        }
    }
    // And no committed figure is one that no page makes any more.
    for entry in std::fs::read_dir(docs.join("figures")).unwrap() {
        let name = entry.unwrap().file_name().to_string_lossy().into_owned();
        if name.starts_with('.') {
            continue; // a file manager's or an editor's, not a figure
        }
        assert!(
            made_names.contains(&name),
            "docs/figures/{name}: no page makes it"
        );
    }
    let _ = std::fs::remove_dir_all(tmp);
}
