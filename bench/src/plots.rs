//! SVG figures (plotters).

use std::path::Path;

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::control::ControlReport;
use crate::BenchError;

fn perr<E: std::fmt::Display>(e: E) -> BenchError {
    BenchError::Plot(e.to_string())
}

fn span(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    });
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    let pad = 0.05 * (hi - lo).max(1e-9);
    (lo - pad, hi + pad)
}

/// Parity plot: out-of-fold predicted `x[k+1]` against the FE value, both models \[deg\].
pub fn parity(path: &Path, oof: &[[f64; 3]]) -> Result<(), BenchError> {
    let pts: Vec<[f64; 3]> = oof.iter().map(|r| r.map(f64::to_degrees)).collect();
    let (lo, hi) = span(pts.iter().flat_map(|r| r.iter().copied()));
    let root = SVGBackend::new(path, (720, 680)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let mut ch = ChartBuilder::on(&root)
        .caption(
            "Parity: out-of-fold prediction of x[k+1] (5-fold)",
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(lo..hi, lo..hi)
        .map_err(perr)?;
    ch.configure_mesh()
        .x_desc("FE x[k+1] [deg]")
        .y_desc("predicted x[k+1] [deg]")
        .draw()
        .map_err(perr)?;
    ch.draw_series(LineSeries::new([(lo, lo), (hi, hi)], BLACK.mix(0.6)))
        .map_err(perr)?;
    ch.draw_series(
        pts.iter()
            .map(|r| Circle::new((r[0], r[1]), 3, RED.mix(0.7).filled())),
    )
    .map_err(perr)?
    .label("Gardiner")
    .legend(|(x, y)| Circle::new((x, y), 4, RED.filled()));
    ch.draw_series(
        pts.iter()
            .map(|r| TriangleMarker::new((r[0], r[2]), 4, BLUE.mix(0.7).filled())),
    )
    .map_err(perr)?
    .label("Gardiner + GP")
    .legend(|(x, y)| TriangleMarker::new((x, y), 5, BLUE.filled()));
    ch.configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .draw()
        .map_err(perr)?;
    root.present().map_err(perr)
}

/// A field sampled on a grid: `values[i][j]` at `(xs[i], us[j])`.
pub struct Field<'a> {
    /// Title.
    pub title: &'a str,
    /// Grid in x \[deg\].
    pub xs: &'a [f64],
    /// Grid in u \[deg\].
    pub us: &'a [f64],
    /// Values (deg).
    pub values: &'a [Vec<f64>],
}

/// Heat maps of the GP residual mean and standard deviation over `(x, u)` with the training
/// inputs overlaid.
pub fn residual_maps(
    path: &Path,
    fields: &[Field<'_>],
    data: &[(f64, f64)],
) -> Result<(), BenchError> {
    let root = SVGBackend::new(path, (640 * fields.len() as u32, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let panels = root.split_evenly((1, fields.len()));
    for (area, f) in panels.iter().zip(fields) {
        let (x0, x1) = (f.xs[0], *f.xs.last().unwrap_or(&1.0));
        let (u0, u1) = (f.us[0], *f.us.last().unwrap_or(&1.0));
        let (vlo, vhi) = f
            .values
            .iter()
            .flatten()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(*v), b.max(*v))
            });
        let vhi = vhi.max(vlo + 1e-12);
        // The map on the left, its colour bar on the right.
        let (map_area, bar_area) = area.split_horizontally(area.dim_in_pixel().0 - 110);
        let mut ch = ChartBuilder::on(&map_area)
            .caption(format!("{} [deg]", f.title), ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(x0..x1, u0..u1)
            .map_err(perr)?;
        ch.configure_mesh()
            .disable_mesh()
            .x_desc("x[k] [deg]")
            .y_desc("u[k] [deg]")
            .draw()
            .map_err(perr)?;
        let dx = (x1 - x0) / (f.xs.len().max(2) - 1) as f64;
        let du = (u1 - u0) / (f.us.len().max(2) - 1) as f64;
        let mut cells = Vec::new();
        for (i, &x) in f.xs.iter().enumerate() {
            for (j, &u) in f.us.iter().enumerate() {
                let c = ViridisRGB.get_color_normalized(f.values[i][j], vlo, vhi);
                cells.push(Rectangle::new(
                    [(x - 0.5 * dx, u - 0.5 * du), (x + 0.5 * dx, u + 0.5 * du)],
                    c.filled(),
                ));
            }
        }
        ch.draw_series(cells).map_err(perr)?;
        ch.draw_series(
            data.iter()
                .map(|&(x, u)| Circle::new((x, u), 2, WHITE.filled())),
        )
        .map_err(perr)?
        .label("training inputs (x[k], u[k])")
        .legend(|(x, y)| Circle::new((x, y), 3, BLACK.filled()));
        ch.configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(perr)?;
        let mut bar = ChartBuilder::on(&bar_area)
            .margin_top(36)
            .margin_bottom(50)
            .margin_right(10)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..1.0, vlo..vhi)
            .map_err(perr)?;
        bar.configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_desc("deg")
            .y_label_formatter(&|v| format!("{v:.3}"))
            .draw()
            .map_err(perr)?;
        let steps = 64;
        bar.draw_series((0..steps).map(|k| {
            let a = vlo + (vhi - vlo) * k as f64 / steps as f64;
            let b = vlo + (vhi - vlo) * (k + 1) as f64 / steps as f64;
            Rectangle::new(
                [(0.0, a), (1.0, b)],
                ViridisRGB
                    .get_color_normalized(0.5 * (a + b), vlo, vhi)
                    .filled(),
            )
        }))
        .map_err(perr)?;
    }
    root.present().map_err(perr)
}

/// A tick label only at whole numbers (bends).
fn integer_tick(x: &f64) -> String {
    if (x - x.round()).abs() < 1e-6 {
        format!("{}", x.round())
    } else {
        String::new()
    }
}

/// The name of category `x` (an axis of whole-numbered categories), blank between them.
fn category_tick(labels: &[String], x: f64) -> String {
    let i = x.round();
    if (x - i).abs() < 1e-6 && i >= 0.0 {
        labels.get(i as usize).cloned().unwrap_or_default()
    } else {
        String::new()
    }
}

/// Series colours (matplotlib's tab10), cycled.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Noise-free trajectories (`inputs = false`: angle after each bend, with the target band) or
/// inputs per bend (`inputs = true`) of every configuration.
pub fn episodes(path: &Path, rep: &ControlReport, inputs: bool) -> Result<(), BenchError> {
    let s = &rep.settings;
    let series: Vec<(String, Vec<(f64, f64)>)> = rep
        .results
        .iter()
        .map(|r| {
            let label = format!("{} {} Q/R={}", r.model, r.tail, r.q_over_r);
            let v: Vec<(f64, f64)> = if inputs {
                r.episode
                    .inputs
                    .iter()
                    .enumerate()
                    .map(|(k, u)| ((k + 1) as f64, u.to_degrees()))
                    .collect()
            } else {
                r.episode
                    .states
                    .iter()
                    .enumerate()
                    .map(|(k, x)| (k as f64, x.to_degrees()))
                    .collect()
            };
            // Configurations that take the same path would hide each other: each is shifted
            // sideways by a few hundredths of a bend.
            let n = rep.results.len().max(1) as f64;
            let i = rep
                .results
                .iter()
                .position(|q| std::ptr::eq(q, r))
                .unwrap_or(0) as f64;
            let dx = 0.05 * (i - 0.5 * (n - 1.0));
            let v = v.into_iter().map(|(k, y)| (k + dx, y)).collect();
            (label, v)
        })
        .collect();
    let (ylo, yhi) = span(
        series
            .iter()
            .flat_map(|(_, v)| v.iter().map(|p| p.1))
            .chain([0.0, s.target_deg + s.tolerance_deg]),
    );
    let root = SVGBackend::new(path, (820, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let title = if inputs {
        "Bending inputs u[k] (noise-free closed loops on the FE plant)"
    } else {
        "Angle after each bend (noise-free closed loops on the FE plant)"
    };
    let mut ch = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(-0.2..(s.max_bends as f64 + 0.2), ylo..yhi)
        .map_err(perr)?;
    ch.configure_mesh()
        .x_labels(s.max_bends + 1)
        .x_label_formatter(&integer_tick)
        .x_desc("bend (series shifted sideways to stay visible)")
        .y_desc(if inputs { "u [deg]" } else { "x [deg]" })
        .draw()
        .map_err(perr)?;
    if !inputs {
        let (a, b) = (
            s.target_deg - s.tolerance_deg,
            s.target_deg + s.tolerance_deg,
        );
        ch.draw_series([Rectangle::new(
            [(-0.2, a), (s.max_bends as f64 + 0.2, b)],
            GREEN.mix(0.15).filled(),
        )])
        .map_err(perr)?
        .label(format!("target {} ± {} deg", s.target_deg, s.tolerance_deg))
        .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 18, y + 5)], GREEN.mix(0.3).filled()));
    }
    for (i, (label, v)) in series.iter().enumerate() {
        let c = PALETTE[i % PALETTE.len()];
        ch.draw_series(LineSeries::new(v.iter().copied(), c.stroke_width(2)))
            .map_err(perr)?
            .label(label.clone())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], c.stroke_width(2)));
        ch.draw_series(v.iter().map(|&p| Circle::new(p, 3, c.filled())))
            .map_err(perr)?;
    }
    ch.configure_series_labels()
        .position(if inputs {
            SeriesLabelPosition::UpperRight
        } else {
            SeriesLabelPosition::LowerRight
        })
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .draw()
        .map_err(perr)?;
    root.present().map_err(perr)
}

