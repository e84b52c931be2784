//! The report's figures of one run as PNG: alpha against theta (fig. 2),
//! the ball in the image with y or y* (figs. 3 and 4), V (fig. 5), the
//! events (fig. 6) and b with the detector's threshold.

use crate::{ChartError, RunData};
use anticipate_model::output::TraceRow;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Figure size, pixels.
pub const SIZE: (u32, u32) = (1200, 700);

/// Where a TrueType font for the labels may be; `ANTICIPATE_FONT` comes first.
const FONT_PATHS: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

pub(crate) fn register_font() -> Result<(), ChartError> {
    static DONE: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    let res = DONE.get_or_init(|| {
        let env = std::env::var("ANTICIPATE_FONT").ok();
        let candidates = env.iter().map(String::as_str).chain(FONT_PATHS);
        for p in candidates {
            if let Ok(bytes) = std::fs::read(p) {
                // plotters keeps fonts for the life of the process.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return Ok(());
                }
            }
        }
        Err(format!(
            "no TrueType font found for the labels (looked at {}); install fonts-dejavu-core or set ANTICIPATE_FONT",
            FONT_PATHS.join(", ")
        ))
    });
    res.clone().map_err(ChartError::Font)
}

/// Renders every figure of `data` into `out`.
pub fn render_all(data: &RunData, out: &Path) -> Result<Vec<PathBuf>, ChartError> {
    register_font()?;
    std::fs::create_dir_all(out).map_err(|e| ChartError::Folder {
        path: out.to_path_buf(),
        detail: e.to_string(),
    })?;
    let t: Vec<f64> = data.rows.iter().map(|r| r.t_s).collect();
    type Fig = fn(&RunData, &[f64], &Path) -> Result<PathBuf, ChartError>;
    let mut figs: Vec<Fig> = vec![fig2_alpha, fig_response, fig5_v];
    // Fig. 6 is the ball's true height and the true changes: none without
    // ground truth (frames from outside). The others draw what the run
    // has: a series with no number at all (x, theta) is left out.
    if data.info.ground_truth {
        figs.push(fig6_events);
    }
    figs.push(fig_b);
    figs.iter().map(|fig| fig(data, &t, out)).collect()
}

fn err(e: Box<dyn std::error::Error>) -> ChartError {
    ChartError::Draw(e.to_string())
}

/// The report's fig. 2: alpha learning theta.
fn fig2_alpha(data: &RunData, t: &[f64], out: &Path) -> Result<PathBuf, ChartError> {
    let rows = &data.rows;
    let f = out.join("fig2_alpha.png");
    let series = [
        (
            "alpha1",
            rows.iter().map(|r| r.alpha[0]).collect::<Vec<_>>(),
            BLUE,
            false,
        ),
        (
            "alpha2",
            rows.iter().map(|r| r.alpha[1]).collect(),
            RED,
            false,
        ),
        (
            "theta1 (truth)",
            rows.iter().map(|r| r.theta[0]).collect(),
            BLUE,
            true,
        ),
        (
            "theta2 (truth)",
            rows.iter().map(|r| r.theta[1]).collect(),
            RED,
            true,
        ),
    ];
    line_chart(
        &f,
        match data.info.ground_truth {
            true => "Parameters alpha against the true theta (report fig. 2)",
            false => "Parameters alpha (report fig. 2; no ground truth: no theta)",
        },
        "t (s)",
        "m/s^2",
        t,
        &series,
        None,
    )
    .map_err(err)?;
    Ok(f)
}

/// The report's fig. 4 (with anticipation) or fig. 3 (without): the ball and the response fed to the controller.
fn fig_response(data: &RunData, t: &[f64], out: &Path) -> Result<PathBuf, ChartError> {
    let rows = &data.rows;

    let (name, title, fed, label) = if data.info.anticipation {
        (
            "fig4_anticipation.png",
            "System response using the full architecture (report fig. 4)",
            "y",
            "y (anticipating)",
        )
    } else {
        (
            "fig3_no_anticipation.png",
            "System response without anticipation (report fig. 3)",
            "y*",
            "y* (adaptive)",
        )
    };
    let f = out.join(name);
    let resp = |r: &TraceRow, i: usize| {
        if data.info.anticipation {
            r.y[i]
        } else {
            r.ystar[i]
        }
    };
    let series = [
        (
            "x1: ball in the image",
            rows.iter().map(|r| r.x[2]).collect::<Vec<_>>(),
            BLUE,
            false,
        ),
        (
            "x2: ball in the image",
            rows.iter().map(|r| r.x[3]).collect(),
            RED,
            false,
        ),
        (
            &*format!("{label} 1"),
            rows.iter().map(|r| resp(r, 2)).collect(),
            BLUE,
            true,
        ),
        (
            &*format!("{label} 2"),
            rows.iter().map(|r| resp(r, 3)).collect(),
            RED,
            true,
        ),
    ];
    let _ = fed;
    line_chart(
        &f,
        title,
        "t (s)",
        "position in the image (m)",
        t,
        &series,
        None,
    )
    .map_err(err)?;
    Ok(f)
}

