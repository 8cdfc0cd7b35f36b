//! The protocol's report committed in `results/protocol/` is what `crane-rl protocol --report`
//! makes of the committed data: every table, CSV and the index page, byte for byte (the
//! figures and GIFs aside). Before the first retrain is done there is no report to check, and
//! the test says so.

mod common;
use common::{bin, files_under, text, tmp};

use std::path::{Path, PathBuf};

/// The files under `dir`, relative to it.
fn files(dir: &Path) -> Vec<PathBuf> {
    files_under(dir)
        .into_iter()
        .map(|p| p.strip_prefix(dir).unwrap().to_path_buf())
        .collect()
}

#[test]
fn the_committed_report_is_what_the_committed_data_gives() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let committed = root.join("results/protocol");
    if !committed.join("report/index.md").exists() {
        eprintln!("skipped: results/protocol holds no report yet (no retrain is done)");
        return;
    }
    // The committed folder alone, at the same relative path, so the index names the same
    // folders; the trial folders are not part of it.
    let dir = tmp("results-protocol");
    let copy = dir.join("results/protocol");
    std::fs::create_dir_all(copy.parent().unwrap()).unwrap();
    let ok = std::process::Command::new("cp")
        .arg("-r")
        .arg(&committed)
        .arg(&copy)
        .status()
        .unwrap()
        .success();
    assert!(ok);
    for t in std::fs::read_dir(copy.join("tune")).unwrap() {
        let _ = std::fs::remove_dir_all(t.unwrap().path().join("trials"));
    }
    std::fs::remove_dir_all(copy.join("report")).unwrap();
    let o = bin()
        .current_dir(&*dir)
        .args(["protocol", "--report", "--config"])
        .arg(root.join("configs/protocol.toml"))
        .args(["--out", "results/protocol"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let (want, got) = (committed.join("report"), copy.join("report"));
    let checked: Vec<PathBuf> = files(&want)
        .into_iter()
        .filter(|f| f.extension().is_some_and(|e| e == "md" || e == "csv"))
        .collect();
    assert!(checked.iter().any(|f| f == Path::new("index.md")));
    for f in &checked {
        let a = std::fs::read_to_string(want.join(f)).unwrap();
        let b = std::fs::read_to_string(got.join(f)).unwrap_or_default();
        if a != b {
            let line = a.lines().zip(b.lines()).position(|(x, y)| x != y);
            let at = line.unwrap_or(a.lines().count().min(b.lines().count()));
            panic!(
                "{} differs from a fresh report at line {}:\ncommitted: {:?}\nfresh:     {:?}",
                f.display(),
                at + 1,
                a.lines().nth(at),
                b.lines().nth(at)
            );
        }
    }
}
