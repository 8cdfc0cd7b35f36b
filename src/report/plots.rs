//! The report's figures: learning curves (the paper's Fig. 7), approx KL and gradient variance
//! per update (Fig. 8), test-episode durations (Fig. 9), IQM and probability of improvement,
//! and the action densities of each family (Fig. 5).
//!
//! Each figure is first reduced to plain series ([`Series`], [`IntervalRow`]) and then drawn by
//! one of three panel painters, so the data rules sit apart from the drawing.

use std::collections::BTreeMap;
use std::ops::Range;

use candle_core::{Device, Tensor};
use plotters::coord::ranged1d::{
    AsRangedCoord, DefaultFormatting, KeyPointHint, Ranged, ValueFormatter,
};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::data::Cond;
use super::figures::{group_colours, render, text, Draw, DrawResult, Figure};
use super::{EnvReport, Group};
use crate::error::{Error, Result};
use crate::eval::stats;
use crate::policy;

/// A line with an optional band: (x, y, band low, band high); NaN y breaks the line, NaN band
/// bounds draw no band there.
pub struct Series {
    pub label: String,
    pub colour: RGBColor,
    pub points: Vec<(f64, f64, f64, f64)>,
}

/// One panel of lines.
pub struct LinePanel {
    pub title: String,
    pub x_desc: String,
    pub y_desc: String,
    pub series: Vec<Series>,
    pub log_y: bool,
    /// Fixed y range (else fitted to the data).
    pub y_range: Option<(f64, f64)>,
    /// Shown instead of the plot when there is nothing to draw.
    pub empty_note: String,
}

/// One row of an interval chart: a point with an interval, or a box (q0, q1, median, q3, q4).
pub struct IntervalRow {
    pub label: String,
    pub colour: RGBColor,
    /// Filled strongly (deterministic) or lightly (stochastic).
    pub strong: bool,
    pub point: f64,
    pub low: f64,
    pub high: f64,
    /// Quartile box, when the row is a box plot.
    pub quartiles: Option<[f64; 5]>,
}

/// A chart of horizontal rows (categories on the y axis).
pub struct RowPanel {
    pub title: String,
    pub x_desc: String,
    pub rows: Vec<IntervalRow>,
    pub x_range: Option<(f64, f64)>,
    /// A vertical reference line (0.5 for probabilities of improvement).
    pub reference: Option<f64>,
    pub empty_note: String,
}

/// Panels laid out in a grid of `cols` columns.
pub struct Grid<P> {
    pub panels: Vec<P>,
    pub cols: usize,
}

fn si(x: f64) -> String {
    let a = x.abs();
    // A tick at zero computed as -2e-16 is zero.
    if a < 1e-12 {
        return "0".into();
    }
    if a >= 1e6 {
        format!("{:.1}M", x / 1e6)
    } else if a >= 1e3 {
        format!("{:.0}k", x / 1e3)
    } else if a != 0.0 && a < 1e-2 {
        format!("{x:.0e}")
    } else {
        format!("{}", (x * 1000.0).round() / 1000.0)
    }
}

/// (min, max) of finite values, widened when degenerate.
fn span(values: impl Iterator<Item = f64>, log: bool) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite() && (!log || *v > 0.0)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        return None;
    }
    if log {
        return Some((lo / 1.5, hi * 1.5));
    }
    let pad = if hi > lo {
        0.05 * (hi - lo)
    } else {
        lo.abs().max(1.0) * 0.1
    };
    Some((lo - pad, hi + pad))
}

fn note<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, title: &str, msg: &str) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let (_, h) = area.dim_in_pixel();
    area.draw(&Text::new(title.to_string(), (20, 15), text(22)))?;
    area.draw(&Text::new(
        msg.to_string(),
        (40, h as i32 / 2),
        text(18).color(&RGBColor(90, 90, 90)),
    ))?;
    Ok(())
}

