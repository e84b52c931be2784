//! `anticipate plot`: the report's figures as PNG, from a run's output folder
//! or an MCAP recording.

use crate::{Failure, rundata};
use anticipate_model::output::TraceRow;
use anyhow::anyhow;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// `anticipate plot`.
#[derive(Debug, clap::Args)]
pub struct PlotArgs {
    /// An output folder (summary.json + trace.csv) or an MCAP recording.
    #[arg(long, value_name = "DIR|FILE.mcap")]
    pub from: PathBuf,
    /// Folder for the PNG files (default: the run's folder, or beside the recording).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// Figure size, pixels.
pub const SIZE: (u32, u32) = (1200, 700);

/// Where a TrueType font for the labels may be; `ANTICIPATE_FONT` comes first.
const FONT_PATHS: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

fn register_font() -> Result<(), Failure> {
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
    res.clone().map_err(|e| Failure {
        error: anyhow!(e),
        code: 1,
    })
}

/// Renders every figure of a run; returns the files written.
pub fn run(args: &PlotArgs) -> Result<(), Failure> {
    let data = rundata::load(&args.from)?;
    let out = args.out.clone().unwrap_or_else(|| {
        if args.from.is_dir() {
            args.from.clone()
        } else {
            args.from.with_extension("plots")
        }
    });
    let files = render_all(&data, &out)?;
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}

/// Renders every figure of `data` into `out`.
pub fn render_all(data: &rundata::RunData, out: &Path) -> Result<Vec<PathBuf>, Failure> {
    register_font()?;
    std::fs::create_dir_all(out)
        .map_err(|e| Failure::usage(anyhow!("cannot create {}: {e}", out.display())))?;
    let rows = &data.rows;
    let dt = 1.0 / data.info.rate_hz;
    let err = |e: Box<dyn std::error::Error>| Failure {
        error: anyhow!("cannot draw: {e}"),
        code: 1,
    };
    let t: Vec<f64> = rows.iter().map(|r| r.t_s).collect();
    let mut files = Vec::new();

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
        "Parameters alpha against the true theta (report fig. 2)",
        "t (s)",
        "m/s^2",
        &t,
        &series,
        None,
    )
    .map_err(err)?;
    files.push(f);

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
        &t,
        &series,
        None,
    )
    .map_err(err)?;
    files.push(f);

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
    files.push(f);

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
        &t,
        &v2,
        &events,
        &changes,
        data.info.delay_ticks as f64 * dt,
    )
    .map_err(err)?;
    files.push(f);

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
        &t,
        &series,
        Some((-2.0 * thr, 4.0 * thr, &levels)),
    )
    .map_err(err)?;
    files.push(f);
    Ok(files)
}

/// The ball's vertical position v2: from the recording when it has it, else
/// integrated from theta with the world's own forward Euler (the ball's
/// motion does not depend on the camera).
fn ball_v2(data: &rundata::RunData, dt: f64) -> Vec<f64> {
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

type Series<'a> = (&'a str, Vec<f64>, RGBColor, bool);

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
    if lo > hi {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-12);
    (lo - pad, hi + pad)
}

fn line_chart(
    path: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    t: &[f64],
    series: &[Series<'_>],
    clip: Option<(f64, f64, &[f64])>,
) -> Result<(), Box<dyn std::error::Error>> {
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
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
    for (name, ys, color, dashed) in series {
        let pts = t.iter().copied().zip(ys.iter().map(|y| y.clamp(y0, y1)));
        let style = color.stroke_width(if *dashed { 1 } else { 2 });
        let c = *color;
        if *dashed {
            chart
                .draw_series(DashedLineSeries::new(pts, 8, 6, style))?
                .label(*name)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(1)));
        } else {
            chart
                .draw_series(LineSeries::new(pts, style))?
                .label(*name)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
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
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(1)));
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
}

fn events_chart(
    path: &Path,
    t: &[f64],
    v2: &[f64],
    events: &[f64],
    changes: &[f64],
    tau: f64,
) -> Result<(), Box<dyn std::error::Error>> {
    let root = BitMapBackend::new(path, (SIZE.0, SIZE.1 + 300)).into_drawing_area();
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
}

