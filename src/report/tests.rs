use std::path::{Path, PathBuf};

use super::fixture::{write_sweep, Spec};
use super::*;
use crate::eval::stats;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("crane-rl-report-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn lunar(dir: &Path) {
    lunar_drawn(dir, 11);
}

/// A LunarLander sweep (Gaussian base, Kumaraswamy swap, seeds 0–2) with the fixture's scores
/// drawn from `seed`.
fn lunar_drawn(dir: &Path, seed: u64) {
    write_sweep(
        dir,
        &Spec {
            env: "lunar",
            base: "gaussian",
            swap: Some("kumaraswamy"),
            seeds: &[0, 1, 2],
            episodes: 4,
            seed,
        },
    )
    .unwrap();
}

fn crane(dir: &Path) {
    write_sweep(
        dir,
        &Spec {
            env: "crane",
            base: "kumaraswamy",
            swap: Some("gaussian"),
            seeds: &[3, 5],
            episodes: 5,
            seed: 12,
        },
    )
    .unwrap();
}

/// Reads a CSV into (header, rows).
fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let head = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    (head, rows)
}

fn field(head: &[String], row: &[String], name: &str) -> f64 {
    let i = head
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("{name}"));
    if row[i].is_empty() {
        f64::NAN
    } else {
        row[i].parse().unwrap()
    }
}

fn same(a: f64, b: f64) -> bool {
    (a.is_nan() && b.is_nan()) || a == b
}

#[test]
fn report_writes_every_table_and_figure_and_they_parse() {
    let root = tmp("all");
    let (a, b, c) = (
        root.join("lunar-a"),
        root.join("lunar-b"),
        root.join("crane-a"),
    );
    lunar(&a);
    write_sweep(
        &b,
        &Spec {
            env: "lunar",
            base: "beta",
            swap: None,
            seeds: &[0, 1],
            episodes: 3,
            seed: 13,
        },
    )
    .unwrap();
    crane(&c);
    let out = root.join("out");
    let written = write_report(&[a, b, c], &out, &Options::default()).unwrap();
    let mut expected: Vec<String> = vec!["index.md".into()];
    for env in ["lunar", "crane"] {
        for t in [".md", ".csv", "-diagnostics.csv"] {
            expected.push(format!("tables/{env}{t}"));
        }
        for f in [
            "learning-curves",
            "kl-grad-var",
            "episode-length",
            "iqm-improvement",
            "action-histograms",
        ] {
            expected.push(format!("figures/{env}-{f}.png"));
            expected.push(format!("figures/{env}-{f}.svg"));
        }
    }
    expected.push("figures/action-densities.png".into());
    expected.push("figures/action-densities.svg".into());
    for e in &expected {
        assert!(written.contains(&out.join(e)), "{e} not written");
    }
    assert_eq!(written.len(), expected.len());
    for p in &written {
        let bytes = std::fs::read(p).unwrap();
        match p.extension().and_then(|e| e.to_str()) {
            Some("png") => {
                let dec = png::Decoder::new(std::io::Cursor::new(bytes));
                let mut reader = dec.read_info().unwrap();
                let mut buf = vec![0; reader.output_buffer_size()];
                let info = reader.next_frame(&mut buf).unwrap();
                assert!(info.width >= 800 && info.height >= 280, "{p:?}");
                // Not a blank page: a good share of pixels are not white.
                let ink = buf
                    .chunks(3)
                    .filter(|px| px.iter().any(|c| *c < 200))
                    .count();
                assert!(ink > 2000, "{p:?} nearly blank ({ink} dark pixels)");
            }
            Some("svg") => {
                let text = String::from_utf8(bytes).unwrap();
                let doc = roxmltree::Document::parse(&text).unwrap();
                let texts = doc.descendants().filter(|n| n.has_tag_name("text")).count();
                assert!(texts >= 8, "{p:?} has {texts} <text> elements");
            }
            _ => {}
        }
    }
    let index = std::fs::read_to_string(out.join("index.md")).unwrap();
    for e in expected.iter().filter(|e| e.ends_with(".png")) {
        assert!(index.contains(e.as_str()), "index.md does not show {e}");
    }
    assert!(index.contains("Table 5") && index.contains("Table 6"));
    assert!(index.contains("Gaussian 244.9 ± 10.9") && index.contains("0.93–0.99 (Gaussian)"));
    assert!(index.contains("agree with it") && !index.contains("differ from summary.csv"));
    assert!(index.contains("Per-action histograms"));
    let _ = std::fs::remove_dir_all(&root);
}