impl LinePanel {
    fn draw_on<DB: DrawingBackend, Y>(
        &self,
        area: &DrawingArea<DB, Shift>,
        x: Range<f64>,
        y: Y,
    ) -> DrawResult
    where
        DB::ErrorType: 'static,
        Y: AsRangedCoord<Value = f64>,
        Y::CoordDescType: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        let mut chart = ChartBuilder::on(area)
            .caption(&self.title, text(22))
            .margin(12)
            .x_label_area_size(52)
            .y_label_area_size(82)
            .build_cartesian_2d(x, y)?;
        chart
            .configure_mesh()
            .x_desc(self.x_desc.as_str())
            .y_desc(self.y_desc.as_str())
            .label_style(text(15))
            .axis_desc_style(text(17))
            .x_label_formatter(&|v| si(*v))
            .y_label_formatter(&|v| si(*v))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        for s in &self.series {
            let c = s.colour;
            // Band: each contiguous stretch with finite bounds is one polygon.
            for seg in runs(&s.points, |p| {
                p.2.is_finite() && p.3.is_finite() && p.2 < p.3
            }) {
                let mut poly: Vec<(f64, f64)> = seg.iter().map(|p| (p.0, p.3)).collect();
                poly.extend(seg.iter().rev().map(|p| (p.0, p.2)));
                chart.draw_series(std::iter::once(Polygon::new(poly, c.mix(0.2).filled())))?;
            }
            let mut first = true;
            for seg in runs(&s.points, |p| p.1.is_finite()) {
                let line = LineSeries::new(seg.iter().map(|p| (p.0, p.1)), c.stroke_width(2));
                let drawn = chart.draw_series(line)?;
                if first {
                    drawn.label(s.label.clone()).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(3))
                    });
                    first = false;
                }
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(150, 150, 150))
            .label_font(text(15))
            .draw()?;
        Ok(())
    }

    fn draw_area<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let pts = || self.series.iter().flat_map(|s| s.points.iter());
        let xs = span(pts().filter(|p| p.1.is_finite()).map(|p| p.0), false);
        let ys = self
            .y_range
            .or_else(|| span(pts().flat_map(|p| [p.1, p.2, p.3]), self.log_y));
        let (Some((x0, x1)), Some((y0, y1))) = (xs, ys) else {
            return note(area, &self.title, &self.empty_note);
        };
        let x0 = if x0 < 0.0 && pts().all(|p| p.0 >= 0.0) {
            0.0
        } else {
            x0
        };
        if self.log_y {
            self.draw_on(area, x0..x1, (y0..y1).log_scale())
        } else {
            self.draw_on(area, x0..x1, y0..y1)
        }
    }
}

/// The maximal stretches of consecutive points satisfying `keep` (NaN gaps break a line).
fn runs<T: Copy>(points: &[T], keep: impl Fn(&T) -> bool) -> Vec<Vec<T>> {
    let mut out: Vec<Vec<T>> = Vec::new();
    let mut cur = Vec::new();
    for p in points {
        if keep(p) {
            cur.push(*p);
        } else if !cur.is_empty() {
            out.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// The y axis of a [`RowPanel`]: rows at 0, 1, .., n - 1 with a tick at each (plotters'
/// `with_key_points` on f64 loses the mesh's label formatter).
struct RowAxis {
    rows: usize,
}

impl Ranged for RowAxis {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        let r = self.range();
        let t = (v - r.start) / (r.end - r.start);
        limit.0 + (t * (limit.1 - limit.0) as f64).round() as i32
    }

    fn key_points<Hint: KeyPointHint>(&self, _hint: Hint) -> Vec<f64> {
        (0..self.rows).map(|i| i as f64).collect()
    }

    fn range(&self) -> Range<f64> {
        -0.6..self.rows as f64 - 0.4
    }
}

impl RowPanel {
    fn draw_area<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let vals = self.rows.iter().flat_map(|r| {
            let q = r.quartiles.unwrap_or([f64::NAN; 5]);
            [r.point, r.low, r.high, q[0], q[4]]
        });
        let Some((x0, x1)) = self.x_range.or_else(|| span(vals, false)) else {
            return note(area, &self.title, &self.empty_note);
        };
        let n = self.rows.len();
        let longest = self
            .rows
            .iter()
            .map(|r| r.label.chars().count())
            .max()
            .unwrap_or(4);
        let y_area = (longest as u32 * 9 + 20).clamp(120, 560);
        let mut chart = ChartBuilder::on(area)
            .caption(&self.title, text(22))
            .margin(12)
            .x_label_area_size(52)
            .y_label_area_size(y_area)
            .build_cartesian_2d(x0..x1, RowAxis { rows: n })?;
        // Row i is drawn at y = n - 1 - i, so the first row is on top.
        let label_of = |y: &f64| {
            let i = n as i64 - 1 - y.round() as i64;
            usize::try_from(i)
                .ok()
                .and_then(|i| self.rows.get(i))
                .map(|r| r.label.clone())
                .unwrap_or_default()
        };
        chart
            .configure_mesh()
            .x_desc(self.x_desc.as_str())
            .label_style(text(15))
            .axis_desc_style(text(17))
            .x_label_formatter(&|v| si(*v))
            .y_label_formatter(&label_of)
            .disable_y_mesh()
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        if let Some(r) = self.reference {
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(r, -0.6), (r, n as f64 - 0.4)],
                RGBColor(120, 120, 120).stroke_width(1),
            )))?;
        }
        for (i, r) in self.rows.iter().enumerate() {
            draw_row(&mut chart, r, (n - 1 - i) as f64)?;
        }
        Ok(())
    }
}

