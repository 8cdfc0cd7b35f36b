//! `crane-rl report`: the paper's tables and figures from one or more sweep folders written by
//! `crane-rl eval` (layout: sweep.toml, runs.csv, episodes.csv, summary.csv and one run folder
//! per variant and seed).
//!
//! [`data`] reads a sweep, [`tables`] builds Table 5 / Table 6 in Markdown and CSV from the
//! across-seed statistics of [`crate::eval::stats`], [`figures`] draws PNG and SVG with plotters
//! (text in the embedded DejaVu Sans, never a system font), and [`write_report`] puts them and
//! an `index.md` into one folder; [`histograms`] draws the test actions per component and
//! [`episodes`] replays and renders a test episode of the best and the median seed. Sweeps of the same environment share one table and one set of
//! figures; each (sweep, variant) is a *group*, one row per test condition (final or best
//! model, deterministic or stochastic actions).
//!
//! Everything is read and drawn in memory first: bad input writes nothing. This module depends
//! on `eval::stats`, `policy` (the densities of Fig. 5), `run::files` and `error`.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::run::files::write_atomic;

pub mod data;
pub mod episodes;
pub mod figures;
#[cfg(test)]
#[path = "../../tests/common/fixture.rs"]
mod fixture;
pub mod histograms;
mod index;
mod plots;
pub mod tables;
#[cfg(test)]
mod tests;

use data::{Cond, RunRow, Sweep};

/// One (sweep, variant): the runs of one configuration across seeds.
pub struct Group<'a> {
    pub sweep: &'a Sweep,
    pub variant: String,
    pub distribution: String,
    pub env: String,
}

impl Group<'_> {
    /// The legend and row label: distribution, sweep and (for a swap) variant.
    pub fn label(&self) -> String {
        if self.variant == "base" {
            format!("{} [{}]", self.distribution, self.sweep.name)
        } else {
            format!(
                "{} [{}, {}]",
                self.distribution, self.sweep.name, self.variant
            )
        }
    }

    /// The group's runs.csv rows under `cond`, by seed.
    pub fn runs(&self, cond: &Cond) -> Vec<&RunRow> {
        let mut v: Vec<&RunRow> = self
            .sweep
            .runs
            .iter()
            .filter(|r| r.variant == self.variant && &r.cond == cond)
            .collect();
        v.sort_by_key(|r| r.seed);
        v
    }

    /// The seeds of the group, ascending.
    pub fn seeds(&self) -> Vec<u64> {
        let s: BTreeSet<u64> = self
            .sweep
            .runs
            .iter()
            .filter(|r| r.variant == self.variant)
            .map(|r| r.seed)
            .collect();
        s.into_iter().collect()
    }
}

/// All groups of one environment.
pub struct EnvReport<'a> {
    pub env: String,
    pub groups: Vec<Group<'a>>,
}

/// Test conditions in the order tables and figures show them.
pub const CONDS: [(&str, &str); 4] = [
    ("final", "deterministic"),
    ("final", "stochastic"),
    ("best", "deterministic"),
    ("best", "stochastic"),
];

impl EnvReport<'_> {
    /// The conditions present in any group, in [`CONDS`] order.
    pub fn conds(&self) -> Vec<Cond> {
        CONDS
            .iter()
            .map(|(model, mode)| Cond {
                model: model.to_string(),
                mode: mode.to_string(),
            })
            .filter(|c| {
                self.groups
                    .iter()
                    .any(|g| g.sweep.runs.iter().any(|r| &r.cond == c))
            })
            .collect()
    }

    /// The condition the figures use: the final model, deterministic, or else the first present.
    pub fn headline(&self) -> Option<Cond> {
        self.conds().into_iter().next()
    }
}

/// Groups the sweeps' (variant) runs by environment, environments and groups in first-seen
/// order.
pub fn by_env(sweeps: &[Sweep]) -> Vec<EnvReport<'_>> {
    let mut envs: Vec<EnvReport> = Vec::new();
    for sw in sweeps {
        for r in &sw.runs {
            let pos = match envs.iter().position(|e| e.env == r.env) {
                Some(p) => p,
                None => {
                    envs.push(EnvReport {
                        env: r.env.clone(),
                        groups: Vec::new(),
                    });
                    envs.len() - 1
                }
            };
            let e = &mut envs[pos];
            let known = e
                .groups
                .iter()
                .any(|g| std::ptr::eq(g.sweep, sw) && g.variant == r.variant);
            if !known {
                e.groups.push(Group {
                    sweep: sw,
                    variant: r.variant.clone(),
                    distribution: r.distribution.clone(),
                    env: r.env.clone(),
                });
            }
        }
    }
    envs
}