/// A pooled test-action histogram is every seed's counts of that bin over the pooled total,
/// read straight from the runs' test_actions.csv files.
#[test]
fn action_histograms_pool_the_seeds_counts() {
    let root = tmp("histograms");
    let c = root.join("crane-a");
    crane(&c);
    let sweeps = read_sweeps(std::slice::from_ref(&c)).unwrap();
    let envs = by_env(&sweeps);
    let g = &envs[0].groups[0];
    let cond = data::Cond {
        model: "final".into(),
        mode: "stochastic".into(),
    };
    let dim = 2;
    let mut counts = vec![0.0; 40];
    for seed in g.seeds() {
        let path = c
            .join(&g.variant)
            .join(format!("seed{seed}/test_actions.csv"));
        let (h, rows) = read_csv(&path);
        for r in &rows {
            if r[0] == "final" && r[1] == "stochastic" && field(&h, r, "dim") == dim as f64 {
                counts[field(&h, r, "bin") as usize] += field(&h, r, "count");
            }
        }
    }
    let total: f64 = counts.iter().sum();
    assert!(total > 0.0);
    let pooled = histograms::pooled(g, &cond, dim);
    assert_eq!(pooled.len(), 40);
    for (k, (lo, hi, share)) in pooled.iter().enumerate() {
        assert!((lo - (-1.0 + 0.05 * k as f64)).abs() < 1e-12 && hi > lo);
        assert!((share - counts[k] / total).abs() < 1e-12, "bin {k}");
    }
    // Rendering no episodes is an option; the fixture has no model to render anyway.
    let out = root.join("out");
    let opts = Options {
        episodes_every: None,
        preface: None,
    };
    write_report(std::slice::from_ref(&c), &out, &opts).unwrap();
    let index = std::fs::read_to_string(out.join("index.md")).unwrap();
    assert!(!index.contains("Test episodes, best and median seed"));
    let _ = std::fs::remove_dir_all(&root);
}

/// The best and the median seed by the final deterministic score (the lower median for an
/// even count, the lowest seed among equal scores).
#[test]
fn episodes_show_the_best_and_the_median_seed() {
    let root = tmp("chosen");
    let c = root.join("lunar-a");
    lunar(&c);
    let sweeps = read_sweeps(std::slice::from_ref(&c)).unwrap();
    let envs = by_env(&sweeps);
    for g in &envs[0].groups {
        let cond = data::Cond {
            model: "final".into(),
            mode: "deterministic".into(),
        };
        let mut by_score: Vec<(f64, u64)> = g
            .runs(&cond)
            .iter()
            .map(|r| (r.metric("return_mean"), r.seed))
            .collect();
        by_score.sort_by(|a, b| a.0.total_cmp(&b.0));
        let chosen = episodes::chosen_seeds(g, "return_mean");
        assert_eq!(chosen[0].1, by_score.last().unwrap().1);
        assert_eq!(chosen[0].0, "best");
        if by_score.len() > 1 {
            assert_eq!(
                chosen[1],
                (
                    "median",
                    by_score[(by_score.len() - 1) / 2].1,
                    by_score[(by_score.len() - 1) / 2].0
                )
            );
        }
    }
    // No model files in the fixture: the index says so instead of failing. A GIF an earlier
    // report left in episodes/ goes; other files there stay.
    let out = root.join("out");
    std::fs::create_dir_all(out.join("episodes")).unwrap();
    std::fs::write(
        out.join("episodes/lunar-0-gaussian-base-seed9.gif"),
        b"GIF89a",
    )
    .unwrap();
    std::fs::write(out.join("episodes/notes.txt"), b"mine").unwrap();
    write_report(std::slice::from_ref(&c), &out, &Options::default()).unwrap();
    let index = std::fs::read_to_string(out.join("index.md")).unwrap();
    assert!(index.contains("Not rendered (no model file)"), "{index}");
    assert!(!out
        .join("episodes/lunar-0-gaussian-base-seed9.gif")
        .exists());
    assert!(out.join("episodes/notes.txt").exists());
    let _ = std::fs::remove_dir_all(&root);
}

