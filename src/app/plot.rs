//! PNG figures: slot paths, trajectories against slots (the paper's Figs. 4
//! and 5) and learning curves. Text is drawn with a font compiled into the
//! binary (DejaVu Sans, assets/), so plotting needs no system fonts.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;

use crate::core::sim::Vec2;

static FONT: Once = Once::new();
const FONT_BYTES: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

fn ensure_font() {
    FONT.call_once(|| {
        // The font is ours and valid; a failure would only lose the labels.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT_BYTES);
    });
}

/// A colour per vehicle, distinct for up to ten and cycling beyond.
pub fn vehicle_colour(i: usize) -> RGBColor {
    const P: [RGBColor; 10] = [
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
    P[i % P.len()]
}

fn bounds<'a>(paths: impl Iterator<Item = &'a [Vec2]>) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for p in paths {
        for v in p {
            if v.x.is_finite() && v.y.is_finite() {
                x0 = x0.min(v.x);
                x1 = x1.max(v.x);
                y0 = y0.min(v.y);
                y1 = y1.max(v.y);
            }
        }
    }
    if !x0.is_finite() {
        return (-1.0, 1.0, -1.0, 1.0);
    }
    // Equal scale on both axes, with a margin, so shapes are not distorted.
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let half = ((x1 - x0).max(y1 - y0) / 2.0).max(1.0) * 1.1;
    (cx - half, cx + half, cy - half, cy + half)
}

/// One line per vehicle: its slot path (thin) and, if given, its flown
/// trajectory (thick), in the same colour. East (y) is drawn to the right
/// and north (x) up, as on a map.
pub fn trajectories(
    out: &Path,
    title: &str,
    slots: &[&[Vec2]],
    flown: Option<&[Vec<Vec2>]>,
) -> anyhow::Result<()> {
    ensure_font();
    let all = slots
        .iter()
        .copied()
        .chain(flown.into_iter().flatten().map(|v| v.as_slice()));
    let (x0, x1, y0, y1) = bounds(all);
    let mut buf = vec![0u8; 900 * 900 * 3];
    let root = BitMapBackend::with_buffer(&mut buf, (900, 900)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(y0..y1, x0..x1)?;
    chart
        .configure_mesh()
        .x_desc("east y (m)")
        .y_desc("north x (m)")
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    for (i, s) in slots.iter().enumerate() {
        let c = vehicle_colour(i);
        let series = chart.draw_series(LineSeries::new(
            s.iter().map(|p| (p.y, p.x)),
            c.mix(0.45).stroke_width(1),
        ))?;
        if flown.is_none() {
            series.label(format!("slot {i}")).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(3))
            });
        }
        if let Some(p) = s.first() {
            chart.draw_series(std::iter::once(Cross::new(
                (p.y, p.x),
                5,
                c.stroke_width(2),
            )))?;
        }
    }
    if let Some(fl) = flown {
        for (i, f) in fl.iter().enumerate() {
            let c = vehicle_colour(i);
            chart
                .draw_series(LineSeries::new(
                    f.iter().map(|p| (p.y, p.x)),
                    c.stroke_width(2),
                ))?
                .label(format!("vehicle {i}"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(3))
                });
            if let Some(p) = f.first() {
                chart.draw_series(std::iter::once(Circle::new((p.y, p.x), 5, c.filled())))?;
            }
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    drop(chart);
    drop(root);
    write_png(out, 900, 900, buf)?;
    Ok(())
}