/// The report's fig. 5: the prediction error V over the first 10 s.
fn fig5_v(data: &RunData, _: &[f64], out: &Path) -> Result<PathBuf, ChartError> {
    let rows = &data.rows;

    let f = out.join("fig5_V.png");
    let first: Vec<&TraceRow> = rows.iter().filter(|r| r.t_s <= 10.0).collect();
    let t10: Vec<f64> = first.iter().map(|r| r.t_s).collect();
    let series = [(
        "V",
        first.iter().map(|r| r.v).collect::<Vec<_>>(),
        BLUE,
        false,
    )];
    line_chart(
        &f,
        "Prediction error V, first 10 s (report fig. 5)",
        "t (s)",
        "V",
        &t10,
        &series,
        None,
    )
    .map_err(err)?;
    Ok(f)
}

/// The report's fig. 6: the ball's vertical velocity, the events and the changes of plane.
fn fig6_events(data: &RunData, t: &[f64], out: &Path) -> Result<PathBuf, ChartError> {
    let rows = &data.rows;
    let dt = 1.0 / data.info.rate_hz;

    let f = out.join("fig6_events.png");
    let v2 = ball_v2(data, dt);
    let events: Vec<f64> = rows.iter().filter(|r| r.event).map(|r| r.t_s).collect();
    let changes: Vec<f64> = rows
        .windows(2)
        .filter(|w| w[1].segment != w[0].segment)
        .map(|w| w[1].t_s)
        .collect();
    events_chart(
        &f,
        t,
        &v2,
        &events,
        &changes,
        data.info.delay_ticks as f64 * dt,
    )
    .map_err(err)?;
    Ok(f)
}

/// The detector's statistic b with its threshold.
fn fig_b(data: &RunData, t: &[f64], out: &Path) -> Result<PathBuf, ChartError> {
    let rows = &data.rows;

    let f = out.join("b.png");
    let thr = data.info.threshold;
    let b: Vec<f64> = rows.iter().map(|r| r.b).collect();
    let series = [("b", b, BLUE, false)];
    // The report's rule fires on |b|; the others on b alone.
    let (title, levels) = if data.info.method == "paper" {
        (
            format!("Normalised prediction error b with the threshold +-{thr} (values clipped)"),
            vec![thr, -thr],
        )
    } else {
        (
            format!(
                "Statistic b of the {} detector with its threshold {thr:.3} (values clipped)",
                data.info.method
            ),
            vec![thr],
        )
    };
    line_chart(
        &f,
        &title,
        "t (s)",
        "b",
        t,
        &series,
        Some((-2.0 * thr, 4.0 * thr, &levels)),
    )
    .map_err(err)?;
    Ok(f)
}

/// Draws a PNG through a temporary file beside `path` (`NAME.partial.png`:
/// the extension tells plotters the format), renamed when whole and removed
/// on failure, so that a full disk leaves no half figure and an earlier one
/// as it was. The error names `path`.
pub(crate) fn atomic_png(
    path: &Path,
    draw: impl FnOnce(&Path) -> Result<(), Box<dyn std::error::Error>>,
) -> Result<(), Box<dyn std::error::Error>> {
    let tmp = path.with_extension("partial.png");
    let res = draw(&tmp).and_then(|()| Ok(std::fs::rename(&tmp, path)?));
    if res.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    res.map_err(|e| format!("{}: {e}", path.display()).into())
}

/// The ball's vertical position v2: from the recording when it has it, else
/// integrated from theta with the world's own forward Euler (the ball's
/// motion does not depend on the camera).
fn ball_v2(data: &RunData, dt: f64) -> Vec<f64> {
    if let Some(ball) = &data.ball {
        return ball.iter().map(|b| b[3]).collect();
    }
    let (mut vel, mut pos) = (0.0f64, 0.0f64);
    data.rows
        .iter()
        .map(|r| {
            let now = pos;
            pos += vel * dt;
            vel += r.theta[1] * dt;
            now
        })
        .collect()
}

pub(crate) type Series<'a> = (&'a str, Vec<f64>, RGBColor, bool);

