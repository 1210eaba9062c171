//! The report of a sweep, from its `results.csv`: the distribution of each metric
//! (histogram beside the ECDF), the main metrics against each axis, and the worst
//! trials with the command that re-runs each alone.

use super::figures::{err, register_font};
use crate::metrics::quantile;
use crate::sweep_files::{self as results, read_manifest, Manifest};
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Figure size of the sweep's figures, pixels.
const SIZE: (u32, u32) = (1000, 420);
const BLUE: RGBColor = RGBColor(31, 119, 180);
/// Trials listed as the worst.
const WORST: usize = 10;

/// One result column as numbers (`None` where the cell is empty or not a number).
struct Column {
    name: String,
    values: Vec<Option<f64>>,
}

fn file_name(metric: &str) -> String {
    metric.replace(['.', '[', ']'], "_").trim_end_matches('_').to_string()
}

/// Write `report.md` and the figures into `dir` (the sweep's output directory) and
/// return the report's path.
pub fn report(dir: &Path) -> Result<PathBuf, String> {
    let manifest = read_manifest(dir)?;
    let path = dir.join(results::RESULTS);
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let records = results::parse(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let (header, rows) = records.split_first().ok_or_else(|| format!("{}: empty", path.display()))?;
    let col = |name: &str| header.iter().position(|h| h == name);
    let numeric = |i: usize| Column {
        name: header[i].clone(),
        values: rows.iter().map(|r| r.get(i).and_then(|c| c.parse::<f64>().ok())).collect(),
    };
    let refused_at = col("refused");
    let index_at = col("index").ok_or_else(|| format!("{}: no `index` column", path.display()))?;
    let metrics: Vec<Column> = header
        .iter()
        .enumerate()
        .filter(|(_, h)| h.ends_with("_mm") || h.ends_with("_pct"))
        .map(|(i, _)| numeric(i))
        .collect();
    let axes: Vec<Column> = manifest.axes.iter().filter_map(|a| col(a)).map(numeric).collect();
    register_font();

    let mut md = String::new();
    let _ = writeln!(md, "# Sweep `{}`\n", manifest.spec);
    let refused: Vec<&Vec<String>> =
        rows.iter().filter(|r| refused_at.and_then(|i| r.get(i)).is_some_and(|c| !c.is_empty())).collect();
    let _ = writeln!(
        md,
        "{} trials ({} refused by the set-up's validation, not run), controllers {}; steady state = the second half of each trial.\n",
        rows.len(),
        refused.len(),
        manifest.controllers.join(", ")
    );
    let _ = writeln!(md, "| metric | n | min | 5 % | median | mean | 95 % | max |\n|---|---|---|---|---|---|---|---|");
    for m in &metrics {
        let mut v: Vec<f64> = m.values.iter().flatten().copied().filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        if v.is_empty() {
            continue;
        }
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let _ = writeln!(
            md,
            "| `{}` | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
            m.name,
            v.len(),
            v[0],
            quantile(&v, 0.05),
            quantile(&v, 0.5),
            mean,
            quantile(&v, 0.95),
            v[v.len() - 1]
        );
        let png = dir.join(format!("sweep-{}.png", file_name(&m.name)));
        distribution_figure(&png, &m.name, &v)?;
    }
    // Stop reasons per controller.
    for c in &manifest.controllers {
        if let Some(i) = col(&format!("{c}.stop")) {
            let mut counts: std::collections::BTreeMap<&str, usize> = Default::default();
            for r in rows {
                if let Some(s) = r.get(i).filter(|s| !s.is_empty()) {
                    *counts.entry(s.as_str()).or_default() += 1;
                }
            }
            let list: Vec<String> = counts.iter().map(|(k, n)| format!("{k} {n}")).collect();
            let _ = writeln!(md, "\n`{c}` ended: {}", list.join(", "));
        }
    }
    let _ = writeln!(md, "\n## Distributions\n");
    for m in &metrics {
        if m.values.iter().any(Option::is_some) {
            let _ = writeln!(md, "![{}](sweep-{}.png)", m.name, file_name(&m.name));
        }
    }
    // The main metrics against each axis.
    let main: Vec<&Column> = metrics
        .iter()
        .filter(|m| m.name == "improvement_peak_pct" || m.name.ends_with(".peak_mm"))
        .filter(|m| m.values.iter().any(Option::is_some))
        .collect();
    if !axes.is_empty() {
        let _ = writeln!(md, "\n## Against each axis\n");
        for m in &main {
            let png = dir.join(format!("sweep-{}-vs-axes.png", file_name(&m.name)));
            axes_figure(&png, m, &axes)?;
            let _ = writeln!(md, "![{} against the axes](sweep-{}-vs-axes.png)", m.name, file_name(&m.name));
        }
    }
    worst(&mut md, &manifest, dir, rows, index_at, &metrics);
    if !refused.is_empty() {
        let _ = writeln!(md, "\n## Refused\n");
        for r in refused.iter().take(50) {
            let _ = writeln!(md, "- trial {}: {}", r[index_at], refused_at.and_then(|i| r.get(i)).map_or("", |s| s));
        }
        if refused.len() > 50 {
            let _ = writeln!(md, "- … and {} more (the `refused` column of results.csv)", refused.len() - 50);
        }
    }
    let out = dir.join("report.md");
    std::fs::write(&out, md).map_err(|e| format!("{}: {e}", out.display()))?;
    Ok(out)
}

/// The worst trials: the lowest Dahl improvement when the sweep has both loops,
/// else the largest peak e_c of the first controller.
fn worst(md: &mut String, m: &Manifest, dir: &Path, rows: &[Vec<String>], index_at: usize, metrics: &[Column]) {
    let (key, lowest) = match metrics.iter().find(|c| c.name == "improvement_peak_pct") {
        Some(c) => (c, true),
        None => match metrics.iter().find(|c| c.name.ends_with(".peak_mm")) {
            Some(c) => (c, false),
            None => return,
        },
    };
    let mut order: Vec<(usize, f64)> =
        key.values.iter().enumerate().filter_map(|(i, v)| v.filter(|x| x.is_finite()).map(|x| (i, x))).collect();
    order.sort_by(|a, b| if lowest { a.1.total_cmp(&b.1) } else { b.1.total_cmp(&a.1) });
    let _ =
        writeln!(md, "\n## Worst trials (by `{}`, {} first)\n", key.name, if lowest { "lowest" } else { "highest" });
    let peaks: Vec<&Column> = metrics.iter().filter(|c| c.name.ends_with(".peak_mm")).collect();
    let heads: Vec<String> = peaks.iter().map(|c| format!("`{}`", c.name)).collect();
    let _ = writeln!(md, "| index | `{}` | {} | re-run |", key.name, heads.join(" | "));
    let _ = writeln!(md, "|---|---|{}---|", "---|".repeat(peaks.len()));
    for (i, x) in order.iter().take(WORST) {
        let index = rows[*i].get(index_at).cloned().unwrap_or_default();
        let cells: Vec<String> =
            peaks.iter().map(|c| c.values[*i].map_or("–".to_string(), |v| format!("{v:.3}"))).collect();
        let cmd = format!(
            "gateway sweep {} --only {index} --keep-logs --out {}",
            m.spec,
            dir.join(format!("only-{index}")).display()
        );
        let _ = writeln!(md, "| {index} | {x:.3} | {} | `{cmd}` |", cells.join(" | "));
    }
}

/// A histogram (left) and the ECDF (right) of one metric.
fn distribution_figure(path: &Path, name: &str, sorted: &[f64]) -> Result<(), String> {
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let (left, right) = root.split_horizontally(SIZE.0 / 2);
    let (lo, hi) = (sorted[0], sorted[sorted.len() - 1]);
    let (lo, hi) = if hi > lo { (lo, hi) } else { (lo - 0.5, hi + 0.5) };
    let bins = (sorted.len() as f64).sqrt().ceil().clamp(5.0, 40.0) as usize;
    let width = (hi - lo) / bins as f64;
    let mut counts = vec![0usize; bins];
    for x in sorted {
        counts[(((x - lo) / width) as usize).min(bins - 1)] += 1;
    }
    let top = counts.iter().copied().max().unwrap_or(1) as f64 * 1.08;
    let mut chart = ChartBuilder::on(&left)
        .caption(format!("{name}: histogram ({} trials)", sorted.len()), ("sans-serif", 17))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(lo..hi, 0.0..top)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(name)
        .y_desc("trials")
        .light_line_style(TRANSPARENT)
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(err)?;
    chart
        .draw_series(counts.iter().enumerate().map(|(i, &c)| {
            let x0 = lo + i as f64 * width;
            Rectangle::new([(x0, 0.0), (x0 + width, c as f64)], BLUE.mix(0.7).filled())
        }))
        .map_err(err)?;
    let mut chart = ChartBuilder::on(&right)
        .caption(format!("{name}: ECDF"), ("sans-serif", 17))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(lo..hi, 0.0..1.0)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(name)
        .y_desc("share of trials ≤ x")
        .light_line_style(TRANSPARENT)
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(err)?;
    let n = sorted.len() as f64;
    let mut steps = Vec::with_capacity(2 * sorted.len());
    for (i, x) in sorted.iter().enumerate() {
        steps.push((*x, i as f64 / n));
        steps.push((*x, (i + 1) as f64 / n));
    }
    chart.draw_series(LineSeries::new(steps, BLUE.stroke_width(2))).map_err(err)?;
    root.present().map_err(err)
}

/// One panel per axis column: the metric of each trial against the axis's value.
fn axes_figure(path: &Path, metric: &Column, axes: &[Column]) -> Result<(), String> {
    let cols = axes.len().min(3);
    let rows_n = axes.len().div_ceil(cols);
    let size = (SIZE.0, 300 * rows_n as u32);
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let areas = root.split_evenly((rows_n, cols));
    let range = |v: &mut dyn Iterator<Item = f64>| {
        let (lo, hi) =
            v.filter(|x| x.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
        if !lo.is_finite() {
            (0.0, 1.0)
        } else if hi > lo {
            let pad = (hi - lo) * 0.05;
            (lo - pad, hi + pad)
        } else {
            (lo - 0.5, hi + 0.5)
        }
    };
    let (y0, y1) = range(&mut metric.values.iter().flatten().copied());
    for (axis, area) in axes.iter().zip(areas.iter()) {
        let points: Vec<(f64, f64)> = axis
            .values
            .iter()
            .zip(&metric.values)
            .filter_map(|(x, y)| Some(((*x)?, (*y)?)))
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        let (x0, x1) = range(&mut points.iter().map(|p| p.0));
        let mut chart = ChartBuilder::on(area)
            .margin(8)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(axis.name.as_str())
            .y_desc(metric.name.as_str())
            .light_line_style(TRANSPARENT)
            .label_style(("sans-serif", 11))
            .axis_desc_style(("sans-serif", 12))
            .draw()
            .map_err(err)?;
        chart.draw_series(points.iter().map(|p| Circle::new(*p, 2, BLUE.mix(0.6).filled()))).map_err(err)?;
    }
    root.present().map_err(err)
}