/// What a controller x batch heatmap shows of each pooled cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// The fraction of runs whose true angle ever passed the band.
    Overbent,
    /// The fraction of runs whose true final angle lies in the band.
    Success,
}

/// A controller x batch heatmap of `what` (core start and noise, targets up to the
/// interpolation limit pooled): each cell coloured by the fraction and labelled with it and
/// its Wilson 95 % interval; the colour scale beside the grid, off the data.
pub fn outcome_heatmap(
    path: &Path,
    e: &crate::eval::EvalReport,
    what: Outcome,
) -> Result<(), BenchError> {
    let (batches, pooled) = e.pool(|c| e.is_core(c), |c| c.batch.clone());
    let ctls = e.controllers();
    let (nb, nc) = (batches.len().max(1), ctls.len().max(1));
    let (cell_w, cell_h) = (92u32, 34u32);
    let (left, top, bottom, bar_w) = (190u32, 56u32, 70u32, 130u32);
    let w = (left + cell_w * nb as u32 + bar_w).max(760);
    let h = top + cell_h * nc as u32 + bottom;
    let root = SVGBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let (head, body) = root.split_vertically(top);
    let (grid, scale) = body.split_horizontally(w - bar_w);
    let (name, hue): (&str, fn(f64) -> RGBColor) = match what {
        // White to red, and white to green: the darker, the more runs.
        Outcome::Overbent => ("P(overbent)", |f| {
            RGBColor(
                255 - (41.0 * f) as u8,
                255 - (216.0 * f) as u8,
                255 - (215.0 * f) as u8,
            )
        }),
        Outcome::Success => ("P(success)", |f| {
            RGBColor(
                255 - (225.0 * f) as u8,
                255 - (135.0 * f) as u8,
                255 - (215.0 * f) as u8,
            )
        }),
    };
    head.draw_text(
        &format!("{name} per controller and plant batch"),
        &("sans-serif", 17).into_font().color(&BLACK),
        (12, 8),
    )
    .map_err(perr)?;
    head.draw_text(
        &format!(
            "start {}, noise {} deg, targets <= {} deg pooled; each cell: the fraction of runs and its Wilson 95 % interval [%]",
            e.core_start,
            e.core_noise_deg,
            crate::eval::INTERPOLATION_LIMIT_DEG
        ),
        &("sans-serif", 12).into_font().color(&BLACK),
        (12, 32),
    )
    .map_err(perr)?;
    let mut ch = ChartBuilder::on(&grid)
        .margin(8)
        .x_label_area_size(bottom - 20)
        .y_label_area_size(left - 10)
        .build_cartesian_2d(-0.5..(nb as f64 - 0.5), (nc as f64 - 0.5)..-0.5)
        .map_err(perr)?;
    let (bl, cl) = (batches.clone(), ctls.clone());
    ch.configure_mesh()
        .disable_mesh()
        .x_labels(nb)
        .y_labels(nc)
        .x_label_formatter(&|x| category_tick(&bl, *x))
        .y_label_formatter(&|y| category_tick(&cl, *y))
        .x_desc("plant batch")
        .draw()
        .map_err(perr)?;
    let centre = Pos::new(HPos::Center, VPos::Center);
    for (ci, c) in ctls.iter().enumerate() {
        for (bi, b) in batches.iter().enumerate() {
            let Some(p) = pooled.get(&(c.clone(), b.clone())) else {
                continue;
            };
            let k = match what {
                Outcome::Overbent => p.overbent,
                Outcome::Success => p.success,
            };
            let f = k as f64 / p.runs.max(1) as f64;
            let [lo, hi] = crate::eval::wilson95(k, p.runs);
            let (x, y) = (bi as f64, ci as f64);
            ch.draw_series(std::iter::once(Rectangle::new(
                [(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)],
                hue(f).filled(),
            )))
            .map_err(perr)?;
            let ink = if f > 0.6 { WHITE } else { BLACK };
            let big = ("sans-serif", 12).into_font().color(&ink).pos(centre);
            let small = ("sans-serif", 9).into_font().color(&ink).pos(centre);
            ch.draw_series([
                Text::new(format!("{:.0} %", 100.0 * f), (x, y - 0.17), big),
                Text::new(
                    format!("{:.0}-{:.0}", 100.0 * lo, 100.0 * hi),
                    (x, y + 0.22),
                    small,
                ),
            ])
            .map_err(perr)?;
        }
    }
    // The colour scale, in its own area right of the grid.
    let mut sc = ChartBuilder::on(&scale)
        .caption(name, ("sans-serif", 12))
        .margin_top(8)
        .margin_bottom(bottom as i32 - 10)
        .margin_right(50)
        .y_label_area_size(48)
        .build_cartesian_2d(0.0..1.0, 0.0..1.0)
        .map_err(perr)?;
    sc.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(6)
        .y_label_style(("sans-serif", 11))
        .y_label_formatter(&|v| format!("{:.0} %", 100.0 * v))
        .draw()
        .map_err(perr)?;
    sc.draw_series((0..50).map(|i| {
        let (a, b) = (i as f64 / 50.0, (i + 1) as f64 / 50.0);
        Rectangle::new([(0.0, a), (1.0, b)], hue(0.5 * (a + b)).filled())
    }))
    .map_err(perr)?;
    root.present().map_err(perr)
}