/// Reads the sweeps, refusing duplicates; sweeps whose folder names collide are labelled by
/// their whole path.
pub fn read_sweeps(dirs: &[PathBuf]) -> Result<Vec<Sweep>> {
    if dirs.is_empty() {
        return Err(Error::usage("report: give at least one sweep folder"));
    }
    let mut sweeps: Vec<Sweep> = Vec::new();
    let mut seen = BTreeSet::new();
    for d in dirs {
        let canon = d.canonicalize().map_err(|e| Error::io(d, e))?;
        if !seen.insert(canon) {
            return Err(Error::usage(format!("{}: given twice", d.display())));
        }
        sweeps.push(data::read_sweep(d)?);
    }
    let names: Vec<String> = sweeps.iter().map(|s| s.name.clone()).collect();
    for s in &mut sweeps {
        if names.iter().filter(|n| **n == s.name).count() > 1 {
            s.name = s.dir.display().to_string();
        }
    }
    Ok(sweeps)
}

/// A file of the report, relative to the output folder.
pub struct Output {
    pub path: PathBuf,
    pub bytes: Vec<u8>,
}

/// What a report includes beyond its tables and figures.
#[derive(Clone, Debug)]
pub struct Options {
    /// Render test episodes of the best and the median seed of each group as GIFs, keeping
    /// every k-th step; `None` renders none.
    pub episodes_every: Option<usize>,
    /// Markdown that opens index.md, before the sweeps (the protocol's headline tables).
    pub preface: Option<String>,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            episodes_every: Some(2),
            preface: None,
        }
    }
}

/// Builds every table, figure, rendered episode and the index in memory.
pub fn build(sweeps: &[Sweep], opts: &Options) -> Result<Vec<Output>> {
    let envs = by_env(sweeps);
    let mut out = Vec::new();
    let mut page = index::Page::new(sweeps, opts.preface.as_deref());
    for env in &envs {
        let main = tables::main_columns(&env.env);
        let rows = tables::rows(env, main);
        let diag = tables::rows(env, &tables::DIAGNOSTICS);
        let (compared, mismatches) = tables::check_summary(&rows, main);
        let md = tables::markdown(&rows, main);
        let diag_md = tables::markdown(&diag, &tables::DIAGNOSTICS);
        let stem = format!("tables/{}", env.env);
        out.push(Output {
            path: format!("{stem}.md").into(),
            bytes: format!("{md}\n{diag_md}").into_bytes(),
        });
        out.push(Output {
            path: format!("{stem}.csv").into(),
            bytes: tables::csv(&rows, main).into_bytes(),
        });
        out.push(Output {
            path: format!("{stem}-diagnostics.csv").into(),
            bytes: tables::csv(&diag, &tables::DIAGNOSTICS).into_bytes(),
        });
        let mut figs = plots::env_figures(env)?;
        figs.push(histograms::action_histograms(env)?);
        page.env_section(env, &md, &diag_md, compared, &mismatches, &figs);
        out.extend(figs.into_iter().flat_map(|f| f.outputs()));
        if let Some(every) = opts.episodes_every {
            let (gifs, section) = episodes::env_episodes(env, every)?;
            page.episodes(&section);
            out.extend(gifs);
        }
    }
    let dens = plots::density_figure()?;
    page.densities(&dens);
    out.extend(dens.outputs());
    out.push(Output {
        path: "index.md".into(),
        bytes: page.finish().into_bytes(),
    });
    Ok(out)
}

/// `crane-rl report DIR... --out OUT`: reads the sweeps, builds everything (rendering test
/// episodes as `opts` says), then writes it under
/// `out` (folders created as needed, each file atomically). Returns the paths written.
pub fn write_report(dirs: &[PathBuf], out: &Path, opts: &Options) -> Result<Vec<PathBuf>> {
    write_sweeps(&read_sweeps(dirs)?, out, opts)
}

/// [`write_report`] of sweeps already read.
pub fn write_sweeps(sweeps: &[Sweep], out: &Path, opts: &Options) -> Result<Vec<PathBuf>> {
    let files = build(sweeps, opts)?;
    let mut written = Vec::new();
    for f in files {
        let path = out.join(&f.path);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
        }
        write_atomic(&path, &f.bytes)?;
        written.push(path);
    }
    remove_stale_episodes(&out.join("episodes"), &written)?;
    Ok(written)
}

/// The report owns its `episodes/` folder: GIFs an earlier report wrote there for seeds or
/// groups this one does not show are removed, so the folder matches index.md.
fn remove_stale_episodes(dir: &Path, written: &[PathBuf]) -> Result<()> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    for e in entries {
        let path = e.map_err(|e| Error::io(dir, e))?.path();
        let gif = path.extension().is_some_and(|x| x == "gif");
        if gif && path.is_file() && !written.contains(&path) {
            std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
        }
    }
    Ok(())
}