/// A histogram of loop latencies (and of the ring's, when given), µs on x.
pub fn latency_histogram(
    path: &Path,
    ours: &hdrhistogram::Histogram<u64>,
    ring: Option<&hdrhistogram::Histogram<u64>>,
) -> Result<(), Box<dyn std::error::Error>> {
    register_font().map_err(|e| e.error.to_string())?;
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let hi = ours
        .value_at_quantile(0.999)
        .max(ring.map_or(0, |r| r.value_at_quantile(0.999))) as f64
        / 1e3;
    let hi = hi.max(1.0) * 1.1;
    let bins = 100usize;
    let width = hi / bins as f64;
    let bucket = |h: &hdrhistogram::Histogram<u64>| -> Vec<f64> {
        let mut b = vec![0.0; bins];
        for v in h.iter_recorded() {
            let us = v.value_iterated_to() as f64 / 1e3;
            let i = ((us / width) as usize).min(bins - 1);
            b[i] += v.count_at_value() as f64 / h.len().max(1) as f64;
        }
        b
    };
    let a = bucket(ours);
    let r = ring.map(bucket);
    let ymax = a
        .iter()
        .chain(r.iter().flatten())
        .fold(0.0f64, |m, v| m.max(*v))
        .max(1e-3)
        * 1.1;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Control loop latency: x(k) published until u(k) is in the world",
            ("sans-serif", 24),
        )
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..hi, 0.0..ymax)?;
    chart
        .configure_mesh()
        .x_desc("latency (µs)")
        .y_desc("fraction of ticks")
        .label_style(("sans-serif", 16))
        .draw()?;
    let bars = |v: &[f64], c: RGBColor| -> Vec<Rectangle<(f64, f64)>> {
        v.iter()
            .enumerate()
            .map(|(i, y)| {
                Rectangle::new(
                    [(i as f64 * width, 0.0), ((i as f64 + 0.9) * width, *y)],
                    c.mix(0.6).filled(),
                )
            })
            .collect()
    };
    chart
        .draw_series(bars(&a, BLUE))?
        .label("anticipate pipeline (4 hops)")
        .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], BLUE.filled()));
    if let Some(r) = &r {
        chart
            .draw_series(bars(r, RED))?
            .label("bare iceoryx2 ring (4 hops)")
            .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], RED.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .draw()?;
    root.present()?;
    Ok(())
}

/// The sweep: RMS tracking error with and without anticipation against the
/// swept value (log scale), with the values where events were missed marked.
pub fn sweep_chart(
    path: &Path,
    sweep: &crate::sweep::Sweep,
) -> Result<(), Box<dyn std::error::Error>> {
    register_font().map_err(|e| e.error.to_string())?;
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let xs: Vec<f64> = sweep.points.iter().map(|p| p.value).collect();
    let (x0, x1) = range(xs.iter().copied());
    let finite = |v: f64| if v.is_finite() { v } else { 1e6 };
    let ys = sweep
        .points
        .iter()
        .flat_map(|p| [finite(p.rms_with_m), finite(p.rms_without_m)]);
    let (lo, hi) = ys.fold((f64::MAX, f64::MIN), |(a, b), v| {
        (a.min(v.max(1e-12)), b.max(v))
    });
    let (lo, hi) = if lo > hi {
        (1e-6, 1.0)
    } else {
        (lo * 0.5, hi * 2.0)
    };
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("Tracking error against {} (in process)", sweep.key),
            ("sans-serif", 26),
        )
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(90)
        .build_cartesian_2d(x0..x1, (lo..hi).log_scale())?;
    chart
        .configure_mesh()
        .x_desc(sweep.key.as_str())
        .y_desc("RMS of the ball's distance from the image centre (m)")
        .label_style(("sans-serif", 16))
        .draw()?;
    let with: Vec<(f64, f64)> = sweep
        .points
        .iter()
        .map(|p| (p.value, finite(p.rms_with_m)))
        .collect();
    let without: Vec<(f64, f64)> = sweep
        .points
        .iter()
        .map(|p| (p.value, finite(p.rms_without_m)))
        .collect();
    chart
        .draw_series(LineSeries::new(with.clone(), BLUE.stroke_width(2)))?
        .label("with anticipation")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE.stroke_width(2)));
    chart
        .draw_series(LineSeries::new(without, RED.stroke_width(2)))?
        .label("without anticipation (controller fed y*)")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED.stroke_width(2)));
    let missed: Vec<(f64, f64)> = sweep
        .points
        .iter()
        .zip(&with)
        .filter(|(p, _)| !p.events_found_with)
        .map(|(_, w)| *w)
        .collect();
    chart
        .draw_series(
            missed
                .iter()
                .map(|&(x, y)| Cross::new((x, y), 6, BLACK.stroke_width(2))),
        )?
        .label("events missed (with anticipation)")
        .legend(|(x, y)| Cross::new((x + 10, y), 5, BLACK.stroke_width(2)));
    if let Some(v) = sweep.synchronisation_lost_from {
        chart
            .draw_series([PathElement::new([(v, lo), (v, hi)], BLACK.stroke_width(1))])?
            .label(format!(
                "anticipation no longer holds the ball within 1 cm: {v}"
            ))
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(1)));
    }
    chart.draw_series(DashedLineSeries::new(
        [(x0, 0.01), (x1, 0.01)],
        6,
        4,
        BLACK.stroke_width(1),
    ))?;
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .draw()?;
    root.present()?;
    Ok(())
}