/// The table CSV equals stats.rs on the fixture's per-seed values and equals summary.csv.
#[test]
fn table_numbers_equal_stats_and_summary() {
    let root = tmp("numbers");
    let c = root.join("crane-a");
    crane(&c);
    let out = root.join("out");
    write_report(std::slice::from_ref(&c), &out, &Options::default()).unwrap();
    let (th, trows) = read_csv(&out.join("tables/crane.csv"));
    let (rh, rrows) = read_csv(&c.join("runs.csv"));
    let (sh, srows) = read_csv(&c.join("summary.csv"));
    // 2 variants x 2 models x 2 modes.
    assert_eq!(trows.len(), 8);
    let mut checked = 0;
    for t in &trows {
        let key = |h: &[String], r: &[String]| -> Vec<String> {
            ["variant", "model", "mode"]
                .iter()
                .map(|k| r[h.iter().position(|x| x == k).unwrap()].clone())
                .collect()
        };
        let k = key(&th, t);
        for c in tables::TABLE6 {
            let per_seed: Vec<f64> = rrows
                .iter()
                .filter(|r| key(&rh, r) == k)
                .map(|r| field(&rh, r, c.metric))
                .collect();
            assert_eq!(per_seed.len(), 2);
            let want = stats::summarize(&per_seed);
            let srow = srows
                .iter()
                .find(|r| {
                    key(&sh, r) == k
                        && r[sh.iter().position(|x| x == "metric").unwrap()] == c.metric
                })
                .unwrap();
            for (name, v) in data::SUMMARY_VALUES
                .iter()
                .zip(tables::summary_values(&want))
            {
                let got = field(&th, t, &format!("{}_{name}", c.metric));
                assert!(
                    same(got, v),
                    "{k:?} {} {name}: table {got} vs stats {v}",
                    c.metric
                );
                let sv = field(&sh, srow, name);
                assert!(
                    same(got, sv),
                    "{k:?} {} {name}: table {got} vs summary {sv}",
                    c.metric
                );
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 8 * 5 * 8);
    // The seed that never succeeded is left out of the completion time.
    let swap_final = trows
        .iter()
        .find(|r| r[1] == "swap-gaussian" && r[4] == "final" && r[5] == "deterministic")
        .unwrap();
    assert_eq!(field(&th, swap_final, "completion_steps_n"), 1.0);
    assert_eq!(field(&th, swap_final, "success_rate_n"), 2.0);
    let md = std::fs::read_to_string(out.join("tables/crane.md")).unwrap();
    assert!(md.contains("(n = 1)") && md.contains("stochastic") && md.contains("swap-gaussian"));
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_changed_summary_is_reported_not_hidden() {
    let root = tmp("mismatch");
    let c = root.join("lunar-a");
    lunar(&c);
    let path = c.join("summary.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    // Change the first return_mean mean of the summary.
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let i = lines
        .iter()
        .position(|l| l.contains(",return_mean,"))
        .unwrap();
    let mut f: Vec<String> = lines[i].split(',').map(String::from).collect();
    f[7] = "12345".into();
    lines[i] = f.join(",");
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    let out = root.join("out");
    write_report(&[c], &out, &Options::default()).unwrap();
    let index = std::fs::read_to_string(out.join("index.md")).unwrap();
    assert!(
        index.contains("1 of") && index.contains("summary 12345"),
        "{index}"
    );
    let _ = std::fs::remove_dir_all(&root);
}

fn refused(dirs: &[PathBuf], out: &Path, names: &str) {
    let err = write_report(dirs, out, &Options::default()).unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains(names), "{msg} should name {names}");
    assert!(!msg.contains('\n'), "one line: {msg}");
    assert_eq!(err.exit_code(), 2, "{msg}");
    assert!(!out.exists(), "{out:?} written on bad input");
}

#[test]
fn bad_input_names_the_path_and_writes_nothing() {
    let root = tmp("bad");
    let good = root.join("good");
    lunar(&good);
    let out = root.join("out");
    // Not a sweep: a folder without sweep.toml, and a path that does not exist.
    let plain = root.join("plain");
    std::fs::create_dir_all(&plain).unwrap();
    refused(&[good.clone(), plain], &out, "plain");
    refused(&[root.join("nowhere")], &out, "nowhere");
    // A missing file.
    let missing = root.join("missing");
    lunar(&missing);
    std::fs::remove_file(missing.join("episodes.csv")).unwrap();
    refused(&[good, missing], &out, "episodes.csv");
    let no_run = root.join("no-run");
    lunar(&no_run);
    std::fs::remove_file(no_run.join("base/seed1/eval.csv")).unwrap();
    refused(&[no_run], &out, "seed1/eval.csv");
    // Malformed CSVs: a word where a number goes, a ragged row, a missing column.
    let bad_num = root.join("bad-num");
    lunar(&bad_num);
    let runs = bad_num.join("runs.csv");
    let t = std::fs::read_to_string(&runs).unwrap();
    let mut lines: Vec<&str> = t.lines().collect();
    // Line 3's `episodes` field (the 7th) becomes a word.
    let mut fields: Vec<&str> = lines[2].split(',').collect();
    fields[6] = "abc";
    let broken = fields.join(",");
    lines[2] = &broken;
    std::fs::write(&runs, lines.join("\n")).unwrap();
    refused(&[bad_num], &out, "runs.csv: line 3");
    let ragged = root.join("ragged");
    lunar(&ragged);
    let p = ragged.join("base/seed0/progress.csv");
    let t = std::fs::read_to_string(&p).unwrap();
    std::fs::write(&p, t + "1,2,3\n").unwrap();
    refused(&[ragged], &out, "progress.csv");
    let nocol = root.join("nocol");
    lunar(&nocol);
    let p = nocol.join("episodes.csv");
    let t = std::fs::read_to_string(&p).unwrap();
    std::fs::write(&p, t.replacen("length", "len", 1)).unwrap();
    refused(&[nocol], &out, "`length`");
    let bad_toml = root.join("bad-toml");
    lunar(&bad_toml);
    std::fs::write(bad_toml.join("sweep.toml"), "seeds = [").unwrap();
    refused(&[bad_toml], &out, "sweep.toml");
    // A run's log or histogram that is text, not the CSV it should be: no rows to read, but
    // refused, not taken as an empty log (the run used to drop out of the figures unseen).
    for (name, file) in [
        ("junk-eval", "eval.csv"),
        ("junk-progress", "progress.csv"),
        ("junk-actions", "test_actions.csv"),
    ] {
        let sweep = root.join(name);
        lunar(&sweep);
        std::fs::write(sweep.join("base/seed1").join(file), "not a log at all\n").unwrap();
        refused(&[sweep], &out, &format!("seed1/{file}: no `"));
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn densities_are_the_families_pdfs_in_action_space() {
    use statrs::distribution::{Beta, Continuous, Normal};
    // Beta(2, 5) on x = (a + 1)/2: π(a) = pdf(x)/2 (statrs as the reference).
    let a = [-0.9, -0.3, 0.0, 0.4, 0.95];
    let got = plots::action_density("beta", 2.0, 5.0, &a).unwrap();
    let beta = Beta::new(2.0, 5.0).unwrap();
    for (ai, g) in a.iter().zip(got) {
        let want = beta.pdf((ai + 1.0) / 2.0) / 2.0;
        assert!(
            (g - want).abs() < 1e-10 * want.max(1.0),
            "beta at {ai}: {g} vs {want}"
        );
    }
    // Kumaraswamy(2, 5): pdf(x) = a b x^(a-1) (1 - x^a)^(b-1).
    let got = plots::action_density("kumaraswamy", 2.0, 5.0, &a).unwrap();
    for (ai, g) in a.iter().zip(got) {
        let x: f64 = (ai + 1.0) / 2.0;
        let want = 10.0 * x * (1.0 - x * x).powi(4) / 2.0;
        assert!(
            (g - want).abs() < 1e-10 * want.max(1.0),
            "kumaraswamy at {ai}"
        );
    }
    // Squashed Gaussian: N(u; μ, σ) / (1 - a²) at u = atanh(a).
    let got = plots::action_density("gaussian", 0.8, 0.5, &a).unwrap();
    let n = Normal::new(0.8, 0.5).unwrap();
    for (ai, g) in a.iter().zip(got) {
        let want: f64 = n.pdf(f64::atanh(*ai)) / (1.0 - ai * ai);
        assert!((g - want).abs() < 1e-10 * want.max(1.0), "gaussian at {ai}");
    }
}

/// Of two sweeps with the same families and variants, episodes are shown for one group per
/// (distribution, variant): the one with the higher mean final deterministic score.
#[test]
fn episodes_show_one_group_per_family_and_variant() {
    let root = tmp("shown-groups");
    let (a, b) = (root.join("lunar-a"), root.join("lunar-b"));
    lunar(&a);
    lunar_drawn(&b, 21);
    let sweeps = read_sweeps(&[a, b]).unwrap();
    let envs = by_env(&sweeps);
    let groups = &envs[0].groups;
    assert_eq!(groups.len(), 4);
    let cond = data::Cond {
        model: "final".into(),
        mode: "deterministic".into(),
    };
    let mean = |g: &Group| {
        let r = g.runs(&cond);
        r.iter().map(|r| r.metric("return_mean")).sum::<f64>() / r.len() as f64
    };
    let shown = episodes::shown_groups(groups, "return_mean");
    assert_eq!(shown.len(), 2);
    for (i, g) in &shown {
        assert!(std::ptr::eq(*g, &groups[*i]));
        let other = groups
            .iter()
            .find(|h| h.variant == g.variant && h.sweep.name != g.sweep.name)
            .unwrap();
        assert!(mean(g) > mean(other), "{} not the better group", g.label());
    }
    assert_ne!(shown[0].1.variant, shown[1].1.variant);
    let _ = std::fs::remove_dir_all(&root);
}
