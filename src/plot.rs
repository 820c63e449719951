//! PNG charts drawn without a font or plotting crate: a built-in bitmap font
//! ([`draw_text`], [`text_width`]) and line charts with error bars ([`line_chart_rgb`],
//! [`write_line_chart`]), e.g. accuracy against codebook size, and heat maps of a matrix
//! ([`heat_map_rgb`], [`write_heat_map`]).

mod axis;
pub(crate) mod canvas;
mod font;
mod heat;

pub use font::{
    draw_text, draw_text_up, glyph, text_height, text_width, ADVANCE, GLYPH_HEIGHT, GLYPH_WIDTH,
};

pub use heat::{heat_map_rgb, write_heat_map, HeatMap};

use crate::error::{Error, Result};
use axis::{nice_ticks, sig_label, span, tick_label, Axis};
use canvas::{Canvas, Marker};
use std::path::Path;

/// A line chart: one polyline with markers and optional error bars per series.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LineChart {
    /// Drawn centred above the plot; may be empty.
    pub title: String,
    /// Drawn below the x axis; may be empty.
    pub x_label: String,
    /// Drawn rotated left of the y axis; may be empty.
    pub y_label: String,
    /// Logarithmic x axis (all x must be > 0), ticked and labelled at the data's x values.
    pub x_log2: bool,
    /// At least one, each with at least one point.
    pub series: Vec<Series>,
    /// Image size in pixels, 200..=8000 each.
    pub width: usize,
    /// Image size in pixels, 200..=8000 each.
    pub height: usize,
}

/// One curve of a [`LineChart`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Series {
    /// Shown in the legend.
    pub name: String,
    /// (x, y mean, y standard deviation); the deviation is drawn as a +-std error bar,
    /// 0 draws none. Points are joined in increasing x.
    pub points: Vec<(f64, f64, f64)>,
}

const WHITE: [u8; 3] = [255, 255, 255];
const TEXT: [u8; 3] = [30, 30, 30];
const GRID: [u8; 3] = [228, 228, 228];
const FRAME: [u8; 3] = [90, 90, 90];
/// The matplotlib "tab10" colours, cycled by series index.
const PALETTE: [[u8; 3]; 10] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];

/// The colour of series `i`.
pub fn series_colour(i: usize) -> [u8; 3] {
    PALETTE[i % PALETTE.len()]
}

/// Renders `chart` into interleaved 8-bit RGB: returns (width, height, pixels).
///
/// Invalid charts (no series, a series without points, non-finite or negative-std values,
/// x <= 0 on a log axis, a size outside 200..=8000) give an [`Error::Parameter`].
///
/// ```
/// use clothsort::plot::{line_chart_rgb, LineChart, Series};
/// let chart = LineChart {
///     title: "Accuracy against codebook size".into(),
///     x_label: "codebook size K".into(),
///     y_label: "accuracy (%)".into(),
///     x_log2: true,
///     series: vec![Series {
///         name: "BSP+BoF".into(),
///         points: vec![(32.0, 41.0, 2.5), (64.0, 45.5, 2.0), (128.0, 48.0, 1.5)],
///     }],
///     width: 800,
///     height: 500,
/// };
/// let (w, h, rgb) = line_chart_rgb(&chart)?;
/// assert_eq!((w, h, rgb.len()), (800, 500, 800 * 500 * 3));
/// # Ok::<(), clothsort::error::Error>(())
/// ```
pub fn line_chart_rgb(chart: &LineChart) -> Result<(usize, usize, Vec<u8>)> {
    let canvas = render(chart)?.0;
    Ok((canvas.width, canvas.height, canvas.rgb))
}

/// Renders `chart` (see [`line_chart_rgb`]) and writes it to `path` as a PNG, atomically.
pub fn write_line_chart(chart: &LineChart, path: &Path) -> Result<()> {
    let (w, h, rgb) = line_chart_rgb(chart)?;
    let mut encoded = Vec::new();
    // Encode in memory first so an encoder failure never reaches the file system.
    image::ImageEncoder::write_image(
        image::codecs::png::PngEncoder::new(&mut encoded),
        &rgb,
        w as u32, // at most 8000, checked by `render`
        h as u32,
        image::ExtendedColorType::Rgb8,
    )
    .map_err(|e| {
        Error::input(format!("cannot write {}: PNG encoding failed ({e})", path.display()))
    })?;
    crate::io::write_atomic(path, |out| out.write_all(&encoded))
}

pub(crate) fn bad(reason: String) -> Error {
    Error::parameter(format!("line chart: {reason}"))
}

fn validate(chart: &LineChart) -> Result<()> {
    for (what, v) in [("width", chart.width), ("height", chart.height)] {
        if !(200..=8000).contains(&v) {
            return Err(bad(format!("{what} {v} must be within 200..=8000 pixels")));
        }
    }
    if chart.series.is_empty() {
        return Err(bad("no series to plot".into()));
    }
    for s in &chart.series {
        if s.points.is_empty() {
            return Err(bad(format!("series {:?} has no points", s.name)));
        }
        for &(x, y, sd) in &s.points {
            let at = || format!("series {:?} point ({x}, {y}, {sd})", s.name);
            if !(x.is_finite() && y.is_finite() && sd.is_finite()) {
                return Err(bad(format!("{} is not finite", at())));
            }
            if sd < 0.0 {
                return Err(bad(format!("{} has a negative standard deviation", at())));
            }
            if chart.x_log2 && x <= 0.0 {
                return Err(bad(format!("{} has x <= 0 on a log2 axis", at())));
            }
        }
    }
    Ok(())
}

