//! The run's curves as one SVG: training loss (raw and smoothed) above, validation HOTA below.

use crate::log::LogTable;
use crate::{Result, TrainError};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::ops::Range;
use std::path::Path;

/// Weight of the previous smoothed value in the exponential moving average of the loss.
pub(crate) const SMOOTHING: f64 = 0.9;

/// What to draw: the training log and its loss column, and the validation log.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Curves<'a> {
    /// The training log.
    pub train: &'a LogTable,
    /// Name of the loss column in the training log.
    pub loss_column: &'a str,
    /// The validation log (with a `HOTA` column).
    pub validation: &'a LogTable,
}

/// One curve of a panel.
struct Series<'a> {
    name: &'a str,
    points: Vec<(f64, f64)>,
    colour: RGBColor,
}

/// A panel's title, axis label and curves.
struct Panel<'a> {
    title: &'a str,
    y_label: &'a str,
    series: Vec<Series<'a>>,
}

/// The validation log keeps HOTA as a fraction (as `eval --json` does); the plot shows it in
/// percent, as the README and `infer` print it.
const PERCENT: f64 = 100.0;

/// Draws `curves` into the SVG file `out`. Logs without rows give empty panels; a missing
/// column is an error.
pub(crate) fn plot_curves(out: &Path, curves: Curves<'_>) -> Result<()> {
    let loss = finite_points(curves.train, curves.loss_column, out)?;
    let hota = percent_series(curves.validation, "HOTA", out)?;
    let mut validation = vec![Series {
        name: "validation",
        points: hota,
        colour: RED,
    }];
    // Runs that score the held-out families and a training sequence log them beside it.
    for (column, name, colour) in [
        ("heldout_HOTA", "held-out families", RGBColor(20, 140, 60)),
        ("train_HOTA", "training sequence", RGBColor(130, 130, 130)),
    ] {
        if curves.validation.columns.iter().any(|c| c == column) {
            let points = percent_series(curves.validation, column, out)?;
            validation.push(Series {
                name,
                points,
                colour,
            });
        }
    }
    let panels = [
        Panel {
            title: "training loss",
            y_label: curves.loss_column,
            series: vec![
                Series {
                    name: "raw",
                    points: smooth(&loss, 0.0),
                    colour: RGBColor(160, 190, 230),
                },
                Series {
                    name: "smoothed",
                    points: smooth(&loss, SMOOTHING),
                    colour: BLUE,
                },
            ],
        },
        Panel {
            title: "validation HOTA",
            y_label: "HOTA (%)",
            series: validation,
        },
    ];
    let root = SVGBackend::new(out, (900, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_error(out, e))?;
    for (area, panel) in root.split_evenly((2, 1)).iter().zip(&panels) {
        draw_panel(area, panel).map_err(|e| plot_error(out, e))?;
    }
    root.present().map_err(|e| plot_error(out, e))
}

/// Column `column` of `table` in percent.
fn percent_series(table: &LogTable, column: &str, out: &Path) -> Result<Vec<(f64, f64)>> {
    Ok(finite_points(table, column, out)?
        .into_iter()
        .map(|(step, h)| (step, h * PERCENT))
        .collect())
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel<'_>,
) -> std::result::Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let all: Vec<(f64, f64)> = panel
        .series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .collect();
    let title = if all.is_empty() {
        format!("{} (no data yet)", panel.title)
    } else {
        panel.title.to_string()
    };
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(
            range(all.iter().map(|p| p.0)),
            range(all.iter().map(|p| p.1)),
        )?;
    chart
        .configure_mesh()
        .x_desc("step")
        .x_label_formatter(&|step| format!("{step:.0}"))
        .y_desc(panel.y_label)
        .draw()?;
    for series in &panel.series {
        let colour = series.colour;
        chart
            .draw_series(LineSeries::new(
                series.points.iter().copied(),
                colour.stroke_width(2),
            ))?
            .label(series.name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
    }
    if !all.is_empty() {
        chart
            .configure_series_labels()
            .background_style(WHITE)
            .border_style(BLACK)
            .draw()?;
    }
    Ok(())
}

/// Finite `(step, value)` points of a column; non-finite values (skipped steps) are left out.
fn finite_points(table: &LogTable, column: &str, out: &Path) -> Result<Vec<(f64, f64)>> {
    let points = table.column(column).ok_or_else(|| TrainError::Plot {
        path: out.to_path_buf(),
        message: format!("the log has no `{column}` column"),
    })?;
    Ok(points
        .into_iter()
        .filter(|p| p.1.is_finite())
        .map(|(s, v)| (s as f64, v))
        .collect())
}

/// Exponential moving average `s_i = w·s_{i−1} + (1 − w)·x_i`, starting at the first value.
fn smooth(points: &[(f64, f64)], weight: f64) -> Vec<(f64, f64)> {
    let mut state = None;
    points
        .iter()
        .map(|&(x, y)| {
            let s = state.map_or(y, |prev: f64| weight * prev + (1.0 - weight) * y);
            state = Some(s);
            (x, s)
        })
        .collect()
}

/// Axis range covering `values` with a little margin; `0..1` when empty or flat.
fn range(values: impl Iterator<Item = f64>) -> Range<f64> {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    if !(lo.is_finite() && hi.is_finite()) {
        return 0.0..1.0;
    }
    let pad = if hi > lo { 0.05 * (hi - lo) } else { 0.5 };
    (lo - pad)..(hi + pad)
}

fn plot_error(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Plot {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::LogRow;

    fn table(columns: &[&str], rows: &[(u64, &[f64])]) -> LogTable {
        LogTable {
            columns: columns.iter().map(|c| c.to_string()).collect(),
            rows: rows
                .iter()
                .map(|(s, v)| LogRow {
                    step: *s,
                    values: v.to_vec(),
                })
                .collect(),
        }
    }

    fn assert_svg(path: &Path) -> String {
        let text = std::fs::read_to_string(path).unwrap();
        assert!(
            text.starts_with("<svg") || text.starts_with("<?xml"),
            "{}",
            &text[..text.len().min(80)]
        );
        assert!(text.trim_end().ends_with("</svg>"));
        text
    }

    /// The texts of an SVG's `<text>` elements, trimmed.
    fn text_labels(svg: &str) -> Vec<String> {
        svg.split("<text")
            .skip(1)
            .filter_map(|t| {
                Some(
                    t.split_once('>')?
                        .1
                        .split_once("</text>")?
                        .0
                        .trim()
                        .to_string(),
                )
            })
            .collect()
    }

    #[test]
    fn writes_both_panels() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("curves.svg");
        let train = table(
            &["lr", "loss"],
            &[
                (100, &[1e-4, 3.0]),
                (200, &[1e-4, f64::NAN]),
                (300, &[1e-4, 2.0]),
                (400, &[1e-4, 1.5]),
            ],
        );
        let validation = table(&["HOTA"], &[(200, &[0.1]), (400, &[0.2])]);
        plot_curves(
            &out,
            Curves {
                train: &train,
                loss_column: "loss",
                validation: &validation,
            },
        )
        .unwrap();
        let text = assert_svg(&out);
        assert!(text.contains("training loss") && text.contains("validation HOTA"));
        // Steps are whole numbers, HOTA in percent (the fractions 0.1 and 0.2 as 10 and 20;
        // the loss ticks stay below 3.1, the step ticks from 85 up).
        let labels = text_labels(&text);
        assert!(labels.iter().any(|l| l == "HOTA (%)"), "{labels:?}");
        let ticks: Vec<f64> = labels.iter().filter_map(|l| l.parse().ok()).collect();
        assert!(ticks.iter().any(|t| (9.5..=20.5).contains(t)), "{labels:?}");
        let steps: Vec<&String> = labels
            .iter()
            .filter(|l| l.parse().is_ok_and(|t: f64| t > 50.0))
            .collect();
        assert!(
            !steps.is_empty() && steps.iter().all(|l| !l.contains('.')),
            "{labels:?}"
        );
        assert!(text.contains("smoothed"));
        assert!(
            text.matches("<polyline").count() >= 3,
            "expected three curves"
        );
    }

    #[test]
    fn empty_logs_give_empty_panels() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("curves.svg");
        let train = table(&["loss"], &[]);
        let validation = table(&["HOTA"], &[]);
        plot_curves(
            &out,
            Curves {
                train: &train,
                loss_column: "loss",
                validation: &validation,
            },
        )
        .unwrap();
        assert!(assert_svg(&out).contains("no data yet"));
    }

    #[test]
    fn missing_column_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("curves.svg");
        let train = table(&["lr"], &[(1, &[0.1])]);
        let err = plot_curves(
            &out,
            Curves {
                train: &train,
                loss_column: "loss",
                validation: &train,
            },
        )
        .unwrap_err();
        assert!(
            err.to_string().contains("curves.svg") && err.to_string().contains("`loss`"),
            "{err}"
        );
    }

    #[test]
    fn smoothing_by_hand() {
        // s0 = 1; s1 = 0.9·1 + 0.1·3 = 1.2; s2 = 0.9·1.2 + 0.1·0 = 1.08.
        let s = smooth(&[(0.0, 1.0), (1.0, 3.0), (2.0, 0.0)], 0.9);
        let ys: Vec<f64> = s.iter().map(|p| p.1).collect();
        for (got, want) in ys.iter().zip([1.0, 1.2, 1.08]) {
            assert!((got - want).abs() < 1e-12);
        }
    }
}
