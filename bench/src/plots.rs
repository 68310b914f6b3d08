//! SVG figures (plotters).

use std::path::Path;

use plotters::prelude::*;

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

/// Parity plot: out-of-fold predicted `x[k+1]` against the FE value, both models [deg].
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
    /// Grid in x [deg].
    pub xs: &'a [f64],
    /// Grid in u [deg].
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
    let root = SVGBackend::new(path, (560 * fields.len() as u32, 520)).into_drawing_area();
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
        let caption = format!(
            "{} [deg]: {:.3} (dark) .. {:.3} (yellow)",
            f.title, vlo, vhi
        );
        let mut ch = ChartBuilder::on(area)
            .caption(caption, ("sans-serif", 16))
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
                let c = ViridisRGB.get_color_normalized(f.values[i][j], vlo, vhi.max(vlo + 1e-12));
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
        .map_err(perr)?;
    }
    root.present().map_err(perr)
}

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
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
        .x_desc("bend")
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
        .map_err(perr)?;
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
