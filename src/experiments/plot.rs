//! SVG figures with plotters (SVG backend only): the experiments' figures and daemon telemetry recordings.

use std::path::Path;

use plotters::coord::ranged1d::ValueFormatter;
use plotters::prelude::*;

use super::harness::ExperimentError;
use super::report::{Figure, Panel, Series};

const COLORS: [RGBColor; 6] = [
    RGBColor(0, 0, 0),
    RGBColor(214, 39, 40),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
];

fn plot_err<E: std::fmt::Display>(e: E) -> ExperimentError {
    ExperimentError::Plot(e.to_string())
}

fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        return (lo - 1.0, hi + 1.0);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

/// Most points drawn per series; longer series are decimated by a fixed stride (the figures are for reading,
/// the numbers come from the full-rate data).
const MAX_POINTS: usize = 2000;

fn decimated(points: &[(f64, f64)]) -> impl Iterator<Item = (f64, f64)> + '_ {
    points
        .iter()
        .copied()
        .step_by(points.len().div_ceil(MAX_POINTS).max(1))
}

/// One panel's mesh, lines (the points `keep` accepts, `width` px) and legend on a built chart.
fn draw_panel<'a, DB, X, Y>(
    mut chart: ChartContext<'a, DB, Cartesian2d<X, Y>>,
    fig: &Figure,
    panel: &Panel,
    keep: fn(&(f64, f64)) -> bool,
    width: u32,
) -> Result<(), ExperimentError>
where
    DB: DrawingBackend + 'a,
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .x_desc(&fig.x_label)
        .y_desc(&panel.y_label)
        .draw()
        .map_err(plot_err)?;
    for (i, s) in panel.series.iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        chart
            .draw_series(LineSeries::new(
                decimated(&s.points).filter(keep),
                c.stroke_width(width),
            ))
            .map_err(plot_err)?
            .label(s.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .draw()
        .map_err(plot_err)?;
    Ok(())
}

/// Draw `fig` (stacked panels sharing x) into an SVG file.
pub fn write_svg(fig: &Figure, path: &Path) -> Result<(), ExperimentError> {
    let n = fig.panels.len().max(1);
    let root = SVGBackend::new(path, (900, 300 * n as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let root = root
        .titled(&fig.title, ("sans-serif", 20))
        .map_err(plot_err)?;
    let areas = root.split_evenly((n, 1));
    let all_x = fig
        .panels
        .iter()
        .flat_map(|p| p.series.iter().flat_map(|s| s.points.iter().map(|q| q.0)));
    let (x0, x1) = range(all_x);
    for (panel, area) in fig.panels.iter().zip(areas.iter()) {
        let (y0, y1) = range(
            panel
                .series
                .iter()
                .flat_map(|s| s.points.iter().map(|q| q.1)),
        );
        let mut b = ChartBuilder::on(area);
        b.margin(10).x_label_area_size(35).y_label_area_size(60);
        if fig.log_x {
            let lo = x0.max(1e-6);
            let chart = b
                .build_cartesian_2d((lo..x1).log_scale(), y0..y1)
                .map_err(plot_err)?;
            // A log axis has no place for x ≤ 0.
            draw_panel(chart, fig, panel, |p| p.0 > 0.0, 2)?;
        } else {
            let chart = b.build_cartesian_2d(x0..x1, y0..y1).map_err(plot_err)?;
            draw_panel(chart, fig, panel, |_| true, 1)?;
        }
    }
    root.present().map_err(plot_err)?;
    Ok(())
}

/// Columns `sea-sim plot` needs from a daemon telemetry CSV (others are ignored).
pub const TELEMETRY_COLUMNS: [&str; 5] = ["t_s", "ref_n", "force_n", "cmd_nm", "alpha_hat"];

/// Parse a telemetry CSV (header names, any column order) into the figure: reference vs force, command, α̂.
pub fn telemetry_figure(csv: &str, title: &str) -> Result<Figure, ExperimentError> {
    let mut lines = csv
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines.next().ok_or(ExperimentError::Csv {
        line: 1,
        reason: "empty file",
    })?;
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let mut idx = [0usize; 5];
    for (slot, want) in idx.iter_mut().zip(TELEMETRY_COLUMNS) {
        *slot = names
            .iter()
            .position(|n| *n == want)
            .ok_or(ExperimentError::Csv {
                line: 1,
                reason: "missing column (need t_s, ref_n, force_n, cmd_nm, alpha_hat)",
            })?;
    }
    let mut cols: [Vec<(f64, f64)>; 4] = Default::default();
    for (no, line) in lines {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let mut v = [0.0f64; 5];
        for (out, &i) in v.iter_mut().zip(&idx) {
            *out =
                fields
                    .get(i)
                    .and_then(|s| s.parse::<f64>().ok())
                    .ok_or(ExperimentError::Csv {
                        line: no + 1,
                        reason: "missing or non-numeric field",
                    })?;
        }
        for (c, val) in cols.iter_mut().zip(&v[1..]) {
            c.push((v[0], *val));
        }
    }
    let [r, f, u, a] = cols;
    let series = |label: &str, points| Series {
        label: label.to_string(),
        points,
    };
    Ok(Figure {
        name: "telemetry".into(),
        title: title.to_string(),
        x_label: "t (s)".into(),
        log_x: false,
        panels: vec![
            Panel {
                y_label: "force (N)".into(),
                series: vec![series("reference", r), series("force", f)],
            },
            Panel {
                y_label: "command (Nm)".into(),
                series: vec![series("cmd", u)],
            },
            Panel {
                y_label: "alpha_hat".into(),
                series: vec![series("alpha_hat", a)],
            },
        ],
    })
}

/// Read a telemetry CSV and write its figure as SVG.
pub fn plot_telemetry_csv(input: &Path, output: &Path) -> Result<(), ExperimentError> {
    let text = std::fs::read_to_string(input)?;
    let fig = telemetry_figure(&text, &input.display().to_string())?;
    write_svg(&fig, output)
}