/// How runs end, per controller (every cell pooled): the fraction that succeeded in 1, 2, ...
/// bends, that overbent, and that ended short or failed.
pub fn bends_distribution(path: &Path, e: &crate::eval::EvalReport) -> Result<(), BenchError> {
    let ctls = e.controllers();
    let max_b = e
        .runs
        .iter()
        .flatten()
        .map(|r| r.bends())
        .max()
        .unwrap_or(1)
        .max(1);
    // Per controller: [success in k bends for k = 0..=max_b, overbent, short or failed].
    let mut counts = vec![vec![0usize; max_b + 3]; ctls.len()];
    for (c, runs) in e.cells.iter().zip(&e.runs) {
        let Some(ci) = ctls.iter().position(|x| *x == c.controller) else {
            continue;
        };
        for r in runs {
            let slot = if r.success && !r.overbent {
                r.bends()
            } else if r.overbent {
                max_b + 1
            } else {
                max_b + 2
            };
            counts[ci][slot] += 1;
        }
    }
    let n = ctls.len().max(1);
    let (w, legend_w) = (1180u32, 200u32);
    let root = SVGBackend::new(path, (w, 120 + 38 * n as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    // The legend in its own area right of the bars, off the data.
    let (plot, legend) = root.split_horizontally(w - legend_w);
    let labels = ctls.clone();
    let mut ch = ChartBuilder::on(&plot)
        .caption(
            "How runs end: success after k bends, overbent, short or failed (all cells)",
            ("sans-serif", 17),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(170)
        .build_cartesian_2d(0.0..1.0, -0.5..(n as f64 - 0.5))
        .map_err(perr)?;
    ch.configure_mesh()
        .disable_y_mesh()
        .y_labels(n)
        .y_label_formatter(&|y| category_tick(&labels, *y))
        .x_desc("fraction of runs")
        .draw()
        .map_err(perr)?;
    let colour = |slot: usize| -> RGBColor {
        if slot == max_b + 1 {
            RGBColor(214, 39, 40)
        } else if slot == max_b + 2 {
            RGBColor(170, 170, 170)
        } else {
            // Success: darker green for fewer bends.
            let t = slot as f64 / max_b as f64;
            RGBColor(
                (30.0 + 170.0 * t) as u8,
                (120.0 + 100.0 * t) as u8,
                (40.0 + 150.0 * t) as u8,
            )
        }
    };
    let mut keys: Vec<(String, RGBColor)> = Vec::new();
    for slot in 0..max_b + 3 {
        let col = colour(slot);
        let label = if slot == max_b + 1 {
            "overbent".to_string()
        } else if slot == max_b + 2 {
            "short / stalled / plant failed".to_string()
        } else {
            format!("success in {slot} bends")
        };
        let bars: Vec<Rectangle<(f64, f64)>> = counts
            .iter()
            .enumerate()
            .filter_map(|(ci, row)| {
                let tot = row.iter().sum::<usize>().max(1) as f64;
                let left = row[..slot].iter().sum::<usize>() as f64 / tot;
                let right = left + row[slot] as f64 / tot;
                (row[slot] > 0).then(|| {
                    Rectangle::new(
                        [(left, ci as f64 - 0.35), (right, ci as f64 + 0.35)],
                        col.filled(),
                    )
                })
            })
            .collect();
        if bars.is_empty() {
            continue;
        }
        ch.draw_series(bars).map_err(perr)?;
        keys.push((label, col));
    }
    for (i, (label, col)) in keys.iter().enumerate() {
        let y = 50 + 22 * i as i32;
        legend
            .draw(&Rectangle::new([(8, y - 6), (24, y + 6)], col.filled()))
            .map_err(perr)?;
        legend
            .draw_text(
                label,
                &("sans-serif", 12).into_font().color(&BLACK),
                (30, y - 6),
            )
            .map_err(perr)?;
    }
    root.present().map_err(perr)
}

/// The paper's Fig. 7: the FE data's angle change `x[k+1] - x[k]` against the input `u[k]`
/// (first bends of a flat webbing and re-bends apart), with Gardiner's curve for a virgin
/// strip, `u - g(u)` with `g(a) = 4 c^3 / a^2 + a - 3 c` past `2c` (odd in `u`).
pub fn increments(path: &Path, rows: &[datagen::Triplet], c: f64) -> Result<(), BenchError> {
    let pts: Vec<(f64, f64, bool)> = rows
        .iter()
        .map(|t| {
            (
                t.u_k.to_degrees(),
                (t.x_next - t.x_k).to_degrees(),
                t.step == 0 && t.x_k == 0.0,
            )
        })
        .collect();
    let (ulo, uhi) = span(pts.iter().map(|p| p.0).chain([0.0]));
    let (ylo, yhi) = span(pts.iter().map(|p| p.1).chain([0.0]));
    let root = SVGBackend::new(path, (760, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let mut ch = ChartBuilder::on(&root)
        .caption(
            format!(
                "Angle change per bend: FE data and Gardiner (c = {:.3} deg)",
                c.to_degrees()
            ),
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(ulo..uhi, ylo..yhi)
        .map_err(perr)?;
    ch.configure_mesh()
        .x_desc("u[k] [deg]")
        .y_desc("x[k+1] - x[k] [deg]")
        .draw()
        .map_err(perr)?;
    let curve: Vec<(f64, f64)> = (0..=400)
        .map(|i| {
            let u = ulo + (uhi - ulo) * i as f64 / 400.0;
            let a = u.to_radians();
            (u, (a - mpc::model::gardiner(a, c)).to_degrees())
        })
        .collect();
    ch.draw_series(LineSeries::new(curve, BLACK.stroke_width(2)))
        .map_err(perr)?
        .label("Gardiner, virgin strip: u - g(u)")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 18, y)], BLACK.stroke_width(2)));
    ch.draw_series(
        pts.iter()
            .filter(|p| p.2)
            .map(|p| Circle::new((p.0, p.1), 3, RED.mix(0.8).filled())),
    )
    .map_err(perr)?
    .label("FE, first bend of a flat webbing")
    .legend(|(x, y)| Circle::new((x, y), 4, RED.filled()));
    ch.draw_series(
        pts.iter()
            .filter(|p| !p.2)
            .map(|p| TriangleMarker::new((p.0, p.1), 3, BLUE.mix(0.6).filled())),
    )
    .map_err(perr)?
    .label("FE, re-bend of a bent webbing")
    .legend(|(x, y)| TriangleMarker::new((x, y), 4, BLUE.filled()));
    ch.configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .draw()
        .map_err(perr)?;
    root.present().map_err(perr)
}

/// The paper's Fig. 11: the noisy closed loops of one configuration, each run's measured
/// angle per bend (thin), and per bend the mean true angle over the runs that got there with
/// error bars of one standard deviation, with the target band.
pub fn noisy_runs(
    path: &Path,
    title: &str,
    runs: &[mpc::Episode],
    target_deg: f64,
    tolerance_deg: f64,
) -> Result<(), BenchError> {
    let kmax = runs.iter().map(|e| e.states.len()).max().unwrap_or(1);
    let (ylo, yhi) = span(
        runs.iter()
            .flat_map(|e| e.measured.iter().map(|x| x.to_degrees()))
            .chain([0.0, target_deg + tolerance_deg]),
    );
    let root = SVGBackend::new(path, (760, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let mut ch = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(-0.3..(kmax as f64 - 0.7).max(1.3), ylo..yhi)
        .map_err(perr)?;
    ch.configure_mesh()
        .x_labels(kmax.max(2))
        .x_label_formatter(&integer_tick)
        .x_desc("bend")
        .y_desc("x [deg]")
        .draw()
        .map_err(perr)?;
    let x_hi = (kmax as f64 - 0.7).max(1.3);
    ch.draw_series([Rectangle::new(
        [
            (-0.3, target_deg - tolerance_deg),
            (x_hi, target_deg + tolerance_deg),
        ],
        GREEN.mix(0.15).filled(),
    )])
    .map_err(perr)?
    .label(format!("target {target_deg} ± {tolerance_deg} deg"))
    .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], GREEN.mix(0.3).filled()));
    for (i, e) in runs.iter().enumerate() {
        let s = ch
            .draw_series(LineSeries::new(
                e.measured
                    .iter()
                    .enumerate()
                    .map(|(k, x)| (k as f64, x.to_degrees())),
                BLUE.mix(0.35),
            ))
            .map_err(perr)?;
        if i == 0 {
            s.label("measured, each run")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 18, y)], BLUE.mix(0.5)));
        }
    }
    let bars: Vec<(f64, f64, f64, f64)> = (0..kmax)
        .filter_map(|k| {
            let v: Vec<f64> = runs
                .iter()
                .filter_map(|e| e.states.get(k).map(|x| x.to_degrees()))
                .collect();
            if v.is_empty() {
                return None;
            }
            let m = v.iter().sum::<f64>() / v.len() as f64;
            let sd = if v.len() > 1 {
                (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
            } else {
                0.0
            };
            Some((k as f64, m - sd, m, m + sd))
        })
        .collect();
    ch.draw_series(
        bars.iter()
            .map(|&(k, lo, m, hi)| ErrorBar::new_vertical(k, lo, m, hi, BLACK.filled(), 10)),
    )
    .map_err(perr)?
    .label("true angle: mean ± sd over the runs")
    .legend(|(x, y)| PathElement::new([(x + 7, y - 6), (x + 7, y + 6)], BLACK.stroke_width(2)));
    ch.configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .draw()
        .map_err(perr)?;
    root.present().map_err(perr)
}

