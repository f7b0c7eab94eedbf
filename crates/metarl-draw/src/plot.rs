//! Line charts on [`Canvas`]: several series, each a mean line over a shaded spread band
//! (min-max, ±1 std, a confidence interval: whatever the caller puts in `lo` / `hi`), with
//! axes, "nice" ticks and numeric labels, a title, axis labels and a legend. Saved as PNG.
//!
//! No plotting crate: the study figures only need this much, and drawing in palette indices
//! keeps every picture to the colours of its legend.
//!
//! ```
//! use metarl_draw::plot::{LineChart, Series};
//! let chart = LineChart {
//!     title: "success vs iteration".into(),
//!     x_label: "PPO iteration".into(),
//!     y_label: "success rate".into(),
//!     series: vec![Series {
//!         name: "random init".into(),
//!         x: vec![0.0, 1.0, 2.0],
//!         mean: vec![0.0, 0.5, 0.9],
//!         lo: vec![0.0, 0.3, 0.8],
//!         hi: vec![0.0, 0.7, 1.0],
//!     }],
//!     y_range: Some((0.0, 1.0)),
//!     ..LineChart::default()
//! };
//! let canvas = chart.render().unwrap();
//! assert_eq!((canvas.width, canvas.height), (chart.width, chart.height));
//! ```

use crate::canvas::{self, Canvas};
use metarl_core::{Error, Result};
use std::path::Path;

/// One curve: `mean[i]` at `x[i]`, shaded between `lo[i]` and `hi[i]`. Non-finite values
/// leave a gap.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// Abscissae (increasing).
    pub x: Vec<f64>,
    /// The line.
    pub mean: Vec<f64>,
    /// Lower edge of the band.
    pub lo: Vec<f64>,
    /// Upper edge of the band.
    pub hi: Vec<f64>,
}

/// A line chart of several [`Series`].
#[derive(Clone, Debug, PartialEq)]
pub struct LineChart {
    /// Title above the plot.
    pub title: String,
    /// Label under the x axis.
    pub x_label: String,
    /// Label above the y axis (the font has no vertical text).
    pub y_label: String,
    /// The curves, drawn in order (bands first, then lines) with [`canvas::SERIES`] colours.
    pub series: Vec<Series>,
    /// Fixed x range; `None`: the data's.
    pub x_range: Option<(f64, f64)>,
    /// Fixed y range; `None`: the data's (bands included), with 3 % room above and below.
    pub y_range: Option<(f64, f64)>,
    /// Horizontal reference lines (value, label), e.g. a success threshold.
    pub h_lines: Vec<(f64, String)>,
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
}

impl Default for LineChart {
    fn default() -> Self {
        LineChart {
            title: String::new(),
            x_label: String::new(),
            y_label: String::new(),
            series: Vec::new(),
            x_range: None,
            y_range: None,
            h_lines: Vec::new(),
            width: 800,
            height: 500,
        }
    }
}

/// Where data coordinates land on the canvas: the plot rectangle and the axis ranges.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    /// Left edge of the plot area (px).
    pub left: f64,
    /// Right edge (px).
    pub right: f64,
    /// Top edge (px).
    pub top: f64,
    /// Bottom edge (px).
    pub bottom: f64,
    /// x range shown.
    pub x: (f64, f64),
    /// y range shown.
    pub y: (f64, f64),
}

impl Frame {
    /// Pixel position of the data point (x, y).
    pub fn to_px(&self, x: f64, y: f64) -> (f64, f64) {
        let u = (x - self.x.0) / (self.x.1 - self.x.0);
        let v = (y - self.y.0) / (self.y.1 - self.y.0);
        (
            self.left + u * (self.right - self.left),
            self.bottom - v * (self.bottom - self.top),
        )
    }

    /// Whether `v` lies in the x range shown (either way round: a range may be reversed).
    fn shows_x(&self, v: f64) -> bool {
        v >= self.x.0.min(self.x.1) && v <= self.x.0.max(self.x.1)
    }

    /// Whether `v` lies in the y range shown.
    fn shows_y(&self, v: f64) -> bool {
        v >= self.y.0.min(self.y.1) && v <= self.y.0.max(self.y.1)
    }
}

/// About `target` evenly spaced round tick values (steps of 1, 2 or 5 times a power of ten)
/// covering `[lo, hi]`, and the step.
pub fn nice_ticks(lo: f64, hi: f64, target: usize) -> (Vec<f64>, f64) {
    let span = hi - lo;
    if !(span.is_finite() && span > 0.0) {
        return (vec![lo], 1.0);
    }
    let raw = span / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw * (1.0 - 1e-9))
        .unwrap_or(10.0 * mag);
    let first = (lo / step - 1e-9).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    // Multiplying the index (rather than accumulating) keeps labels like 0.3 exact-looking.
    let ticks = (first..=last).map(|k| k as f64 * step).collect();
    (ticks, step)
}

