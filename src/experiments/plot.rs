//! SVG figures with plotters (SVG backend only): the experiments' figures and daemon telemetry recordings.

use std::path::Path;

use plotters::coord::Shift;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::harness::ExperimentError;
use super::report::{Figure, Hue, Panel, Series, Stroke};
use super::tracking::ALPHAS;
use crate::control::ControllerKind;

/// Okabe-Ito colours (distinguishable with colour-blindness, readable on white).
const BLUE: RGBColor = RGBColor(0, 114, 178);
const VERMILION: RGBColor = RGBColor(213, 94, 0);
const GREEN: RGBColor = RGBColor(0, 158, 115);
const PURPLE: RGBColor = RGBColor(204, 121, 167);
const ORANGE: RGBColor = RGBColor(230, 159, 0);
const SKY: RGBColor = RGBColor(86, 180, 233);
const PLAIN: [RGBColor; 6] = [BLUE, VERMILION, GREEN, PURPLE, SKY, ORANGE];
/// One colour per α of `ALPHAS`.
const ALPHA_COLORS: [RGBColor; 4] = [BLUE, GREEN, ORANGE, PURPLE];

/// The colour of a series: by controller or α, so it is the same in every panel and figure.
fn color(hue: Hue) -> RGBColor {
    match hue {
        Hue::Reference => BLACK,
        Hue::Controller(ControllerKind::PidFc) => PURPLE,
        Hue::Controller(ControllerKind::Dobc) => GREEN,
        Hue::Controller(ControllerKind::Leso) => BLUE,
        Hue::Controller(ControllerKind::Eeso) => VERMILION,
        Hue::Alpha(a) => ALPHAS
            .iter()
            .position(|x| *x == a)
            .map_or(PLAIN[a.log10().round().rem_euclid(6.0) as usize], |i| {
                ALPHA_COLORS[i]
            }),
        Hue::Plain(i) => PLAIN[i % PLAIN.len()],
    }
}

/// Marker size: shrinking along `ALPHAS`, so that measurements of several α which coincide show as rings.
fn marker_radius(hue: Hue) -> u32 {
    match hue {
        Hue::Alpha(a) => ALPHAS
            .iter()
            .position(|x| *x == a)
            .map_or(4, |i| 8 - 2 * i as u32),
        _ => 4,
    }
}

fn plot_err<E: std::fmt::Display>(e: E) -> ExperimentError {
    ExperimentError::Plot(e.to_string())
}

/// Smallest and largest finite value, or None.
fn extent(vals: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    vals.filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// The y range: the data with 5 % room either side.
fn padded(ext: Option<(f64, f64)>) -> (f64, f64) {
    match ext {
        None => (0.0, 1.0),
        Some((lo, hi)) if hi - lo < 1e-9 => (lo - 1.0, hi + 1.0),
        Some((lo, hi)) => {
            let pad = 0.05 * (hi - lo);
            (lo - pad, hi + pad)
        }
    }
}

/// A tick label with as many decimals as ticks over `span` need (no "40.0" on an axis 100 wide).
fn tick(v: f64, span: f64) -> String {
    let decimals = (-(span / 8.0).log10().floor()).clamp(0.0, 6.0) as usize;
    let s = format!("{v:.decimals$}");
    match s.strip_prefix('-') {
        // No "-0.0" for a tick that is zero up to rounding.
        Some(abs) if abs.trim_matches(['0', '.']).is_empty() => abs.to_string(),
        _ => s,
    }
}

/// A log-axis tick label to three significant digits ("0.2", "1", "20").
fn log_tick(v: f64) -> String {
    let mag = 10f64.powf(v.abs().log10().floor() - 2.0);
    format!("{}", (v / mag).round() * mag)
}

/// `steps` × 10^k inside [lo, hi]: the ticks of a log axis.
fn decade_points(lo: f64, hi: f64, steps: &[f64]) -> Vec<f64> {
    let (k0, k1) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    (k0..=k1)
        .flat_map(|k| steps.iter().map(move |m| m * 10f64.powi(k)))
        .filter(|v| *v >= lo * (1.0 - 1e-9) && *v <= hi * (1.0 + 1e-9))
        .collect()
}

/// Most points drawn per series; longer series are decimated by a fixed stride (the figures are for reading,
/// the numbers come from the full-rate data).
const MAX_POINTS: usize = 2000;

fn decimated(points: &[(f64, f64)]) -> impl Iterator<Item = (f64, f64)> + Clone + '_ {
    points
        .iter()
        .copied()
        .step_by(points.len().div_ceil(MAX_POINTS).max(1))
        .filter(|p| p.0.is_finite() && p.1.is_finite())
}

/// Pixel sizes of the layout.
const CELL_H: u32 = 290;
const TITLE_H: u32 = 40;
const LEGEND_W: u32 = 210;
const PLOTS_W: u32 = 900;
const FONT: &str = "sans-serif";