/// The plate study: left, the target curve with the flat plate before bending and the bent
/// plate of every strategy (plate 0); right, each eyelet's distance to the curve over every
/// plate (points) and its mean (line), per strategy.
pub fn plate(path: &Path, p: &plate::PlateReport) -> Result<(), BenchError> {
    let root = SVGBackend::new(path, (1300, 620)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let (left, right) = root.split_horizontally(660);
    // Geometry, equal scales: the flat plate lies along eyelet 0's heading.
    let heading = p.heading_deg.to_radians();
    let flat: Vec<(f64, f64)> = (0..p.eyelets)
        .map(|i| {
            let d = i as f64 * p.pitch_mm;
            (
                p.planned_mm[0][0] + d * heading.cos(),
                p.planned_mm[0][1] + d * heading.sin(),
            )
        })
        .collect();
    let all = p
        .curve_mm
        .iter()
        .map(|q| (q[0], q[1]))
        .chain(flat.iter().copied());
    let (xs, ys): (Vec<f64>, Vec<f64>) = all.unzip();
    let (x0, x1) = span(xs.into_iter());
    let (y0, y1) = span(ys.into_iter());
    let half = 0.5 * (x1 - x0).max(y1 - y0);
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let mut ch = ChartBuilder::on(&left)
        .caption(
            format!(
                "Plate on `{}` ({} eyelets, {})",
                p.curve, p.eyelets, p.controller
            ),
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(cx - half..cx + half, cy - half..cy + half)
        .map_err(perr)?;
    ch.configure_mesh()
        .x_desc("x [mm]")
        .y_desc("y [mm]")
        .draw()
        .map_err(perr)?;
    ch.draw_series(LineSeries::new(
        p.curve_mm.iter().map(|q| (q[0], q[1])),
        BLACK.stroke_width(2),
    ))
    .map_err(perr)?
    .label("target curve")
    .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLACK.stroke_width(2)));
    ch.draw_series(LineSeries::new(
        flat.iter().copied(),
        RGBColor(150, 150, 150),
    ))
    .map_err(perr)?
    .label("flat plate (before)")
    .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], RGBColor(150, 150, 150)));
    ch.draw_series(
        flat.iter()
            .map(|&q| Circle::new(q, 3, RGBColor(150, 150, 150).filled())),
    )
    .map_err(perr)?;
    let colours = [BLUE, RED, GREEN, MAGENTA, CYAN];
    for (k, s) in p.strategies.iter().enumerate() {
        let col = colours[k % colours.len()];
        let Some(r) = p
            .runs
            .iter()
            .find(|r| r.strategy == s.strategy && r.run == 0)
        else {
            continue;
        };
        ch.draw_series(LineSeries::new(
            r.centres_mm.iter().map(|q| (q[0], q[1])),
            col.mix(0.8),
        ))
        .map_err(perr)?
        .label(format!("after: {}", s.strategy))
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], col));
        ch.draw_series(
            r.centres_mm
                .iter()
                .map(|q| Circle::new((q[0], q[1]), 4, col.stroke_width(1))),
        )
        .map_err(perr)?;
    }
    ch.configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .draw()
        .map_err(perr)?;
    // Deviation per eyelet.
    let n = p.eyelets.saturating_sub(1).max(1);
    let dmax = p
        .runs
        .iter()
        .flat_map(|r| r.deviation_mm.iter().copied())
        .fold(p.tolerance_mm, f64::max);
    let mut ch = ChartBuilder::on(&right)
        .caption("Eyelet distance to the curve", ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.5..n as f64 + 0.5, 0.0..1.08 * dmax)
        .map_err(perr)?;
    ch.configure_mesh()
        .x_desc("eyelet")
        .y_desc("distance [mm]")
        .x_label_formatter(&integer_tick)
        .draw()
        .map_err(perr)?;
    ch.draw_series(LineSeries::new(
        [(0.5, p.tolerance_mm), (n as f64 + 0.5, p.tolerance_mm)],
        BLACK.mix(0.5),
    ))
    .map_err(perr)?
    .label(format!("tolerance {} mm", p.tolerance_mm))
    .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLACK.mix(0.5)));
    for (k, s) in p.strategies.iter().enumerate() {
        let col = colours[k % colours.len()];
        let mine: Vec<&plate::PlateRun> =
            p.runs.iter().filter(|r| r.strategy == s.strategy).collect();
        let dx = 0.12 * (k as f64 - 0.5 * (p.strategies.len() as f64 - 1.0));
        ch.draw_series(mine.iter().flat_map(|r| {
            r.deviation_mm
                .iter()
                .enumerate()
                .map(move |(i, &d)| Circle::new(((i + 1) as f64 + dx, d), 2, col.mix(0.4).filled()))
        }))
        .map_err(perr)?;
        let m = mine.len().max(1) as f64;
        ch.draw_series(LineSeries::new(
            (0..n).map(|i| {
                let mean = mine
                    .iter()
                    .map(|r| r.deviation_mm.get(i).copied().unwrap_or(0.0))
                    .sum::<f64>()
                    / m;
                ((i + 1) as f64 + dx, mean)
            }),
            col.stroke_width(2),
        ))
        .map_err(perr)?
        .label(s.strategy.clone())
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], col.stroke_width(2)));
    }
    ch.configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .draw()
        .map_err(perr)?;
    root.present().map_err(perr)
}