/// A tick label with as many decimals as the step needs.
pub fn tick_label(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10().floor()) as usize
    };
    let s = format!("{v:.decimals$}");
    // "-0" and "-0.0" read as a bug on an axis.
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        s.trim_start_matches('-').to_string()
    } else {
        s
    }
}

const TITLE_SCALE: i64 = 2;
const TEXT_SCALE: i64 = 1;
/// Height of a line of 5x7 text at `scale`, with spacing.
fn line_h(scale: i64) -> i64 {
    9 * scale
}

impl LineChart {
    fn check(&self) -> Result<()> {
        if self.width < 200 || self.height < 150 {
            return Err(Error::invalid(
                "chart size",
                format!("{}x{}", self.width, self.height),
                "at least 200x150 pixels",
            ));
        }
        for s in &self.series {
            let n = s.x.len();
            if s.mean.len() != n || s.lo.len() != n || s.hi.len() != n {
                return Err(Error::Usage(format!(
                    "chart series `{}`: x, mean, lo and hi must have the same length (got {}, {}, {}, {})",
                    s.name,
                    n,
                    s.mean.len(),
                    s.lo.len(),
                    s.hi.len()
                )));
            }
        }
        Ok(())
    }

    /// Data range of the x values and of the y values (lines and bands).
    fn data_ranges(&self) -> ((f64, f64), (f64, f64)) {
        let fold = |it: &mut dyn Iterator<Item = f64>| {
            it.filter(|v| v.is_finite())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                    (a.min(v), b.max(v))
                })
        };
        let xs = fold(&mut self.series.iter().flat_map(|s| s.x.iter().copied()));
        let ys = fold(&mut self.series.iter().flat_map(|s| {
            s.mean
                .iter()
                .chain(&s.lo)
                .chain(&s.hi)
                .copied()
                .chain(self.h_lines.iter().map(|h| h.0))
        }));
        let widen = |(a, b): (f64, f64)| {
            if !(a.is_finite() && b.is_finite()) {
                (0.0, 1.0)
            } else if a == b {
                (a - 0.5, b + 0.5)
            } else {
                (a, b)
            }
        };
        // A little room above and below, so a curve at its extreme is not hidden by the frame.
        let (lo, hi) = widen(ys);
        let pad = (hi - lo) * 0.03;
        (widen(xs), (lo - pad, hi + pad))
    }

    /// The plot rectangle and axis ranges this chart will use.
    pub fn frame(&self) -> Frame {
        let (dx, dy) = self.data_ranges();
        let x = self.x_range.unwrap_or(dx);
        let y = self.y_range.unwrap_or(dy);
        let legend_w = self
            .series
            .iter()
            .map(|s| Canvas::text_width(&s.name, TEXT_SCALE))
            .max()
            .unwrap_or(0);
        let (yt, ys) = nice_ticks(y.0, y.1, 6);
        let label_w = yt
            .iter()
            .map(|v| Canvas::text_width(&tick_label(*v, ys), TEXT_SCALE))
            .max()
            .unwrap_or(0);
        let left = (label_w + 18) as f64;
        let right = if self.series.is_empty() {
            self.width as f64 - 20.0
        } else {
            // Legend to the right of the plot: a swatch, a gap, the name.
            self.width as f64 - (legend_w + 46) as f64
        };
        let top = (line_h(TITLE_SCALE) + line_h(TEXT_SCALE) + 16) as f64;
        let bottom = self.height as f64 - (2 * line_h(TEXT_SCALE) + 14) as f64;
        Frame {
            left,
            right: right.max(left + 50.0),
            top,
            bottom: bottom.max(top + 50.0),
            x,
            y,
        }
    }

    /// Draws the chart: the grid under everything, the data clipped to the plot rectangle,
    /// then the axes and the text over it.
    pub fn render(&self) -> Result<Canvas> {
        self.check()?;
        let mut c = Canvas::new(self.width, self.height, canvas::BG);
        let f = self.frame();
        // Grid and tick labels first, so data is drawn over them.
        draw_grid(&mut c, &f);
        // Everything data-driven is clipped to the plot rectangle: drawn on a copy, then only
        // the rectangle is copied back, so a band or line leaving the range never covers the
        // tick labels.
        let mut plot = c.clone();
        self.draw_bands(&mut plot, &f);
        self.draw_h_lines(&mut plot, &f);
        self.draw_lines(&mut plot, &f);
        self.copy_plot_area(&mut c, &plot, &f);
        // Axes, labels, legend.
        c.line((f.left, f.bottom), (f.right, f.bottom), 1.0, canvas::INK);
        c.line((f.left, f.top), (f.left, f.bottom), 1.0, canvas::INK);
        self.draw_h_line_labels(&mut c, &f);
        self.draw_titles(&mut c, &f);
        self.draw_legend(&mut c, &f);
        Ok(c)
    }

    /// The spread bands of every series (all before any line, so no band hides a line), one
    /// quadrilateral of two triangles per pair of neighbouring points with finite values.
    fn draw_bands(&self, plot: &mut Canvas, f: &Frame) {
        for (k, s) in self.series.iter().enumerate() {
            let band = canvas::SERIES_BAND[k % canvas::SERIES_BAND.len()];
            for i in 1..s.x.len() {
                let vals = [
                    s.x[i - 1],
                    s.x[i],
                    s.lo[i - 1],
                    s.lo[i],
                    s.hi[i - 1],
                    s.hi[i],
                ];
                if vals.iter().any(|v| !v.is_finite()) {
                    continue;
                }
                let a = f.to_px(s.x[i - 1], s.lo[i - 1]);
                let bb = f.to_px(s.x[i], s.lo[i]);
                let cc = f.to_px(s.x[i], s.hi[i]);
                let d = f.to_px(s.x[i - 1], s.hi[i - 1]);
                plot.fill_triangle([a, bb, cc], band);
                plot.fill_triangle([a, cc, d], band);
            }
        }
    }

    /// The horizontal reference lines, dashed across the plot (their labels come later, over
    /// the data: [`LineChart::draw_h_line_labels`]).
    fn draw_h_lines(&self, plot: &mut Canvas, f: &Frame) {
        for (v, _) in &self.h_lines {
            if v.is_finite() {
                let (_, py) = f.to_px(f.x.0, *v);
                dashed(plot, (f.left, py), (f.right, py), canvas::GRID);
            }
        }
    }

    /// The mean line of every series, broken where a value is not finite.
    fn draw_lines(&self, plot: &mut Canvas, f: &Frame) {
        for (k, s) in self.series.iter().enumerate() {
            let col = canvas::SERIES[k % canvas::SERIES.len()];
            let finite = |i: usize| s.x[i].is_finite() && s.mean[i].is_finite();
            for i in 1..s.x.len() {
                if finite(i - 1) && finite(i) {
                    plot.line(
                        f.to_px(s.x[i - 1], s.mean[i - 1]),
                        f.to_px(s.x[i], s.mean[i]),
                        2.0,
                        col,
                    );
                }
            }
            // A lone finite point between gaps would otherwise be invisible.
            for i in 0..s.x.len() {
                let alone = finite(i)
                    && (i == 0 || !finite(i - 1))
                    && (i + 1 == s.x.len() || !finite(i + 1));
                if alone {
                    let (px, py) = f.to_px(s.x[i], s.mean[i]);
                    plot.fill_rect(
                        px as i64 - 2,
                        py as i64 - 2,
                        px as i64 + 3,
                        py as i64 + 3,
                        col,
                    );
                }
            }
        }
    }

    /// Copies the plot rectangle of `plot` (the data drawn over the grid) into `c`.
    fn copy_plot_area(&self, c: &mut Canvas, plot: &Canvas, f: &Frame) {
        let (x0, y0) = (f.left.round() as usize, f.top.round() as usize);
        let x1 = (f.right.round() as usize + 1).min(self.width);
        let y1 = (f.bottom.round() as usize).min(self.height);
        for y in y0..y1 {
            for x in x0..x1 {
                let i = y * self.width + x;
                c.pixels[i] = plot.pixels[i];
            }
        }
    }

    /// The labels of the reference lines that fall inside the y range, just above each line.
    fn draw_h_line_labels(&self, c: &mut Canvas, f: &Frame) {
        for (v, label) in &self.h_lines {
            if v.is_finite() && f.shows_y(*v) {
                let (_, py) = f.to_px(f.x.0, *v);
                c.text(
                    f.left as i64 + 4,
                    py as i64 - 10,
                    label,
                    TEXT_SCALE,
                    canvas::GRID,
                );
            }
        }
    }

    /// The title above the plot, the y label over the y axis and the x label under the plot.
    fn draw_titles(&self, c: &mut Canvas, f: &Frame) {
        // A title too wide for the picture is drawn small rather than cut off at both ends.
        let mut title_scale = TITLE_SCALE;
        if Canvas::text_width(&self.title, title_scale) > self.width as i64 - 8 {
            title_scale = TEXT_SCALE;
        }
        let tw = Canvas::text_width(&self.title, title_scale);
        c.text(
            (self.width as i64 - tw) / 2,
            8,
            &self.title,
            title_scale,
            canvas::INK,
        );
        c.text(
            8,
            f.top as i64 - line_h(TEXT_SCALE) - 4,
            &self.y_label,
            TEXT_SCALE,
            canvas::INK,
        );
        // Centred under the plot, but kept inside the picture when longer than the plot.
        let xw = Canvas::text_width(&self.x_label, TEXT_SCALE);
        let x0 = ((f.left + f.right) / 2.0) as i64 - xw / 2;
        c.text(
            x0.min(self.width as i64 - xw - 4).max(4),
            self.height as i64 - line_h(TEXT_SCALE) - 4,
            &self.x_label,
            TEXT_SCALE,
            canvas::INK,
        );
    }

    /// The legend right of the plot (where [`LineChart::frame`] left room for it): per series
    /// a swatch of its band with its line through the middle, then its name.
    fn draw_legend(&self, c: &mut Canvas, f: &Frame) {
        for (k, s) in self.series.iter().enumerate() {
            let y = f.top as i64 + 4 + k as i64 * (line_h(TEXT_SCALE) + 6);
            let x = f.right as i64 + 12;
            c.fill_rect(
                x,
                y - 1,
                x + 20,
                y + 9,
                canvas::SERIES_BAND[k % canvas::SERIES_BAND.len()],
            );
            c.fill_rect(
                x,
                y + 3,
                x + 20,
                y + 5,
                canvas::SERIES[k % canvas::SERIES.len()],
            );
            c.text(x + 26, y, &s.name, TEXT_SCALE, canvas::INK);
        }
    }

    /// Renders and saves as PNG (atomically).
    pub fn save_png(&self, path: &Path) -> Result<()> {
        self.render()?.save_png(path)
    }
}