/// Where things landed, for tests.
#[cfg_attr(not(test), allow(dead_code))]
struct Drawn {
    x: Axis,
    y: Axis,
    /// Legend box x0, y0, x1, y1.
    legend: (i64, i64, i64, i64),
}

fn render(chart: &LineChart) -> Result<(Canvas, Drawn)> {
    validate(chart)?;
    let (w, h) = (chart.width, chart.height);
    let s = (w / 400).min(h / 250).max(1);
    let (pad, tick) = (8 * s, 4 * s);
    let th = text_height(s);
    let points = || chart.series.iter().flat_map(|sr| sr.points.iter().copied());

    // Data ranges: y with error bars, padded by 5 % and rounded out to nice ticks.
    let (ylo, yhi) = points().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (_, y, sd)| {
        (a.min(y - sd), b.max(y + sd))
    });
    let (ylo, yhi) = span(ylo, yhi, "y")?;
    let ypad = (yhi - ylo) * 0.05;
    // Top and bottom margins first: they bound how many y ticks fit.
    let title_s = if text_width(&chart.title, s + 1) + 2 * pad <= w { s + 1 } else { s };
    let top = pad + if chart.title.is_empty() { 0 } else { text_height(title_s) + pad };
    let bottom = tick + 3 * s + th + if chart.x_label.is_empty() { 0 } else { pad + th } + pad;
    let plot_h = h.saturating_sub(top + bottom);
    let (y0, ystep, ny) = nice_ticks(ylo - ypad, yhi + ypad, plot_h / (3 * th) + 1);
    let y_ticks: Vec<f64> = (0..ny).map(|k| y0 + k as f64 * ystep).collect();
    let y_labels: Vec<String> = y_ticks.iter().map(|&v| tick_label(v, ystep)).collect();

    let tx = |x: f64| if chart.x_log2 { x.log2() } else { x };
    let (xlo, xhi) = points()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (x, ..)| (a.min(tx(x)), b.max(tx(x))));
    let (xlo, xhi) = span(xlo, xhi, "x")?;
    let xpad = (xhi - xlo) * 0.07;
    let (x_ticks, x_labels): (Vec<f64>, Vec<String>) = if chart.x_log2 {
        let mut xs: Vec<f64> = points().map(|p| p.0).collect();
        xs.sort_by(f64::total_cmp);
        xs.dedup();
        xs.iter().map(|&x| (x, sig_label(x, 4))).unzip()
    } else {
        let (x0, step, n) = nice_ticks(xlo - xpad, xhi + xpad, w / (5 * th) + 1);
        (0..n)
            .map(|k| x0 + k as f64 * step)
            .filter(|&v| v >= xlo - xpad && v <= xhi + xpad)
            .map(|v| (v, tick_label(v, step)))
            .unzip()
    };

    // Layout: margins from the text they hold.
    let y_text = y_labels.iter().map(|l| text_width(l, s)).max().unwrap_or(0);
    let left = (pad + if chart.y_label.is_empty() { 0 } else { th + pad } + y_text + s * 3 + tick)
        .min(w / 2);
    let right = (2 * pad).max(x_labels.last().map_or(0, |l| text_width(l, s) / 2 + s)).min(w / 3);
    let (p0x, p1x) = (left as f64, (w - right) as f64 - 1.0);
    let (p0y, p1y) = (top as f64, (h - bottom) as f64 - 1.0);
    let x = Axis { lo: xlo - xpad, hi: xhi + xpad, p0: p0x, p1: p1x, log2: chart.x_log2 };
    let y = Axis { lo: y_ticks[0], hi: y_ticks[ny - 1], p0: p1y, p1: p0y, log2: false };

    let mut c = Canvas::new(w, h, WHITE);
    let (ix0, iy0, ix1, iy1) = (p0x as i64, p0y as i64, p1x as i64 + 1, p1y as i64 + 1);
    for (&v, label) in y_ticks.iter().zip(&y_labels) {
        let py = y.px(v).round() as i64;
        c.fill_rect(ix0, py, ix1, py + 1, GRID);
        c.fill_rect(ix0 - tick as i64, py, ix0, py + 1, FRAME);
        let lx = left.saturating_sub(tick + s * 3 + text_width(label, s));
        draw_text(&mut c.rgb, w, lx, (py - th as i64 * 7 / 16).max(0) as usize, label, s, TEXT);
    }
    let mut label_end = i64::MIN;
    for (&v, label) in x_ticks.iter().zip(&x_labels) {
        let px = x.px(v).round() as i64;
        c.fill_rect(px, iy0, px + 1, iy1, GRID);
        c.fill_rect(px, iy1, px + 1, iy1 + tick as i64, FRAME);
        let lx = px - text_width(label, s) as i64 / 2;
        if lx > label_end + 2 * s as i64 && lx >= 0 {
            draw_text(&mut c.rgb, w, lx as usize, iy1 as usize + tick + 3 * s, label, s, TEXT);
            label_end = lx + text_width(label, s) as i64;
        }
    }
    c.stroke_rect(ix0, iy0, ix1, iy1, FRAME);
    if !chart.title.is_empty() {
        let tx = (w as i64 - text_width(&chart.title, title_s) as i64) / 2;
        draw_text(&mut c.rgb, w, tx.max(0) as usize, pad, &chart.title, title_s, TEXT);
    }
    if !chart.x_label.is_empty() {
        let lx = (ix0 + ix1 - text_width(&chart.x_label, s) as i64) / 2;
        draw_text(&mut c.rgb, w, lx.max(0) as usize, h - pad - th, &chart.x_label, s, TEXT);
    }
    if !chart.y_label.is_empty() {
        let ly = (iy0 + iy1 - text_width(&chart.y_label, s) as i64) / 2;
        draw_text_up(&mut c.rgb, w, pad, ly.max(0) as usize, &chart.y_label, s, TEXT);
    }

    // Series: error bars, then lines, then markers with a white halo, each series on top of
    // the previous ones.
    let (line_w, bar_w, cap, r) =
        (s as f64 + 0.5, s as f64 * 0.75 + 0.25, 3.0 * s as f64, 3.0 * s as f64);
    for (i, sr) in chart.series.iter().enumerate() {
        let ink = series_colour(i);
        let shape = Marker::ALL[i % Marker::ALL.len()];
        let mut pts = sr.points.clone();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let px: Vec<(f64, f64, f64, f64)> = pts
            .iter()
            .map(|&(vx, vy, sd)| (x.px(vx), y.px(vy), y.px(vy + sd), y.px(vy - sd)))
            .collect();
        // Bars snapped to pixel centres so that they stay crisp.
        for &(cx, _, top, bot) in px.iter().filter(|p| p.2 < p.3 - 0.5) {
            let (cx, top, bot) = (cx.round(), top.round(), bot.round());
            c.line((cx, top), (cx, bot), bar_w, ink);
            c.line((cx - cap, top), (cx + cap, top), bar_w, ink);
            c.line((cx - cap, bot), (cx + cap, bot), bar_w, ink);
        }
        for pair in px.windows(2) {
            c.line((pair[0].0, pair[0].1), (pair[1].0, pair[1].1), line_w, ink);
        }
        for &(cx, cy, ..) in &px {
            c.marker(shape, (cx, cy), r + s as f64, WHITE);
            c.marker(shape, (cx, cy), r, ink);
        }
    }

    // Legend in the corner of the plot that hides the fewest series pixels.
    let names: Vec<&str> = chart.series.iter().map(|sr| sr.name.as_str()).collect();
    let sample = 7 * cap as i64;
    let row_h = (th + 4 * s) as i64;
    let lw = pad as i64 * 2
        + sample
        + pad as i64
        + names.iter().map(|n| text_width(n, s) as i64).max().unwrap_or(0);
    let lh = pad as i64 + row_h * names.len() as i64;
    let gap = 2 * pad as i64;
    let corners = [
        (ix1 - gap - lw, iy0 + gap),
        (ix0 + gap, iy0 + gap),
        (ix1 - gap - lw, iy1 - gap - lh),
        (ix0 + gap, iy1 - gap - lh),
    ];
    let hidden = |&(lx, ly): &(i64, i64)| {
        let mut n = 0usize;
        for py in ly.max(0)..(ly + lh).min(h as i64) {
            for px in lx.max(0)..(lx + lw).min(w as i64) {
                n += usize::from(!matches!(
                    c.get(px as usize, py as usize),
                    Some(WHITE | GRID) | None
                ));
            }
        }
        n
    };
    let (lx, ly) = corners.iter().copied().min_by_key(hidden).unwrap_or(corners[0]);
    c.fill_rect(lx, ly, lx + lw, ly + lh, WHITE);
    c.stroke_rect(lx, ly, lx + lw, ly + lh, [170, 170, 170]);
    for (i, name) in names.iter().enumerate() {
        let ink = series_colour(i);
        let cy = (ly + pad as i64 / 2 + row_h * i as i64 + row_h / 2) as f64;
        let sx = (lx + pad as i64) as f64;
        c.line((sx, cy), (sx + sample as f64, cy), line_w, ink);
        c.marker(Marker::ALL[i % Marker::ALL.len()], (sx + sample as f64 / 2.0, cy), r, ink);
        let tx = (lx + 2 * pad as i64 + sample).max(0) as usize;
        draw_text(
            &mut c.rgb,
            w,
            tx,
            (cy as i64 - th as i64 * 7 / 16).max(0) as usize,
            name,
            s,
            TEXT,
        );
    }
    Ok((c, Drawn { x, y, legend: (lx, ly, lx + lw, ly + lh) }))
}

#[cfg(test)]
mod tests;
