//! What an experiment hands back: rows for the table / JSON and figures for `--plot`.

use serde::Serialize;

use crate::control::ControllerKind;

/// One result row; serialized untagged so each experiment's JSON rows carry only their own fields.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Row {
    Tracking {
        controller: &'static str,
        #[serde(skip_serializing_if = "Option::is_none")]
        alpha: Option<f64>,
        task_hz: f64,
        rmse_n: f64,
        /// Total variation of the command per second (Nm/s).
        cmd_tv_nm_per_s: f64,
        /// Share of cycles with the command at the torque limit (%).
        at_limit_pct: f64,
    },
    ZeroForce {
        controller: &'static str,
        rms_force_n: f64,
        peak_force_n: f64,
        cmd_tv_nm_per_s: f64,
        at_limit_pct: f64,
    },
    Impedance {
        controller: &'static str,
        rmse_n: f64,
        /// Largest |q| (deg) over the end of the last release, where the joint should be back at equilibrium.
        residual_deg: f64,
        cmd_tv_nm_per_s: f64,
        at_limit_pct: f64,
    },
    /// One law on one task over the robustness experiment's plants; RMSE on the true spring force.
    Robustness {
        controller: &'static str,
        task: &'static str,
        median_rmse_n: f64,
        worst_rmse_n: f64,
        median_cmd_tv_nm_per_s: f64,
        /// Runs that faulted, became non-finite or left the force range.
        unstable: usize,
    },
    /// The daemon's scenario offline (`smoothness`): one law with one tuning.
    Smoothness {
        controller: &'static str,
        /// What was varied and its value (e.g. "default", "wc=8").
        tuning: String,
        rmse_n: f64,
        cmd_tv_nm_per_s: f64,
        at_limit_pct: f64,
    },
    Identify {
        b: f64,
        a1: f64,
        a2: f64,
        b_true: f64,
        a1_true: f64,
        a2_true: f64,
    },
    Bode {
        controller: &'static str,
        alpha: f64,
        source: &'static str,
        freq_hz: f64,
        gain_db: f64,
        phase_deg: f64,
    },
}

impl Row {
    /// Column names and formatted values, for the readable table.
    pub fn cells(&self) -> Vec<(&'static str, String)> {
        let g = |v: f64| format!("{v:.4}");
        match self {
            Row::Tracking {
                controller,
                alpha,
                task_hz,
                rmse_n,
                cmd_tv_nm_per_s,
                at_limit_pct,
            } => vec![
                ("controller", controller.to_string()),
                (
                    "alpha",
                    alpha.map_or_else(|| "-".to_string(), |a| format!("{a:.0e}")),
                ),
                ("task_hz", format!("{task_hz}")),
                ("rmse_n", g(*rmse_n)),
                ("cmd_tv_nm_per_s", g(*cmd_tv_nm_per_s)),
                ("at_limit_pct", g(*at_limit_pct)),
            ],
            Row::ZeroForce {
                controller,
                rms_force_n,
                peak_force_n,
                cmd_tv_nm_per_s,
                at_limit_pct,
            } => vec![
                ("controller", controller.to_string()),
                ("rms_force_n", g(*rms_force_n)),
                ("peak_force_n", g(*peak_force_n)),
                ("cmd_tv_nm_per_s", g(*cmd_tv_nm_per_s)),
                ("at_limit_pct", g(*at_limit_pct)),
            ],
            Row::Impedance {
                controller,
                rmse_n,
                residual_deg,
                cmd_tv_nm_per_s,
                at_limit_pct,
            } => vec![
                ("controller", controller.to_string()),
                ("rmse_n", g(*rmse_n)),
                ("residual_deg", g(*residual_deg)),
                ("cmd_tv_nm_per_s", g(*cmd_tv_nm_per_s)),
                ("at_limit_pct", g(*at_limit_pct)),
            ],
            Row::Robustness {
                controller,
                task,
                median_rmse_n,
                worst_rmse_n,
                median_cmd_tv_nm_per_s,
                unstable,
            } => vec![
                ("controller", controller.to_string()),
                ("task", task.to_string()),
                ("median_rmse_n", g(*median_rmse_n)),
                ("worst_rmse_n", g(*worst_rmse_n)),
                ("median_tv", g(*median_cmd_tv_nm_per_s)),
                ("unstable", unstable.to_string()),
            ],
            Row::Smoothness {
                controller,
                tuning,
                rmse_n,
                cmd_tv_nm_per_s,
                at_limit_pct,
            } => vec![
                ("controller", controller.to_string()),
                ("tuning", tuning.clone()),
                ("rmse_n", g(*rmse_n)),
                ("cmd_tv_nm_per_s", g(*cmd_tv_nm_per_s)),
                ("at_limit_pct", g(*at_limit_pct)),
            ],
            Row::Identify {
                b,
                a1,
                a2,
                b_true,
                a1_true,
                a2_true,
            } => vec![
                ("b", format!("{b:.4e}")),
                ("a1", g(*a1)),
                ("a2", g(*a2)),
                ("b_true", format!("{b_true:.4e}")),
                ("a1_true", g(*a1_true)),
                ("a2_true", g(*a2_true)),
            ],
            Row::Bode {
                controller,
                alpha,
                source,
                freq_hz,
                gain_db,
                phase_deg,
            } => vec![
                ("controller", controller.to_string()),
                ("alpha", format!("{alpha:.0e}")),
                ("source", source.to_string()),
                ("freq_hz", format!("{freq_hz:.3}")),
                ("gain_db", format!("{gain_db:.2}")),
                ("phase_deg", format!("{phase_deg:.1}")),
            ],
        }
    }
}