/// One row of a [`RowPanel`] at height y: its quartile box and whiskers (or its interval as a
/// bar) and its point.
fn draw_row<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<plotters::coord::types::RangedCoordf64, RowAxis>>,
    r: &IntervalRow,
    y: f64,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let c = r.colour;
    let fill = if r.strong { c.mix(0.55) } else { c.mix(0.2) };
    if let Some([q0, q1, q2, q3, q4]) = r.quartiles {
        let h = 0.3;
        chart.draw_series(std::iter::once(Rectangle::new(
            [(q1, y - h), (q3, y + h)],
            fill.filled(),
        )))?;
        chart.draw_series(std::iter::once(Rectangle::new(
            [(q1, y - h), (q3, y + h)],
            c.stroke_width(1),
        )))?;
        for seg in [
            vec![(q0, y), (q1, y)],
            vec![(q3, y), (q4, y)],
            vec![(q0, y - h / 2.0), (q0, y + h / 2.0)],
            vec![(q4, y - h / 2.0), (q4, y + h / 2.0)],
            vec![(q2, y - h), (q2, y + h)],
        ] {
            chart.draw_series(std::iter::once(PathElement::new(seg, c.stroke_width(2))))?;
        }
    } else if r.low.is_finite() && r.high.is_finite() {
        let h = 0.22;
        chart.draw_series(std::iter::once(Rectangle::new(
            [(r.low, y - h), (r.high.max(r.low + 1e-12), y + h)],
            fill.filled(),
        )))?;
    }
    if r.point.is_finite() {
        chart.draw_series(std::iter::once(Circle::new(
            (r.point, y),
            5,
            BLACK.filled(),
        )))?;
    }
    Ok(())
}

impl Draw for Grid<LinePanel> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let rows = self.panels.len().div_ceil(self.cols);
        for (p, area) in self.panels.iter().zip(root.split_evenly((rows, self.cols))) {
            p.draw_area(&area)?;
        }
        Ok(())
    }
}

/// Row panels are stacked (`cols` is ignored), each as tall as its rows need.
impl Draw for Grid<RowPanel> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let weights: Vec<f64> = self
            .panels
            .iter()
            .map(|p| 2.5 + p.rows.len() as f64)
            .collect();
        let total: f64 = weights.iter().sum();
        let (_, h) = root.dim_in_pixel();
        let mut rest = root.clone();
        for (i, p) in self.panels.iter().enumerate() {
            if i + 1 == self.panels.len() {
                p.draw_area(&rest)?;
            } else {
                let px = (h as f64 * weights[i] / total) as i32;
                let (top, bottom) = rest.split_vertically(px);
                p.draw_area(&top)?;
                rest = bottom;
            }
        }
        Ok(())
    }
}

fn rows_height(panels: &[RowPanel]) -> u32 {
    panels
        .iter()
        .map(|p| 130 + 40 * p.rows.len().max(1) as u32)
        .sum::<u32>()
}

/// Across-seed mean and ± std band of per-seed series keyed by x (seeds missing at an x are
/// left out there).
fn mean_band(per_seed: &[Vec<(f64, f64)>]) -> Vec<(f64, f64, f64, f64)> {
    let mut at: BTreeMap<i64, (f64, Vec<f64>)> = BTreeMap::new();
    for s in per_seed {
        for &(x, y) in s {
            if y.is_finite() {
                at.entry(x.round() as i64)
                    .or_insert((x, Vec::new()))
                    .1
                    .push(y);
            }
        }
    }
    at.into_values()
        .map(|(x, ys)| {
            let m = stats::mean(&ys);
            let sd = stats::std(&ys);
            (x, m, m - sd, m + sd)
        })
        .collect()
}