/// One legend entry: the same label, colour and stroke appear once per figure.
type Entry = (String, Hue, Stroke);

fn draw_series<X>(
    chart: &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<X, RangedCoordf64>>,
    s: &Series,
    log_x: bool,
) -> Result<(), ExperimentError>
where
    X: Ranged<ValueType = f64>,
{
    let c = color(s.hue);
    let pts = decimated(&s.points).filter(move |p| !log_x || p.0 > 0.0);
    match s.stroke {
        Stroke::Line => chart
            .draw_series(LineSeries::new(pts, c.stroke_width(2)))
            .map(|_| ()),
        Stroke::Thin => chart
            .draw_series(LineSeries::new(pts, c.stroke_width(1)))
            .map(|_| ()),
        Stroke::Dashed => chart
            .draw_series(DashedLineSeries::new(pts, 6, 4, c.stroke_width(2)))
            .map(|_| ()),
        Stroke::Markers => {
            chart
                .draw_series(DashedLineSeries::new(pts.clone(), 4, 4, c.stroke_width(1)))
                .map_err(plot_err)?;
            chart
                .draw_series(pts.map(|p| Circle::new(p, marker_radius(s.hue), c.filled())))
                .map(|_| ())
        }
    }
    .map_err(plot_err)
}

/// Axes, grid and the panel's series; the reference last, dashed on top of the others.
fn draw_panel<X>(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    panel: &Panel,
    x: X,
    (y0, y1): (f64, f64),
    x_label: &str,
    log_x: bool,
) -> Result<(), ExperimentError>
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let mut b = ChartBuilder::on(area);
    b.margin(8)
        .margin_right(16)
        .x_label_area_size(if x_label.is_empty() { 28 } else { 48 })
        .y_label_area_size(70);
    if !panel.title.is_empty() {
        b.caption(&panel.title, (FONT, 16));
    }
    let mut chart = b.build_cartesian_2d(x, y0..y1).map_err(plot_err)?;
    let span = y1 - y0;
    let x_span = chart.x_range().end - chart.x_range().start;
    let x_fmt = move |v: &f64| {
        if log_x {
            log_tick(*v)
        } else {
            tick(*v, x_span)
        }
    };
    let y_fmt = move |v: &f64| tick(*v, span);
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(&panel.y_label)
        .x_labels(if log_x { 14 } else { 12 })
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .axis_desc_style((FONT, 15))
        .label_style((FONT, 13))
        .bold_line_style(RGBColor(215, 215, 215))
        .light_line_style(RGBColor(242, 242, 242))
        .draw()
        .map_err(plot_err)?;
    let (refs, others): (Vec<&Series>, Vec<&Series>) =
        panel.series.iter().partition(|s| s.hue == Hue::Reference);
    for s in others.into_iter().chain(refs) {
        draw_series(&mut chart, s, log_x)?;
    }
    Ok(())
}

fn draw_legend(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    entries: &[Entry],
) -> Result<(), ExperimentError> {
    let font = (FONT, 14).into_font();
    for (i, (label, hue, stroke)) in entries.iter().enumerate() {
        let y = 30 + 24 * i as i32;
        let c = color(*hue);
        let glyph: Vec<(i32, i32)> = match stroke {
            Stroke::Line | Stroke::Thin => vec![(4, y), (34, y)],
            Stroke::Dashed => vec![(4, y), (14, y)],
            Stroke::Markers => vec![(4, y), (12, y)],
        };
        area.draw(&PathElement::new(glyph, c.stroke_width(2)))
            .map_err(plot_err)?;
        match stroke {
            Stroke::Line | Stroke::Thin => {}
            Stroke::Dashed => area
                .draw(&PathElement::new(vec![(24, y), (34, y)], c.stroke_width(2)))
                .map_err(plot_err)?,
            Stroke::Markers => {
                area.draw(&PathElement::new(vec![(26, y), (34, y)], c.stroke_width(1)))
                    .map_err(plot_err)?;
                area.draw(&Circle::new(
                    (19, y),
                    marker_radius(*hue).min(6),
                    c.filled(),
                ))
                .map_err(plot_err)?;
            }
        }
        area.draw(&Text::new(
            label.clone(),
            (42, y),
            TextStyle::from(font.clone()).pos(Pos::new(HPos::Left, VPos::Center)),
        ))
        .map_err(plot_err)?;
    }
    Ok(())
}