/// What a series shows; it fixes the series' colour, the same in every panel and figure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Hue {
    /// The reference (F_d): black.
    Reference,
    Controller(ControllerKind),
    /// A value of α / α0.
    Alpha(f64),
    /// Anything else, by position.
    Plain(usize),
}

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stroke {
    Line,
    /// A hairline, for dense oscillating signals such as a chirp.
    Thin,
    Dashed,
    /// Measured points: markers joined by a thin dashed line.
    Markers,
}

/// One line of a figure.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub hue: Hue,
    pub stroke: Stroke,
}

impl Series {
    /// A solid line (dashed for the reference).
    pub fn line(label: impl Into<String>, hue: Hue, points: Vec<(f64, f64)>) -> Self {
        let stroke = if hue == Hue::Reference {
            Stroke::Dashed
        } else {
            Stroke::Line
        };
        Series {
            label: label.into(),
            points,
            hue,
            stroke,
        }
    }

    pub fn with_stroke(self, stroke: Stroke) -> Self {
        Series { stroke, ..self }
    }
}

/// A figure: panels on a grid of `columns` (filled row by row) sharing the x axis; panels of one grid row
/// share the y range. One legend for the whole figure, at its right.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// File stem of the SVG.
    pub name: String,
    pub title: String,
    pub x_label: String,
    pub log_x: bool,
    pub columns: usize,
    pub panels: Vec<Panel>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Panel {
    /// Caption above the panel (empty: none).
    pub title: String,
    pub y_label: String,
    pub series: Vec<Series>,
}

impl Panel {
    /// A panel with no series yet (and no title).
    pub fn empty(y_label: &str) -> Self {
        Self {
            title: String::new(),
            y_label: y_label.into(),
            series: Vec::new(),
        }
    }
}

/// The result of one experiment.
#[derive(Clone, Debug, Default)]
pub struct Report {
    pub rows: Vec<Row>,
    pub figures: Vec<Figure>,
}

/// `{"experiment": NAME, "results": [...]}`.
pub fn to_json(name: &str, rows: &[Row]) -> serde_json::Value {
    serde_json::json!({ "experiment": name, "results": rows })
}

/// A readable fixed-width table.
pub fn to_table(rows: &[Row]) -> String {
    let mut out = String::new();
    let mut last_header: Vec<&str> = Vec::new();
    for row in rows {
        let cells = row.cells();
        let header: Vec<&str> = cells.iter().map(|c| c.0).collect();
        if header != last_header {
            if !out.is_empty() {
                out.push('\n');
            }
            for h in &header {
                out.push_str(&format!("{h:>16}"));
            }
            out.push('\n');
            last_header = header;
        }
        for (_, v) in &cells {
            out.push_str(&format!("{v:>16}"));
        }
        out.push('\n');
    }
    out
}