/// Each detector's median delay beyond the perception delay against its
/// false alarms per hour in the suite, with 95 % bootstrap intervals.
pub fn evaluation_chart(
    path: &Path,
    results: &[crate::evaluate::MethodResult],
) -> Result<(), Box<dyn std::error::Error>> {
    register_font().map_err(|e| e.error.to_string())?;
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let fin = |v: f64| if v.is_finite() { v } else { 0.0 };
    // False alarms on a log axis (0 is drawn at 0.1 per hour).
    let fx = |v: f64| fin(v).max(0.1);
    let xmax = results
        .iter()
        .map(|r| fin(r.false_alarms_per_hour_suite.hi))
        .fold(1.0, f64::max)
        * 1.15;
    let ymax = results
        .iter()
        .map(|r| fin(r.median_delay_s.hi))
        .fold(0.05, f64::max)
        * 1.15;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Detectors on the suite: delay against false alarms (95 % bootstrap intervals)",
            ("sans-serif", 24),
        )
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(90)
        .build_cartesian_2d((0.05..xmax.max(1.0)).log_scale(), 0.0..ymax)?;
    chart
        .configure_mesh()
        .x_desc("false alarms per simulated hour in the suite (log; 0 drawn at 0.1)")
        .y_desc("median detection delay beyond tau (s)")
        .label_style(("sans-serif", 16))
        .draw()?;
    let colors = [
        BLACK,
        RGBColor(128, 128, 128),
        RED,
        RGBColor(255, 140, 0),
        BLUE,
        CYAN,
        GREEN,
        MAGENTA,
        RGBColor(139, 69, 19),
    ];
    // Detectors at the same point (e.g. none with a false alarm) show as
    // rings: each is drawn smaller than the one before.
    let rings = results.len() as i32;
    for (i, (r, c)) in results.iter().zip(colors.iter().cycle()).enumerate() {
        let radius = 4 + 2 * (rings - i as i32);
        let (x, y) = (
            fx(r.false_alarms_per_hour_suite.value),
            fin(r.median_delay_s.value),
        );
        let (c, name) = (*c, r.method.clone());
        chart.draw_series([
            PathElement::new(
                [
                    (fx(r.false_alarms_per_hour_suite.lo), y),
                    (fx(r.false_alarms_per_hour_suite.hi), y),
                ],
                c.stroke_width(1),
            ),
            PathElement::new(
                [(x, fin(r.median_delay_s.lo)), (x, fin(r.median_delay_s.hi))],
                c.stroke_width(1),
            ),
        ])?;
        chart
            .draw_series([
                Circle::new((x, y), radius, c.filled()),
                Circle::new((x, y), radius, WHITE.stroke_width(1)),
            ])?
            .label(format!("{name} (recall {:.2})", r.recall.value))
            .legend(move |(px, py)| Circle::new((px + 8, py), 5, c.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .draw()?;
    root.present()?;
    Ok(())
}