pub(crate) fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
    if lo > hi {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-12);
    (lo - pad, hi + pad)
}

pub(crate) fn line_chart(
    path: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    t: &[f64],
    series: &[Series<'_>],
    clip: Option<(f64, f64, &[f64])>,
) -> Result<(), Box<dyn std::error::Error>> {
    atomic_png(path, |tmp| {
        let root = BitMapBackend::new(tmp, SIZE).into_drawing_area();
        root.fill(&WHITE)?;
        let (x0, x1) = range(t.iter().copied());
        let (y0, y1) = match clip {
            Some((lo, hi, _)) => (lo, hi),
            None => range(series.iter().flat_map(|s| s.1.iter().copied())),
        };
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 26))
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc(xlabel)
            .y_desc(ylabel)
            .label_style(("sans-serif", 16))
            .draw()?;
        // A series with no number (x and theta without ground truth) is not drawn.
        for (name, ys, color, dashed) in series.iter().filter(|s| s.1.iter().any(|v| v.is_finite()))
        {
            let pts = t.iter().copied().zip(ys.iter().map(|y| y.clamp(y0, y1)));
            let style = color.stroke_width(if *dashed { 1 } else { 2 });
            let c = *color;
            if *dashed {
                chart
                    .draw_series(DashedLineSeries::new(pts, 8, 6, style))?
                    .label(*name)
                    .legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 20, y)], c.stroke_width(1))
                    });
            } else {
                chart
                    .draw_series(LineSeries::new(pts, style))?
                    .label(*name)
                    .legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2))
                    });
            }
        }
        if let Some((_, _, levels)) = clip {
            for (i, &level) in levels.iter().enumerate() {
                chart
                    .draw_series(DashedLineSeries::new(
                        [(x0, level), (x1, level)],
                        6,
                        4,
                        BLACK.stroke_width(1),
                    ))?
                    .label(if i == 0 { "threshold" } else { "" })
                    .legend(|(x, y)| {
                        PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(1))
                    });
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 16))
            .draw()?;
        root.present()?;
        Ok(())
    })
}

pub(crate) fn events_chart(
    path: &Path,
    t: &[f64],
    v2: &[f64],
    events: &[f64],
    changes: &[f64],
    tau: f64,
) -> Result<(), Box<dyn std::error::Error>> {
    atomic_png(path, |tmp| {
        let root = BitMapBackend::new(tmp, (SIZE.0, SIZE.1 + 300)).into_drawing_area();
        root.fill(&WHITE)?;
        let (top, bottom) = root.split_vertically((SIZE.1 + 300) / 2);
        let zoom = match events.first().or(changes.first()) {
            Some(&e) => (e - 2.0 * tau.max(0.5), e + 2.0 * tau.max(0.5)),
            None => range(t.iter().copied()),
        };
        for (area, (x0, x1), title) in [
            (
                &top,
                range(t.iter().copied()),
                "Ball v2 with the detected events (report fig. 6)".to_owned(),
            ),
            (
                &bottom,
                zoom,
                format!(
                    "Zoom on the first event: it comes one perception delay (tau = {tau:.2} s) after the change"
                ),
            ),
        ] {
            let sel: Vec<(f64, f64)> = t
                .iter()
                .copied()
                .zip(v2.iter().copied())
                .filter(|(x, _)| *x >= x0 && *x <= x1)
                .collect();
            let (y0, y1) = range(sel.iter().map(|p| p.1));
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 22))
                .margin(15)
                .x_label_area_size(45)
                .y_label_area_size(80)
                .build_cartesian_2d(x0..x1, y0..y1)?;
            chart
                .configure_mesh()
                .x_desc("t (s)")
                .y_desc("v2, ball height (m)")
                .label_style(("sans-serif", 16))
                .draw()?;
            chart
                .draw_series(LineSeries::new(sel, BLUE.stroke_width(2)))?
                .label("ball v2")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE.stroke_width(2)));
            let inside = |x: &&f64| **x >= x0 && **x <= x1;
            chart
                .draw_series(
                    events
                        .iter()
                        .filter(inside)
                        .map(|&e| PathElement::new([(e, y0), (e, y1)], RED.stroke_width(2))),
                )?
                .label("event detected")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED.stroke_width(2)));
            chart
                .draw_series(
                    changes
                        .iter()
                        .filter(inside)
                        .map(|&c| PathElement::new([(c, y0), (c, y1)], BLACK.stroke_width(1))),
                )?
                .label("true change of plane")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(1)));
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font(("sans-serif", 16))
                .draw()?;
        }
        root.present()?;
        Ok(())
    })
}