/// The grid lines, tick marks and tick labels of both axes, at the "nice" ticks inside the
/// ranges.
fn draw_grid(c: &mut Canvas, f: &Frame) {
    let (l, r, t, b) = (f.left, f.right, f.top, f.bottom);
    let (yt, ys) = nice_ticks(f.y.0, f.y.1, 6);
    for v in yt.iter().copied().filter(|v| f.shows_y(*v)) {
        let (_, py) = f.to_px(f.x.0, v);
        c.line((l, py), (r, py), 1.0, canvas::LIGHT_GRID);
        c.line((l - 5.0, py), (l, py), 1.0, canvas::INK);
        let s = tick_label(v, ys);
        let w = Canvas::text_width(&s, TEXT_SCALE);
        c.text(l as i64 - 8 - w, py as i64 - 3, &s, TEXT_SCALE, canvas::INK);
    }
    let (xt, xs) = nice_ticks(f.x.0, f.x.1, 8);
    for v in xt.iter().copied().filter(|v| f.shows_x(*v)) {
        let (px, _) = f.to_px(v, f.y.0);
        c.line((px, t), (px, b), 1.0, canvas::LIGHT_GRID);
        c.line((px, b), (px, b + 5.0), 1.0, canvas::INK);
        let s = tick_label(v, xs);
        let w = Canvas::text_width(&s, TEXT_SCALE);
        c.text(px as i64 - w / 2, b as i64 + 9, &s, TEXT_SCALE, canvas::INK);
    }
}