/// The validation metric of an environment: (eval.csv field index, axis text).
fn validation_metric(env: &str) -> (usize, &'static str) {
    if crate::env::kind::reports_success(env) {
        (2, "validation success rate (fraction)")
    } else {
        (1, "validation return (mean over episodes)")
    }
}

/// The test metric of an environment (runs.csv column, axis text).
pub(super) fn test_metric(env: &str) -> (&'static str, &'static str) {
    if crate::env::kind::reports_success(env) {
        ("success_rate", "test success rate (fraction)")
    } else {
        ("return_mean", "test score (mean return)")
    }
}

pub(super) fn colours(env: &EnvReport) -> Vec<RGBColor> {
    group_colours(env.groups.iter().map(|g| g.distribution.as_str()))
}

fn curves_of<'a>(g: &'a Group) -> impl Iterator<Item = &'a super::data::RunCurves> + 'a {
    g.seeds()
        .into_iter()
        .filter_map(move |s| g.sweep.curves.get(&(g.variant.clone(), s)))
}

fn learning_curves(env: &EnvReport) -> Result<Figure> {
    let (field, y_desc) = validation_metric(&env.env);
    let series = env
        .groups
        .iter()
        .zip(colours(env))
        .map(|(g, colour)| {
            let per_seed: Vec<Vec<(f64, f64)>> = curves_of(g)
                .map(|c| {
                    c.eval
                        .iter()
                        .map(|e| (e.0, if field == 1 { e.1 } else { e.2 }))
                        .collect()
                })
                .collect();
            Series {
                label: g.label(),
                colour,
                points: mean_band(&per_seed),
            }
        })
        .collect();
    let panel = LinePanel {
        title: format!("{}: validation score during training", env.env),
        x_desc: "timesteps (environment steps)".into(),
        y_desc: y_desc.into(),
        series,
        log_y: false,
        y_range: None,
        empty_note: "no periodic evaluations in eval.csv".into(),
    };
    render(
        &format!("{}-learning-curves", env.env),
        "Learning curves (the paper's Fig. 7): validation score of the periodic evaluations \
         against training timesteps, mean across seeds with a ± 1 std band.",
        (1100, 650),
        &Grid {
            panels: vec![panel],
            cols: 1,
        },
    )
}

fn kl_and_grad_var(env: &EnvReport) -> Result<Figure> {
    let mut kl = Vec::new();
    let mut gv = Vec::new();
    for (g, colour) in env.groups.iter().zip(colours(env)) {
        let cs: Vec<_> = curves_of(g).collect();
        let pick = |f: fn(&(f64, f64, f64, f64)) -> f64| -> Vec<Vec<(f64, f64)>> {
            cs.iter()
                .map(|c| c.progress.iter().map(|p| (p.1, f(p))).collect())
                .collect()
        };
        kl.push(Series {
            label: g.label(),
            colour,
            points: mean_band(&pick(|p| p.2)),
        });
        gv.push(Series {
            label: g.label(),
            colour,
            points: mean_band(&pick(|p| p.3)),
        });
    }
    let panels = vec![
        LinePanel {
            title: "approx KL per update".into(),
            x_desc: "timesteps (environment steps)".into(),
            y_desc: "approx KL(old ‖ new) (nats)".into(),
            series: kl,
            log_y: false,
            y_range: None,
            empty_note: "no approx_kl in progress.csv".into(),
        },
        LinePanel {
            title: "policy-gradient variance per update".into(),
            x_desc: "timesteps (environment steps)".into(),
            y_desc: "grad_var (log scale)".into(),
            series: gv,
            log_y: true,
            y_range: None,
            empty_note: "no grad_var in progress.csv (column empty)".into(),
        },
    ];
    render(
        &format!("{}-kl-grad-var", env.env),
        "Approximate KL between consecutive policies per update (the paper's Fig. 8) and, beside \
         it, the variance of the policy gradient across the update's minibatches (progress.csv \
         `grad_var`); mean across seeds with a ± 1 std band.",
        (1500, 620),
        &Grid { panels, cols: 2 },
    )
}

fn quartiles(x: &[f64]) -> [f64; 5] {
    [0.0, 0.25, 0.5, 0.75, 1.0].map(|q| stats::quantile(x, q))
}

