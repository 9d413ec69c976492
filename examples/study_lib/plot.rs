//! SVG plots in the paper's style: lines with standard-error bars against a
//! swept parameter, and grouped bars with error bars (plotters, SVG backend).

use plotters::coord::Shift;
use plotters::prelude::*;
use std::io;
use std::path::Path;

/// One line: `(x, mean, standard error)` points.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// The points.
    pub points: Vec<(f64, f64, f64)>,
}

/// A panel of lines.
#[derive(Clone, Debug)]
pub struct LinePanel {
    /// Caption.
    pub title: String,
    /// x axis label.
    pub x_label: String,
    /// y axis label.
    pub y_label: String,
    /// Logarithmic x axis.
    pub x_log: bool,
    /// Logarithmic y axis.
    pub y_log: bool,
    /// The lines.
    pub series: Vec<Series>,
    /// Draw the dashed line y = x.
    pub diagonal: bool,
    /// Legend in the upper left corner (default: upper right).
    pub legend_left: bool,
}

/// A panel of grouped bars: `series[k].points[g] = (g, mean, se)`.
#[derive(Clone, Debug)]
pub struct BarPanel {
    /// Caption.
    pub title: String,
    /// y axis label.
    pub y_label: String,
    /// Group names along x.
    pub groups: Vec<String>,
    /// One bar per group and series.
    pub series: Vec<Series>,
}

/// Colour of the `i`-th series (Fitted, Default, Oracle, ... in the paper's order).
pub fn colour(i: usize) -> RGBColor {
    const C: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
    ];
    C[i % C.len()]
}

/// A tick label: three significant digits, no trailing zeros (`0.3`, `10`).
pub fn tick(x: &f64) -> String {
    if *x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let mag = x.abs().log10().floor() as i32;
    let scale = 10f64.powi(2 - mag);
    let r = (x * scale).round() / scale;
    let s = format!("{r:.*}", (2 - mag).max(0) as usize);
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// The colour of a method, the same in every figure (Fitted blue, Default
/// orange, Oracle green, Marginal red); other names by position.
pub fn colour_of(name: &str, i: usize) -> RGBColor {
    match name {
        "Fitted" | "MLE" => colour(0),
        "Default" | "Default 1" | "Bayes median" => colour(1),
        "Oracle" | "Active" => colour(2),
        "Marginal" => colour(3),
        "Default 0.5" => colour(4),
        "Default 5" => colour(5),
        _ => colour(i),
    }
}

fn err<E: std::fmt::Debug>(e: E) -> io::Error {
    io::Error::other(format!("plot: {e:?}"))
}

fn bounds(values: impl Iterator<Item = (f64, f64)>, log: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (a, b) in values {
        if a.is_finite() {
            lo = lo.min(a);
        }
        if b.is_finite() {
            hi = hi.max(b);
        }
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return if log { (0.1, 10.0) } else { (0.0, 1.0) };
    }
    if log {
        let lo = lo.max(1e-4);
        let hi = hi.max(lo * 1.01);
        (lo / 1.3, hi * 1.3)
    } else {
        let lo = lo.min(0.0);
        let span = (hi - lo).max(1e-9);
        (lo, hi + 0.08 * span)
    }
}

macro_rules! line_chart {
    ($area:expr, $p:expr, $x:expr, $y:expr, $xlo:expr, $xhi:expr, $legend:expr) => {{
        let p: &LinePanel = $p;
        let mut chart = ChartBuilder::on($area)
            .caption(&p.title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(52)
            .build_cartesian_2d($x, $y)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(&p.x_label)
            .y_desc(&p.y_label)
            .x_labels(8)
            .y_labels(8)
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .light_line_style(WHITE.mix(0.0))
            .bold_line_style(BLACK.mix(0.08))
            .draw()
            .map_err(err)?;
        if p.diagonal {
            chart
                .draw_series(DashedLineSeries::new(
                    vec![($xlo, $xlo), ($xhi, $xhi)],
                    4,
                    4,
                    BLACK.mix(0.5).stroke_width(1),
                ))
                .map_err(err)?;
        }
        let n = p.series.len().max(1) as f64;
        for (k, s) in p.series.iter().enumerate() {
            let c = colour_of(&s.name, k);
            // Spread the series a little along x so that error bars do not overlap.
            let shift = (k as f64 - (n - 1.0) / 2.0) * 0.012;
            let xs: Vec<(f64, f64, f64)> = s
                .points
                .iter()
                .map(|&(x, m, e)| {
                    let x = if p.x_log {
                        x * (1.0 + 4.0 * shift)
                    } else {
                        x + shift * ($xhi - $xlo)
                    };
                    (x, m, e)
                })
                .collect();
            let lo = |m: f64, e: f64| {
                if p.y_log {
                    (m - e).max(m / 10.0)
                } else {
                    m - e
                }
            };
            chart
                .draw_series(LineSeries::new(
                    xs.iter().map(|&(x, m, _)| (x, m)),
                    c.stroke_width(2),
                ))
                .map_err(err)?
                .label(&s.name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                });
            chart
                .draw_series(
                    xs.iter()
                        .map(|&(x, m, _)| Circle::new((x, m), 3, c.filled())),
                )
                .map_err(err)?;
            chart
                .draw_series(xs.iter().map(|&(x, m, e)| {
                    ErrorBar::new_vertical(x, lo(m, e), m, m + e, c.stroke_width(1), 6)
                }))
                .map_err(err)?;
        }
        if $legend {
            chart
                .configure_series_labels()
                .position(if p.legend_left {
                    SeriesLabelPosition::UpperLeft
                } else {
                    SeriesLabelPosition::UpperRight
                })
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.4))
                .draw()
                .map_err(err)?;
        }
    }};
}

