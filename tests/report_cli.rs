//! `crane-rl report` as a user runs it: on two small synthetic sweeps (no training), and on bad
//! input (one line naming the path, exit code 2, nothing written).

mod common;
use common::{bin, stderr, tmp};

use common::fixture::{write_sweep, Spec};

fn sweep(dir: &std::path::Path, env: &str, base: &str, swap: &str) {
    write_sweep(
        dir,
        &Spec {
            env,
            base,
            swap: Some(swap),
            seeds: &[0, 1, 2],
            episodes: 3,
            seed: 5,
        },
    )
    .unwrap();
}

#[test]
fn report_on_two_sweeps_writes_index_tables_and_figures() {
    let d = tmp("ok");
    sweep(&d.join("lunar-gauss"), "lunar", "gaussian", "kumaraswamy");
    sweep(&d.join("crane-kum"), "crane", "kumaraswamy", "gaussian");
    let out = d.join("rep");
    let o = bin()
        .arg("report")
        .arg(d.join("lunar-gauss"))
        .arg(d.join("crane-kum"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(said.contains("index.md"), "{said}");
    for f in [
        "index.md",
        "tables/lunar.md",
        "tables/lunar.csv",
        "tables/crane.md",
        "tables/crane.csv",
        "figures/lunar-learning-curves.png",
        "figures/crane-kl-grad-var.svg",
        "figures/crane-episode-length.png",
        "figures/lunar-iqm-improvement.svg",
        "figures/action-densities.png",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let index = std::fs::read_to_string(out.join("index.md")).unwrap();
    assert!(index.contains("swap-kumaraswamy") && index.contains("swap-gaussian"));
    // Set to look at the figures of the fixture.
    if std::env::var_os("CRANE_RL_KEEP_REPORT").is_none() {
        let _ = std::fs::remove_dir_all(&d);
    }
}

#[test]
fn bad_input_is_one_line_exit_2_and_writes_nothing() {
    let d = tmp("bad");
    let good = d.join("good");
    sweep(&good, "lunar", "beta", "gaussian");
    let out = d.join("rep");
    let not_sweep = d.join("not-a-sweep");
    std::fs::create_dir_all(&not_sweep).unwrap();
    let broken = d.join("broken");
    sweep(&broken, "lunar", "beta", "gaussian");
    std::fs::write(broken.join("runs.csv"), "variant,seed\nbase,zero\n").unwrap();
    for (dir, names) in [
        (&not_sweep, "not-a-sweep"),
        (&d.join("absent"), "absent"),
        (&broken, "runs.csv"),
    ] {
        let o = bin()
            .arg("report")
            .arg(&good)
            .arg(dir)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        let e = stderr(&o);
        assert_eq!(e.trim_end().lines().count(), 1, "{e}");
        assert!(e.contains(names), "{e} should name {names}");
        assert!(!out.exists(), "written on bad input");
    }
    let o = bin().arg("report").output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let _ = std::fs::remove_dir_all(&d);
}