fn episode_lengths(env: &EnvReport) -> Result<Figure> {
    let mut rows = Vec::new();
    for (g, colour) in env.groups.iter().zip(colours(env)) {
        for mode in ["deterministic", "stochastic"] {
            let cond = Cond {
                model: "final".into(),
                mode: mode.into(),
            };
            let lengths: Vec<f64> = g
                .sweep
                .test_episodes
                .iter()
                .filter(|e| e.variant == g.variant && e.cond == cond && e.length.is_finite())
                .map(|e| e.length)
                .collect();
            if lengths.is_empty() {
                continue;
            }
            rows.push(IntervalRow {
                label: format!("{} · {mode}", g.label()),
                colour,
                strong: mode == "deterministic",
                point: stats::mean(&lengths),
                low: f64::NAN,
                high: f64::NAN,
                quartiles: Some(quartiles(&lengths)),
            });
        }
    }
    let panel = RowPanel {
        title: format!("{}: test episode duration (final model)", env.env),
        x_desc: "episode length (steps)".into(),
        rows,
        x_range: None,
        reference: None,
        empty_note: "no test episodes of the final model in episodes.csv".into(),
    };
    let h = rows_height(std::slice::from_ref(&panel)).max(300);
    render(
        &format!("{}-episode-length", env.env),
        "Test-episode duration per distribution (the paper's Fig. 9), final model, all seeds' \
         test episodes pooled: box from the first to the third quartile, line at the median, \
         whiskers to the shortest and longest episode, dot at the mean; strong fill for \
         deterministic actions, light for sampled (stochastic) ones.",
        (1200, h),
        &Grid {
            panels: vec![panel],
            cols: 1,
        },
    )
}

/// The final model's per-seed test metric over a group's runs, for one test mode.
fn final_metric(g: &Group, metric: &str, mode: &str) -> Vec<f64> {
    let cond = Cond {
        model: "final".into(),
        mode: mode.into(),
    };
    g.runs(&cond)
        .iter()
        .map(|r| r.metric(metric))
        .filter(|v| !v.is_nan())
        .collect()
}

/// One row per group: its interquartile mean across seeds with the bootstrap interval.
fn iqm_rows(env: &EnvReport, metric: &str, mode: &str) -> Vec<IntervalRow> {
    let (b, seed) = (stats::BOOTSTRAP_RESAMPLES, stats::BOOTSTRAP_SEED);
    let mut rows = Vec::new();
    for (g, colour) in env.groups.iter().zip(colours(env)) {
        let v = final_metric(g, metric, mode);
        if v.is_empty() {
            continue;
        }
        let (low, high) = stats::iqm_ci95(std::slice::from_ref(&v), b, seed);
        rows.push(IntervalRow {
            label: format!("{} · {mode}", g.label()),
            colour,
            strong: mode == "deterministic",
            point: stats::iqm(&v),
            low,
            high,
            quartiles: None,
        });
    }
    rows
}

/// One row per pair of groups: the probability that a seed of the first scores above one of
/// the second, with the bootstrap interval.
fn improvement_rows(env: &EnvReport, metric: &str, mode: &str) -> Vec<IntervalRow> {
    let (b, seed) = (stats::BOOTSTRAP_RESAMPLES, stats::BOOTSTRAP_SEED);
    let mut rows = Vec::new();
    for (i, (gi, ci)) in env.groups.iter().zip(colours(env)).enumerate() {
        for gj in env.groups.iter().skip(i + 1) {
            let (x, y) = (
                final_metric(gi, metric, mode),
                final_metric(gj, metric, mode),
            );
            if x.is_empty() || y.is_empty() {
                continue;
            }
            let (x1, y1) = (std::slice::from_ref(&x), std::slice::from_ref(&y));
            let (low, high) = stats::prob_improvement_ci95(x1, y1, b, seed);
            rows.push(IntervalRow {
                label: format!("P({} > {}) · {mode}", gi.label(), gj.label()),
                colour: ci,
                strong: mode == "deterministic",
                point: stats::prob_improvement(&x, &y),
                low,
                high,
                quartiles: None,
            });
        }
    }
    rows
}