fn draw_lines<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    p: &LinePanel,
    legend: bool,
) -> io::Result<()>
where
    DB::ErrorType: 'static,
{
    let xs = p
        .series
        .iter()
        .flat_map(|s| s.points.iter().map(|q| (q.0, q.0)));
    let (mut xlo, mut xhi) = bounds(xs, p.x_log);
    if p.x_log {
        // bounds() pads logs by 1.3; keep that.
    } else {
        let span = (xhi - xlo).max(1e-9);
        let lo_data = p
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|q| q.0))
            .fold(f64::INFINITY, f64::min);
        xlo = lo_data - 0.06 * span;
        xhi += 0.0;
    }
    let ys = p.series.iter().flat_map(|s| {
        s.points
            .iter()
            .map(|&(_, m, e)| (if p.y_log { m } else { m - e }, m + e))
    });
    let (mut ylo, mut yhi) = bounds(ys, p.y_log);
    if p.diagonal {
        ylo = ylo.min(xlo);
        yhi = yhi.max(xhi);
    }
    match (p.x_log, p.y_log) {
        (true, true) => line_chart!(
            area,
            p,
            (xlo..xhi).log_scale(),
            (ylo..yhi).log_scale(),
            xlo,
            xhi,
            legend
        ),
        (true, false) => line_chart!(area, p, (xlo..xhi).log_scale(), ylo..yhi, xlo, xhi, legend),
        (false, true) => line_chart!(area, p, xlo..xhi, (ylo..yhi).log_scale(), xlo, xhi, legend),
        (false, false) => line_chart!(area, p, xlo..xhi, ylo..yhi, xlo, xhi, legend),
    }
    Ok(())
}

fn draw_bars<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &BarPanel) -> io::Result<()>
where
    DB::ErrorType: 'static,
{
    let n_groups = p.groups.len().max(1);
    let ys = p
        .series
        .iter()
        .flat_map(|s| s.points.iter().map(|&(_, m, e)| (m - e, m + e)));
    let (ylo, yhi) = bounds(ys, false);
    let groups = p.groups.clone();
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(52)
        .build_cartesian_2d(-0.5f64..(n_groups as f64 - 0.5), ylo..yhi)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .light_line_style(WHITE.mix(0.0))
        .x_labels(n_groups)
        .y_label_formatter(&tick)
        .bold_line_style(BLACK.mix(0.08))
        .x_label_formatter(&|x: &f64| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 {
                groups.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_desc(&p.y_label)
        .draw()
        .map_err(err)?;
    let k = p.series.len().max(1) as f64;
    let width = 0.8 / k;
    for (j, s) in p.series.iter().enumerate() {
        let single = p.series.len() == 1;
        let offset = -0.4 + width * (j as f64 + 0.5);
        let bars: Vec<(f64, f64, f64, RGBColor)> = s
            .points
            .iter()
            .map(|&(g, m, e)| {
                let c = if single {
                    let g = g as usize;
                    colour_of(p.groups.get(g).map_or("", String::as_str), g)
                } else {
                    colour_of(&s.name, j)
                };
                (g + offset, m, e, c)
            })
            .collect();
        let c = colour_of(&s.name, j);
        let drawn = chart
            .draw_series(bars.iter().map(|&(x, m, _, c)| {
                Rectangle::new(
                    [(x - width * 0.45, 0.0), (x + width * 0.45, m)],
                    c.mix(0.85).filled(),
                )
            }))
            .map_err(err)?;
        if !single {
            drawn
                .label(&s.name)
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], c.filled()));
        }
        chart
            .draw_series(bars.iter().map(|&(x, m, e, _)| {
                ErrorBar::new_vertical(x, m - e, m, m + e, BLACK.stroke_width(1), 6)
            }))
            .map_err(err)?;
    }
    if p.series.len() > 1 {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.4))
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

/// Panels of lines on a grid of `cols` columns, into an SVG file.
pub fn lines(path: &Path, title: &str, panels: &[LinePanel], cols: usize) -> io::Result<()> {
    lines_and_bars(path, title, panels, &[], cols)
}

/// Line panels, then bar panels, on a grid of `cols` columns, into an SVG file.
pub fn lines_and_bars(
    path: &Path,
    title: &str,
    lines: &[LinePanel],
    bars: &[BarPanel],
    cols: usize,
) -> io::Result<()> {
    let total = (lines.len() + bars.len()).max(1);
    let cols = cols.clamp(1, total);
    let rows = total.div_ceil(cols);
    // A lone panel gets room for the figure's title.
    let (pw, ph) = if total == 1 { (640, 440) } else { (430, 330) };
    let (w, h) = (pw * cols as u32, ph * rows as u32 + 40);
    let root = SVGBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(title, ("sans-serif", 20)).map_err(err)?;
    let areas = root.split_evenly((rows, cols));
    for (i, p) in lines.iter().enumerate() {
        draw_lines(&areas[i], p, i == 0)?;
    }
    for (j, p) in bars.iter().enumerate() {
        draw_bars(&areas[lines.len() + j], p)?;
    }
    root.present().map_err(err)?;
    Ok(())
}