/// A 1-pixel dashed line (6 on, 4 off).
fn dashed(c: &mut Canvas, a: (f64, f64), b: (f64, f64), color: u8) {
    let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
    let mut s = 0.0;
    while s < len {
        let e = (s + 6.0).min(len);
        let p = |u: f64| (a.0 + (b.0 - a.0) * u / len, a.1 + (b.1 - a.1) * u / len);
        c.line(p(s), p(e), 1.0, color);
        s += 10.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chart() -> LineChart {
        LineChart {
            title: "t".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            series: vec![
                Series {
                    name: "flat".into(),
                    x: vec![0.0, 10.0],
                    mean: vec![0.5, 0.5],
                    lo: vec![0.25, 0.25],
                    hi: vec![0.75, 0.75],
                },
                Series {
                    name: "rising".into(),
                    x: vec![0.0, 10.0],
                    mean: vec![0.0, 1.0],
                    lo: vec![0.0, 1.0],
                    hi: vec![0.0, 1.0],
                },
            ],
            y_range: Some((0.0, 1.0)),
            ..LineChart::default()
        }
    }

    fn at(c: &Canvas, p: (f64, f64)) -> u8 {
        c.pixels[p.1 as usize * c.width + p.0 as usize]
    }

    #[test]
    fn points_land_on_their_pixels_with_the_band_between_lo_and_hi() {
        let ch = chart();
        let c = ch.render().unwrap();
        let f = ch.frame();
        // The flat mean line at (3, 0.5), off the grid lines (x ticks every 2), in the first series colour.
        assert_eq!(at(&c, f.to_px(3.0, 0.5)), canvas::SERIES[0]);
        // Inside the band but off the line: the band tint; above hi and below lo: background.
        assert_eq!(at(&c, f.to_px(3.0, 0.65)), canvas::SERIES_BAND[0]);
        assert_eq!(at(&c, f.to_px(3.0, 0.35)), canvas::SERIES_BAND[0]);
        assert_eq!(at(&c, f.to_px(3.0, 0.85)), canvas::BG);
        assert_eq!(at(&c, f.to_px(3.0, 0.15)), canvas::BG);
        // The second series goes through (7, 0.7) in its own colour, drawn over the band.
        assert_eq!(at(&c, f.to_px(7.0, 0.7)), canvas::SERIES[1]);
        // The data range maps to the plot rectangle's corners.
        assert_eq!(f.to_px(0.0, 0.0), (f.left, f.bottom));
        assert_eq!(f.to_px(10.0, 1.0), (f.right, f.top));
        // Without a fixed range the data's extremes sit just inside the frame.
        let free = LineChart {
            y_range: None,
            ..chart()
        }
        .frame();
        assert!((free.y.0 + 0.03).abs() < 1e-12 && (free.y.1 - 1.03).abs() < 1e-12);
        // The legend swatches carry the series colours.
        assert!(c.pixels.contains(&canvas::SERIES[1]));
        assert!(c.pixels[..].iter().filter(|&&p| p == canvas::INK).count() > 100);
    }

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        let (t, s) = nice_ticks(0.0, 1.0, 6);
        assert_eq!(s, 0.2);
        assert_eq!(t.len(), 6);
        assert_eq!(tick_label(t[3], s), "0.6");
        let (t, s) = nice_ticks(0.0, 400.0, 8);
        assert_eq!(s, 50.0);
        assert_eq!((t[0], t[8]), (0.0, 400.0));
        assert_eq!(tick_label(-0.0, 0.1), "0.0");
    }

    #[test]
    fn long_titles_and_labels_stay_whole_in_the_picture() {
        let mut ch = chart();
        ch.title = "W".repeat(70); // 840 px at the title scale, the chart is 800 wide
        let c = ch.render().unwrap();
        let ink: Vec<usize> = (8..8 + 7 * TITLE_SCALE as usize)
            .flat_map(|y| (0..c.width).map(move |x| (x, y)))
            .filter(|&(x, y)| c.pixels[y * c.width + x] == canvas::INK)
            .map(|(x, _)| x)
            .collect();
        let (lo, hi) = (ink.iter().min().unwrap(), ink.iter().max().unwrap());
        assert!(*lo > 8 && *hi < c.width - 8, "title spans x {lo}..{hi}");
        // A title that fits keeps the large scale: 6 glyphs of 12 px.
        ch.title = "WWWWWW".into();
        let c = ch.render().unwrap();
        let row = 8 * c.width;
        let xs: Vec<usize> = (0..c.width)
            .filter(|&x| c.pixels[row + x] == canvas::INK)
            .collect();
        assert!(xs.last().unwrap() - xs.first().unwrap() > 6 * 6, "{xs:?}");
        // So does an x-axis label longer than the plot is wide.
        ch.x_label = "W".repeat(120);
        let c = ch.render().unwrap();
        let rows = c.height - 11..c.height - 4;
        let ink: Vec<usize> = rows
            .flat_map(|y| (0..c.width).map(move |x| (x, y)))
            .filter(|&(x, y)| c.pixels[y * c.width + x] == canvas::INK)
            .map(|(x, _)| x)
            .collect();
        let (lo, hi) = (ink.iter().min().unwrap(), ink.iter().max().unwrap());
        assert!(*lo >= 4 && hi - lo > 700, "x label spans x {lo}..{hi}");
    }

    #[test]
    fn mismatched_series_are_rejected() {
        let mut ch = chart();
        ch.series[0].lo.pop();
        let e = ch.render().unwrap_err().to_string();
        assert!(e.contains("flat"), "{e}");
    }
}
