//! index.md: the page a user opens first, with the sweeps read, how the numbers are made, each
//! environment's tables and figures, and what the report could not show.

use std::fmt::Write as _;

use super::data::Sweep;
use super::episodes::EpisodeSection;
use super::figures::Figure;
use super::EnvReport;
use crate::eval::stats;

pub struct Page {
    text: String,
}

impl Page {
    pub fn new(sweeps: &[Sweep], preface: Option<&str>) -> Self {
        let mut t = String::from("# crane-rl report\n\n");
        if let Some(p) = preface {
            t += p;
            t += "\n";
        }
        t += "Sweeps read (one folder each, written by `crane-rl eval`):\n\n";
        t += "| Sweep | Folder | Variants | Seeds | Test episodes per model and mode |\n";
        t += "|---|---|---|---|---|\n";
        for s in sweeps {
            let mut variants: Vec<&str> = s.runs.iter().map(|r| r.variant.as_str()).collect();
            variants.dedup();
            variants.sort();
            variants.dedup();
            let _ = writeln!(
                t,
                "| {} | `{}` | {} | {} | {} |",
                s.name,
                s.dir.display(),
                variants.join(", "),
                s.seeds,
                s.episodes
            );
        }
        let _ = write!(
            t,
            "\n## How the numbers are made\n\n\
             - Each table cell summarises one value per seed (a run's mean over its test \
             episodes, from runs.csv) across the seeds of a group (sweep and variant): \
             mean ± sample std (n − 1), and the 95% confidence interval of the mean \
             `mean ± t.ppf(0.975, n − 1) · std / √n` (Student t with n − 1 degrees of freedom; \
             none for one seed).\n\
             - IQM: the mean of the middle half, scipy's `trim_mean(x, 0.25)` (drops \
             ⌊n/4⌋ seeds at each end), with a 95% percentile bootstrap interval: {} resamples of \
             the seeds with replacement, stratified by environment, seeded ({:#x}) so the \
             report is reproducible (Agarwal et al. 2021).\n\
             - Probability of improvement P(X > Y): the Mann–Whitney U statistic over n·m, \
             ties counting one half, with the same bootstrap.\n\
             - AUC: a run's mean validation score over its periodic evaluations (eval.csv rows \
             with final = 0 and timesteps > 0), averaged over seeds.\n\
             - Test modes: *deterministic* acts with the distribution's deterministic action, \
             *stochastic* samples the policy; *final* is the model at the end of training, *best* \
             the checkpoint with the best validation score. Both are shown and labelled.\n\
             - Completion time counts successful episodes only; a seed without a success is left \
             out of that column (its n is then shown).\n",
            stats::BOOTSTRAP_RESAMPLES,
            stats::BOOTSTRAP_SEED
        );
        Page { text: t }
    }

    pub fn env_section(
        &mut self,
        env: &EnvReport,
        table: &str,
        diagnostics: &str,
        compared: usize,
        mismatches: &[String],
        figures: &[Figure],
    ) {
        let t = &mut self.text;
        let which = if crate::env::kind::reports_success(&env.env) {
            "Table 6 (crane: success rate, collision rate, completion time)"
        } else {
            "Table 5 (test score)"
        };
        let _ = write!(
            t,
            "\n## {}\n\n### {which}\n\nAlso as [CSV](tables/{}.csv), full precision. {}\n\n{table}",
            env.env,
            env.env,
            paper(&env.env)
        );
        let _ = write!(
            t,
            "\n### Training diagnostics and wall time\n\n\
             [CSV](tables/{}-diagnostics.csv)\n\n{diagnostics}\n\
             The wall time per 1,000 test steps is the acting cost: the policy's forward pass, \
             its draw and the environment's step, timed while the test episodes ran (on a \
             shared machine, so noisy). Networks differ between configs; a swap row and the \
             row of the config it swaps share theirs, so their ratio is the two families' \
             cost alone. `cargo bench --bench family_cost` times every family with one \
             network.\n",
            env.env
        );
        if compared == 0 {
            t.push_str(
                "\nNo summary.csv rows matched these cells, so nothing was cross-checked.\n",
            );
        } else if mismatches.is_empty() {
            let _ = writeln!(
                t,
                "\nCross-check: the {compared} values above that summary.csv also gives agree \
                 with it."
            );
        } else {
            let _ = writeln!(
                t,
                "\n**Cross-check: {} of {compared} values differ from summary.csv:**\n",
                mismatches.len()
            );
            for m in mismatches {
                let _ = writeln!(t, "- {m}");
            }
        }
        t.push_str("\n### Figures\n");
        for f in figures {
            figure(t, f);
        }
    }

    pub fn episodes(&mut self, section: &EpisodeSection) {
        let t = &mut self.text;
        t.push_str("\n### Test episodes, best and median seed\n");
        t.push_str(
            "\nOne group per distribution and variant: the one with the best mean score (final \
             model, deterministic actions); in it the best and the median seed.\n",
        );
        if section.shown.is_empty() && section.missing.is_empty() {
            t.push_str("\nNo run has a final deterministic score to choose seeds by.\n");
        }
        for s in &section.shown {
            let _ = write!(t, "\n![{}]({})\n\n{}\n", s.path, s.path, s.caption);
        }
        if !section.missing.is_empty() {
            t.push_str("\nNot rendered (no model file):\n\n");
            for m in &section.missing {
                let _ = writeln!(t, "- {m}");
            }
        }
    }

    pub fn densities(&mut self, f: &Figure) {
        self.text.push_str("\n## Action distributions\n");
        figure(&mut self.text, f);
    }

    pub fn finish(self) -> String {
        self.text
    }
}

/// What the paper reported for the environment (Picchi and Brell-Çokcan 2025, Tables 5 and 6),
/// to read beside the table.
fn paper(env: &str) -> &'static str {
    match env {
        "lunar" => {
            "The paper reported (test score, mean ± std across 10 seeds): Gaussian 244.9 ± 10.9, \
             Kumaraswamy 240.8 ± 23.8, Beta 219.8 ± 5.2 (its second-ranked Beta 233.0 ± 14.5)."
        }
        "crane" => {
            "The paper reported success rates of 0.93–0.99 (Gaussian), 0.80–0.84 (Kumaraswamy; \
             0.97 with the Gaussian's hyperparameters) and 0.78–0.87 (Beta), collision rates \
             ≤ 0.04, and Beta episodes 4–5× longer than the Gaussian's."
        }
        _ => "",
    }
}

fn figure(t: &mut String, f: &Figure) {
    let _ = write!(
        t,
        "\n![{name}](figures/{name}.png)\n\n{} ([SVG](figures/{name}.svg))\n",
        f.caption,
        name = f.name
    );
}