/// Draw `fig` into an SVG file: its panels on a grid sharing x (log or linear over the data's range), each
/// grid row sharing y, one legend at the right.
pub fn write_svg(fig: &Figure, path: &Path) -> Result<(), ExperimentError> {
    let cols = fig.columns.clamp(1, fig.panels.len().max(1));
    let rows = fig.panels.len().div_ceil(cols).max(1);
    let height = TITLE_H + CELL_H * rows as u32;
    let root = SVGBackend::new(path, (PLOTS_W + LEGEND_W, height)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let root = root.titled(&fig.title, (FONT, 20)).map_err(plot_err)?;
    let (plots, legend) = root.split_horizontally(PLOTS_W);
    let areas = plots.split_evenly((rows, cols));

    let xs = || {
        fig.panels
            .iter()
            .flat_map(|p| p.series.iter().flat_map(|s| s.points.iter().map(|q| q.0)))
    };
    let (x0, x1) = if fig.log_x {
        extent(xs().filter(|x| *x > 0.0)).unwrap_or((0.1, 10.0))
    } else {
        extent(xs()).unwrap_or((0.0, 1.0))
    };
    let x1 = if x1 > x0 { x1 } else { x0 + 1.0 };
    let mut entries: Vec<Entry> = Vec::new();
    for (i, (panel, area)) in fig.panels.iter().zip(areas.iter()).enumerate() {
        let row = i / cols;
        let row_y = fig.panels[row * cols..((row + 1) * cols).min(fig.panels.len())]
            .iter()
            .flat_map(|p| p.series.iter().flat_map(|s| s.points.iter().map(|q| q.1)));
        let y = padded(extent(row_y));
        // The x label once, under the bottom row.
        let x_label = if row + 1 == rows {
            fig.x_label.as_str()
        } else {
            ""
        };
        if fig.log_x {
            let x = LogCoord::<f64>::from((x0..x1).log_scale())
                .with_key_points(decade_points(x0, x1, &[1.0, 2.0, 5.0]))
                .with_light_points(decade_points(
                    x0,
                    x1,
                    &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0],
                ));
            draw_panel(area, panel, x, y, x_label, true)?;
        } else {
            draw_panel(area, panel, RangedCoordf64::from(x0..x1), y, x_label, false)?;
        }
        for s in &panel.series {
            let e = (s.label.clone(), s.hue, s.stroke);
            if !entries.contains(&e) {
                entries.push(e);
            }
        }
    }
    draw_legend(&legend, &entries)?;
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
    let mut rows = Vec::new();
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
        rows.push(v);
    }
    Ok(rows_figure(&rows, title))
}

/// The telemetry figure of rows in `TELEMETRY_COLUMNS` order: reference vs force, command, α̂.
fn rows_figure(rows: &[[f64; 5]], title: &str) -> Figure {
    let mut cols: [Vec<(f64, f64)>; 4] = Default::default();
    for v in rows {
        for (c, val) in cols.iter_mut().zip(&v[1..]) {
            c.push((v[0], *val));
        }
    }
    let [r, f, u, a] = cols;
    let panel = |y_label: &str, series| Panel {
        series,
        ..Panel::empty(y_label)
    };
    Figure {
        name: "telemetry".into(),
        title: title.to_string(),
        x_label: "t (s)".into(),
        log_x: false,
        columns: 1,
        panels: vec![
            panel(
                "force (N)",
                vec![
                    Series::line("reference F_d", Hue::Reference, r),
                    Series::line("force F", Hue::Plain(0), f),
                ],
            ),
            panel(
                "command u (Nm)",
                vec![Series::line("command u", Hue::Plain(1), u)],
            ),
            panel("α̂ (N/(Nm s²))", vec![Series::line("α̂", Hue::Plain(2), a)]),
        ],
    }
}

/// The telemetry figure of an MCAP recording's first axis (a cut recording: up to its last chunk).
pub fn telemetry_figure_mcap(mcap: &[u8], title: &str) -> Result<Figure, ExperimentError> {
    let read = crate::service::mcap_read::read_telemetry(mcap, crate::io::actuator::Axis::FIRST)
        .map_err(|e| ExperimentError::Plot(format!("{title}: {e}")))?;
    if let Some(why) = &read.cut {
        tracing::warn!("{title}: not finished, read up to its last complete chunk ({why})");
    }
    let rows: Vec<[f64; 5]> = read
        .points
        .iter()
        .map(|p| [p.t_s, p.ref_n, p.force_n, p.cmd_nm, p.alpha_hat])
        .collect();
    Ok(rows_figure(&rows, title))
}

