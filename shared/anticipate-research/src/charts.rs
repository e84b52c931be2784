//! The research tools' charts: loop latency histograms, a sweep, and the
//! detectors' evaluation.

use crate::evaluate::MethodResult;
use crate::figures::{SIZE, atomic_png, range, register_font};
use crate::sweep::Sweep;
use plotters::prelude::*;
use std::path::Path;

/// A histogram of loop latencies (and of the ring's, when given), µs on x.
pub fn latency_histogram(
    path: &Path,
    ours: &hdrhistogram::Histogram<u64>,
    ring: Option<&hdrhistogram::Histogram<u64>>,
) -> Result<(), Box<dyn std::error::Error>> {
    atomic_png(path, |tmp| {
        register_font().map_err(|e| e.to_string())?;
        let root = BitMapBackend::new(tmp, SIZE).into_drawing_area();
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
    })
}

/// The sweep: RMS tracking error with and without anticipation against the
/// swept value (log scale), with the values where events were missed marked.
pub fn sweep_chart(path: &Path, sweep: &Sweep) -> Result<(), Box<dyn std::error::Error>> {
    atomic_png(path, |tmp| {
        register_font().map_err(|e| e.to_string())?;
        let root = BitMapBackend::new(tmp, SIZE).into_drawing_area();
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
    })
}

/// Each detector's median delay beyond the perception delay against its
/// false alarms per hour in the suite, with 95 % bootstrap intervals.
pub fn evaluation_chart(
    path: &Path,
    results: &[MethodResult],
) -> Result<(), Box<dyn std::error::Error>> {
    atomic_png(path, |tmp| {
        register_font().map_err(|e| e.to_string())?;
        let root = BitMapBackend::new(tmp, SIZE).into_drawing_area();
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
            RGBColor(148, 0, 211),
            RGBColor(255, 105, 180),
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
    })
}