/// A learning curve: raw values (light) and a smoothed line (dark).
pub fn curve(
    out: &Path,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    raw: &[(f64, f64)],
    smooth: &[(f64, f64)],
) -> anyhow::Result<()> {
    ensure_font();
    let xs = raw.iter().chain(smooth).map(|p| p.0);
    let ys = raw
        .iter()
        .chain(smooth)
        .map(|p| p.1)
        .filter(|v| v.is_finite());
    let (x0, x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let (y0, y1) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let (x0, x1) = if x0.is_finite() && x1 > x0 {
        (x0, x1)
    } else {
        (0.0, 1.0)
    };
    let (y0, y1) = if y0.is_finite() && y1 > y0 {
        (y0, y1 + 0.05 * (y1 - y0))
    } else {
        (-1.0, 1.0)
    };
    let axes = Axes {
        title,
        x: x0..x1,
        y: y0..y1,
        x_desc,
        y_desc,
        legend: SeriesLabelPosition::MiddleRight,
    };
    wide_chart(out, axes, |chart| {
        chart
            .draw_series(LineSeries::new(raw.iter().copied(), BLUE.mix(0.3)))?
            .label("raw")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLUE.mix(0.3)));
        chart
            .draw_series(LineSeries::new(smooth.iter().copied(), RED.stroke_width(2)))?
            .label("smoothed")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], RED.stroke_width(2)));
        Ok(())
    })
}

/// A 1000 x 600 line chart's frame.
struct Axes<'a> {
    title: &'a str,
    x: std::ops::Range<f64>,
    y: std::ops::Range<f64>,
    x_desc: &'a str,
    y_desc: &'a str,
    legend: SeriesLabelPosition,
}

type Chart<'a, 'b> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// Draws `series` into a 1000 x 600 chart with a legend and writes the PNG.
fn wide_chart(
    out: &Path,
    axes: Axes<'_>,
    series: impl FnOnce(&mut Chart<'_, '_>) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    ensure_font();
    let mut buf = vec![0u8; 1000 * 600 * 3];
    let root = BitMapBackend::with_buffer(&mut buf, (1000, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(axes.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(axes.x, axes.y)?;
    chart
        .configure_mesh()
        .x_desc(axes.x_desc)
        .y_desc(axes.y_desc)
        .draw()?;
    series(&mut chart)?;
    chart
        .configure_series_labels()
        .position(axes.legend)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    drop(chart);
    drop(root);
    write_png(out, 1000, 600, buf)
}

/// The distribution of a score per policy, as empirical CDFs: for each
/// policy, the share of formations (y) whose score is at most x. A curve
/// further right is better; where it crosses 0.1 is the 10th percentile,
/// 0.5 the median.
pub fn score_cdf(out: &Path, title: &str, series: &[(String, Vec<f64>)]) -> anyhow::Result<()> {
    ensure_font();
    let all = series.iter().flat_map(|(_, v)| v.iter().copied());
    let (lo, hi) = all
        .filter(|v| v.is_finite())
        .fold((0.0f64, 1.05f64), |(a, b), v| (a.min(v), b.max(v)));
    let (lo, hi) = (lo - 0.02 * (hi - lo), hi + 0.02 * (hi - lo));
    let axes = Axes {
        title,
        x: lo..hi,
        y: 0.0..1.02,
        x_desc: "normalised score S",
        y_desc: "share of formations with score <= S",
        legend: SeriesLabelPosition::UpperLeft,
    };
    wide_chart(out, axes, |chart| {
        for (i, (name, v)) in series.iter().enumerate() {
            let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
            if s.is_empty() {
                continue;
            }
            s.sort_by(f64::total_cmp);
            let n = s.len() as f64;
            let mut pts = vec![(lo, 0.0)];
            for (k, x) in s.iter().enumerate() {
                pts.push((*x, k as f64 / n));
                pts.push((*x, (k + 1) as f64 / n));
            }
            pts.push((hi, 1.0));
            let c = vehicle_colour(i);
            chart
                .draw_series(LineSeries::new(pts, c.stroke_width(2)))?
                .label(format!("{name} ({} formations)", s.len()))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(3))
                });
        }
        Ok(())
    })
}

/// Encodes an RGB buffer as PNG and writes it with the one atomic writer.
fn write_png(out: &Path, w: u32, h: u32, rgb: Vec<u8>) -> anyhow::Result<()> {
    let img = image::RgbImage::from_raw(w, h, rgb)
        .ok_or_else(|| anyhow::anyhow!("plot buffer is not {w}x{h}"))?;
    let mut png = std::io::Cursor::new(Vec::new());
    img.write_to(&mut png, image::ImageOutputFormat::Png)?;
    crate::service::files::write_atomic(out, png.get_ref())?;
    Ok(())
}