/// Read a telemetry recording (`.mcap`, anything else as CSV) and write its figure as SVG.
pub fn plot_telemetry(input: &Path, output: &Path) -> Result<(), ExperimentError> {
    let title = input.display().to_string();
    let fig = if input.extension().is_some_and(|e| e == "mcap") {
        telemetry_figure_mcap(&std::fs::read(input)?, &title)?
    } else {
        telemetry_figure(&std::fs::read_to_string(input)?, &title)?
    };
    write_svg(&fig, output)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_carry_only_the_decimals_the_span_needs() {
        assert_eq!(tick(40.0, 100.0), "40");
        assert_eq!(tick(0.02, 0.09), "0.02");
        assert_eq!(tick(2.5, 4.0), "2.5");
        assert_eq!(tick(-1e-12, 10.0), "0");
        assert_eq!(tick(-1e-12, 6.6), "0.0");
        assert_eq!(log_tick(0.30000000000000004), "0.3");
        assert_eq!(log_tick(20.000000000000004), "20");
    }

    #[test]
    fn log_axis_ticks_are_one_two_five_per_decade_inside_the_range() {
        let got = decade_points(0.1, 30.0, &[1.0, 2.0, 5.0]);
        let want = [0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0];
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-9 * w, "{g} vs {w}");
        }
    }

    #[test]
    fn an_alpha_keeps_its_colour_and_distinct_alphas_differ() {
        let c: Vec<RGBColor> = ALPHAS.iter().map(|a| color(Hue::Alpha(*a))).collect();
        for (i, a) in c.iter().enumerate() {
            assert!(c[i + 1..].iter().all(|b| b != a));
        }
        let k: Vec<RGBColor> = ControllerKind::ALL
            .iter()
            .map(|k| color(Hue::Controller(*k)))
            .collect();
        for (i, a) in k.iter().enumerate() {
            assert!(k[i + 1..].iter().all(|b| b != a) && *a != BLACK);
        }
    }

    #[test]
    fn svg_has_one_legend_entry_per_series_even_when_panels_repeat_them() {
        let s = |label: &str, hue| Series::line(label, hue, vec![(0.0, 1.0), (1.0, 2.0)]);
        let panel = |series| Panel {
            series,
            ..Panel::empty("y (N)")
        };
        let fig = Figure {
            name: "t".into(),
            title: "t".into(),
            x_label: "t (s)".into(),
            log_x: false,
            columns: 1,
            panels: vec![
                panel(vec![
                    s("reference F_d", Hue::Reference),
                    s("legend-a", Hue::Alpha(1e4)),
                ]),
                panel(vec![s("legend-a", Hue::Alpha(1e4))]),
            ],
        };
        let path = std::env::temp_dir().join(format!("sead-plot-unit-{}.svg", std::process::id()));
        write_svg(&fig, &path).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        assert_eq!(svg.matches("legend-a").count(), 1);
        assert_eq!(svg.matches("reference F_d").count(), 1);
    }

    #[test]
    fn an_mcap_recording_plots_like_its_csv() {
        use crate::rt::channels::Sample;
        use crate::service::mcap_recorder::McapRecorder;
        let samples: Vec<Sample> = (0..50u32)
            .map(|k| Sample {
                axis: crate::io::actuator::Axis::FIRST,
                cycle: u64::from(k),
                t_s: f64::from(k) * 1e-3,
                ref_n: f64::from(k),
                force_n: f64::from(k) * 0.5,
                cmd_nm: -f64::from(k) * 1e-3,
                alpha_hat: 1e6 + f64::from(k),
                state: crate::rt::supervisor::State::Enabled,
                mode: crate::control::ModeKind::Tracking,
                compute_ns: 1,
                sensor_fresh: true,
                voltage_enabled: true,
                ..Sample::IDLE
            })
            .collect();
        let mut r =
            McapRecorder::to_writer(Path::new("p.mcap"), std::io::Cursor::new(Vec::new()), None)
                .unwrap();
        let mut csv = Vec::new();
        csv.extend_from_slice(crate::service::recorder::HEADER.as_bytes());
        csv.push(b'\n');
        for s in &samples {
            r.write_sample(s).unwrap();
            crate::service::recorder::write_row(&mut csv, s).unwrap();
        }
        let (_, out) = r
            .finish(crate::service::mcap_recorder::Dropped::default())
            .unwrap();
        let from_mcap = telemetry_figure_mcap(out.get_ref(), "t").unwrap();
        let from_csv = telemetry_figure(std::str::from_utf8(&csv).unwrap(), "t").unwrap();
        let points = |f: &Figure| {
            f.panels
                .iter()
                .flat_map(|p| p.series.iter().map(|s| s.points.clone()))
                .collect::<Vec<_>>()
        };
        // The CSV rounds t_s to the µs; the MCAP keeps it exactly.
        let (m, c) = (points(&from_mcap), points(&from_csv));
        assert_eq!(m.len(), 4);
        for (ms, cs) in m.iter().zip(&c) {
            assert_eq!(ms.len(), 50);
            for ((mx, my), (cx, cy)) in ms.iter().zip(cs) {
                assert!((mx - cx).abs() < 1e-6 && my == cy, "{mx},{my} vs {cx},{cy}");
            }
        }
        assert!(telemetry_figure_mcap(b"not an mcap file", "t").is_err());
    }
}