fn iqm_and_improvement(env: &EnvReport) -> Result<Figure> {
    let (metric, x_desc) = test_metric(&env.env);
    let modes = ["deterministic", "stochastic"];
    let iqm_rows = modes
        .iter()
        .flat_map(|m| iqm_rows(env, metric, m))
        .collect();
    let poi_rows = modes
        .iter()
        .flat_map(|m| improvement_rows(env, metric, m))
        .collect();
    let panels = vec![
        RowPanel {
            title: format!("{}: interquartile mean across seeds (final model)", env.env),
            x_desc: format!("IQM of the {x_desc}, 95% stratified bootstrap CI"),
            rows: iqm_rows,
            x_range: None,
            reference: None,
            empty_note: "no final-model runs in runs.csv".into(),
        },
        RowPanel {
            title: "probability of improvement".into(),
            x_desc: "P(X > Y) over seeds (Mann-Whitney U / nm), 95% bootstrap CI".into(),
            rows: poi_rows,
            x_range: Some((0.0, 1.0)),
            reference: Some(0.5),
            empty_note: "a single group: nothing to compare".into(),
        },
    ];
    let h = rows_height(&panels);
    render(
        &format!("{}-iqm-improvement", env.env),
        "Interquartile mean of the per-seed test metric with its 95% stratified percentile \
         bootstrap interval (Agarwal et al. 2021), and the probability that a run of one group \
         scores above a run of another (ties count one half), with its bootstrap interval; bar \
         = interval, dot = estimate.",
        (1400, h),
        &Grid { panels, cols: 1 },
    )
}

/// The line and interval figures of one environment (the report adds its action histograms,
/// drawn with these panels).
pub fn env_figures(env: &EnvReport) -> Result<Vec<Figure>> {
    Ok(vec![
        learning_curves(env)?,
        kl_and_grad_var(env)?,
        episode_lengths(env)?,
        iqm_and_improvement(env)?,
    ])
}

/// Colours of the parameter sets within a panel of Fig. 5.
const PARAM_COLOURS: [RGBColor; 4] = [
    RGBColor(0, 0, 0),
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
];

/// Highest density drawn; the squashed Gaussian with a wide σ goes to infinity at ±1.
const DENSITY_CAP: f64 = 4.0;

/// π(a) of `family` at `actions`, through the family's composed log-prob formulas (the
/// reference PPO's fused kernels are tested against), with raw heads that give (p, q).
pub fn action_density(family: &str, p: f64, q: f64, actions: &[f64]) -> Result<Vec<f64>> {
    let dist = policy::by_name(family).map_err(|e| Error::Runtime(e.to_string()))?;
    let [h0, h1] = dist.heads_of(p, q);
    let n = actions.len();
    let latent: Vec<f64> = actions.iter().map(|a| dist.latent_of_action(*a)).collect();
    let t = |v: Vec<f64>| Tensor::from_vec(v, (n, 1), &Device::Cpu);
    let lp = dist.log_prob(&t(vec![h0; n])?, &t(vec![h1; n])?, &t(latent)?)?;
    Ok(lp.to_vec1::<f64>()?.into_iter().map(f64::exp).collect())
}

/// Fig. 5: action densities of each family for a few parameters.
pub fn density_figure() -> Result<Figure> {
    let grid: Vec<f64> = (1..400).map(|i| -1.0 + 2.0 * i as f64 / 400.0).collect();
    let mut panels = Vec::new();
    for f in policy::REGISTRY {
        let (family, [n0, n1]) = (f.name, f.natural);
        let mut series = Vec::new();
        for ((p, q), colour) in f.examples.iter().zip(PARAM_COLOURS) {
            let dens = action_density(family, *p, *q, &grid)?;
            let label = format!("{n0} = {p}, {n1} = {q}");
            let points = grid
                .iter()
                .zip(dens)
                .map(|(a, d)| {
                    let y = if d <= DENSITY_CAP { d } else { f64::NAN };
                    (*a, y, f64::NAN, f64::NAN)
                })
                .collect();
            series.push(Series {
                label,
                colour,
                points,
            });
        }
        panels.push(LinePanel {
            title: family.to_string(),
            x_desc: "action a".into(),
            y_desc: "density π(a)".into(),
            series,
            log_y: false,
            y_range: Some((0.0, DENSITY_CAP)),
            empty_note: String::new(),
        });
    }
    render(
        "action-densities",
        "Action densities on [-1, 1] of each family for a few parameters (the paper's Fig. 5), \
         computed with crane-rl's own log-prob functions (src/policy). The squashed Gaussian's \
         (μ, σ) are those of u before tanh; Kumaraswamy and Beta (α, β) act on x = (a + 1)/2. \
         Densities above 4 are cut off.",
        (1650, 560),
        &Grid { panels, cols: 3 },
    )
}
