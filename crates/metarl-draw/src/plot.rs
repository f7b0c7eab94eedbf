//! Line charts drawn with plotters: several series, each a mean line over a translucent spread
//! band (min-max, ±1 std, a confidence interval: whatever the caller puts in `lo` / `hi`), with
//! round ticks labelled as people write them (`200k`, `1M`, `0.25`), a short rotated y label,
//! a legend under the plot that wraps instead of clipping, and the long caption below it all.
//!
//! Every figure is written twice: an SVG (for papers) and a PNG at twice the nominal size (for
//! screens); both come from the same drawing code, only the backend differs. Text is the
//! embedded [`crate::font`], so nothing depends on the machine's fonts.
//!
//! ```
//! use metarl_draw::plot::{LineChart, Series};
//! let chart = LineChart {
//!     title: "Success vs iteration".into(),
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
//! let (w, h, rgb) = metarl_draw::plot::render_rgb(&[chart.clone()], 2).unwrap();
//! assert_eq!((w, h), (2 * chart.width, 2 * chart.height));
//! assert_eq!(rgb.len(), (w * h * 3) as usize);
//! ```

use crate::font;
use metarl_core::{Error, Result};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::ops::Range;
use std::path::{Path, PathBuf};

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
    /// Short label along the y axis (drawn rotated); the long explanation goes in `caption`.
    pub y_label: String,
    /// What the curves and bands are, in a sentence or two, wrapped under the legend.
    pub caption: String,
    /// The curves, in legend order, each in its own colour, line style and marker.
    pub series: Vec<Series>,
    /// Fixed x range; `None`: the data's.
    pub x_range: Option<(f64, f64)>,
    /// Fixed y range; `None`: the data's (bands included), with 3 % room above and below.
    pub y_range: Option<(f64, f64)>,
    /// Horizontal reference lines (value, label), e.g. a success threshold.
    pub h_lines: Vec<(f64, String)>,
    /// Nominal width in pixels (the SVG's; the PNG is twice as large).
    pub width: u32,
    /// Nominal height in pixels.
    pub height: u32,
}

impl Default for LineChart {
    fn default() -> Self {
        LineChart {
            title: String::new(),
            x_label: String::new(),
            y_label: String::new(),
            caption: String::new(),
            series: Vec::new(),
            x_range: None,
            y_range: None,
            h_lines: Vec::new(),
            width: 800,
            height: 500,
        }
    }
}

/// Line colours (Tableau 10's first eight), in legend order.
pub const COLORS: [(u8, u8, u8); 8] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
];
/// Opacity of a spread band: low enough that two overlapping bands both stay visible.
pub const BAND_ALPHA: f64 = 0.18;

/// The marker of series `k` (cycled), so curves differ in greyscale too.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Marker {
    /// Filled circle.
    Circle,
    /// Filled triangle.
    Triangle,
    /// Filled square.
    Square,
    /// Diagonal cross.
    Cross,
    /// Hollow circle.
    Ring,
}
const MARKERS: [Marker; 5] = [
    Marker::Circle,
    Marker::Triangle,
    Marker::Square,
    Marker::Cross,
    Marker::Ring,
];
/// Dash patterns (dash, gap) in nominal pixels; `None` is a solid line.
const DASHES: [Option<(u32, u32)>; 3] = [None, Some((9, 4)), Some((3, 3))];

/// An RGB colour.
pub type Rgb = (u8, u8, u8);
/// A dash pattern (dash, gap) in nominal pixels; `None` is a solid line.
pub type Dash = Option<(u32, u32)>;
/// A text box `(x0, y0, x1, y1)` in nominal pixels.
pub type TextBox = (f64, f64, f64, f64);

/// How series `k` is drawn: colour, dash pattern and marker.
pub fn style_of(k: usize) -> (Rgb, Dash, Marker) {
    (
        COLORS[k % COLORS.len()],
        DASHES[k % DASHES.len()],
        MARKERS[k % MARKERS.len()],
    )
}

/// Round tick values covering `[lo, hi]`: the smallest step of 1, 2, 2.5 or 5 times a power
/// of ten that gives at most `max_ticks` ticks, and that step.
pub fn nice_ticks(lo: f64, hi: f64, max_ticks: usize) -> (Vec<f64>, f64) {
    let span = hi - lo;
    if !(span.is_finite() && span > 0.0) {
        return (vec![lo], 1.0);
    }
    let max_ticks = max_ticks.max(2);
    let mut mag = 10f64.powf((span / max_ticks as f64).log10().floor() - 1.0);
    loop {
        for m in [1.0, 2.0, 2.5, 5.0] {
            let step = m * mag;
            let first = (lo / step - 1e-9).ceil() as i64;
            let last = (hi / step + 1e-9).floor() as i64;
            if (last - first + 1) as usize <= max_ticks {
                // Multiplying the index (rather than accumulating) keeps labels exact.
                return ((first..=last).map(|k| k as f64 * step).collect(), step);
            }
        }
        mag *= 10.0;
    }
}

/// A tick label as people write it: `0`, `0.25`, `950`, `2.5k`, `200k`, `1M`, `1.25M`, with
/// as many decimals as the axis' `step` needs in the value's unit (never `-0`).
pub fn tick_label(v: f64, step: f64) -> String {
    let (unit, suffix) = if v.abs() >= 999_999.5 {
        (1e6, "M")
    } else if v.abs() >= 999.5 {
        (1e3, "k")
    } else {
        (1.0, "")
    };
    let scaled_step = (step / unit).abs();
    let decimals = if scaled_step >= 1.0 || scaled_step == 0.0 {
        0
    } else {
        // The step's own decimals, e.g. 0.25 -> 2 (a little slack for 0.1 + float noise).
        (1..=9)
            .find(|&d| {
                let p = 10f64.powi(d);
                ((scaled_step * p).round() - scaled_step * p).abs() < 1e-6
            })
            .unwrap_or(9) as usize
    };
    let mut s = format!("{:.decimals$}", v / unit);
    if s.contains('.') {
        s = s.trim_end_matches('0').trim_end_matches('.').to_string();
    }
    if s == "-0" {
        s = "0".into();
    }
    if s == "0" {
        return s;
    }
    s + suffix
}

/// An axis whose grid lines and labels sit exactly at [`nice_ticks`] (plotters' own key
/// points know nothing of our label format).
#[derive(Clone, Debug)]
struct TickedAxis {
    range: Range<f64>,
    ticks: Vec<f64>,
    step: f64,
}

impl TickedAxis {
    fn new(lo: f64, hi: f64, max_ticks: usize) -> Self {
        let (ticks, step) = nice_ticks(lo, hi, max_ticks);
        let inside = ticks
            .into_iter()
            .filter(|t| *t >= lo.min(hi) - 1e-9 * step && *t <= lo.max(hi) + 1e-9 * step)
            .collect();
        TickedAxis {
            range: lo..hi,
            ticks: inside,
            step,
        }
    }
}

impl Ranged for TickedAxis {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;
    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        let u = (value - self.range.start) / (self.range.end - self.range.start);
        (f64::from(limit.0) + u * f64::from(limit.1 - limit.0)).round() as i32
    }
    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        // Only the bold grid: light lines between ticks would be clutter.
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.ticks.clone()
        }
    }
    fn range(&self) -> Range<f64> {
        self.range.clone()
    }
}

/// Where the legend entries and caption lines go, in nominal pixels: computed before drawing so
/// that the plot gets exactly the room the text leaves (and tests can check nothing clips).
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// Per series: the text box of its legend name `(x0, y0, x1, y1)`, and its name's lines.
    pub legend: Vec<(TextBox, Vec<String>)>,
    /// Caption lines and the y of the top of the first.
    pub caption: (Vec<String>, f64),
    /// Height left for the plot (title, axes and their labels included).
    pub plot_height: f64,
}

const TITLE_SIZE: f64 = 17.0;
const LABEL_SIZE: f64 = 14.0;
const TICK_SIZE: f64 = 12.5;
const LEGEND_SIZE: f64 = 12.5;
const CAPTION_SIZE: f64 = 11.5;
const SWATCH_W: f64 = 34.0;
const PAD: f64 = 10.0;
/// Room between the x-axis label and the legend.
const LEGEND_GAP: f64 = 8.0;

impl LineChart {
    fn check(&self) -> Result<()> {
        if self.width < 300 || self.height < 200 {
            return Err(Error::invalid(
                "chart size",
                format!("{}x{}", self.width, self.height),
                "at least 300x200 pixels",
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

    /// The x and y ranges shown.
    pub fn ranges(&self) -> ((f64, f64), (f64, f64)) {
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
        (
            self.x_range.unwrap_or(widen(xs)),
            self.y_range.unwrap_or((lo - pad, hi + pad)),
        )
    }

    /// The legend flows left to right under the plot and wraps to a new row when an entry
    /// does not fit; a name wider than the whole chart is itself broken into lines.
    pub fn layout(&self) -> Layout {
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        let line_h = LEGEND_SIZE * 1.35;
        let max_text = w - 2.0 * PAD - SWATCH_W - 6.0;
        let entries: Vec<Vec<String>> = self
            .series
            .iter()
            .map(|s| font::wrap(&s.name, LEGEND_SIZE, max_text))
            .collect();
        let caption = font::wrap(&self.caption, CAPTION_SIZE, w - 2.0 * PAD);
        let caption_h = caption.len() as f64 * CAPTION_SIZE * 1.3;
        // First pass: rows of (entry, x, text width), each with its height.
        type Row = (Vec<(usize, f64, f64)>, f64);
        let mut rows: Vec<Row> = Vec::new();
        let mut x = PAD;
        for (k, lines) in entries.iter().enumerate() {
            let text_w = lines
                .iter()
                .map(|l| font::text_width(l, LEGEND_SIZE))
                .fold(0.0, f64::max);
            let entry_w = SWATCH_W + 6.0 + text_w;
            if rows.is_empty() || x + entry_w > w - PAD {
                rows.push((Vec::new(), 0.0));
                x = PAD;
            }
            let row = rows.last_mut().expect("a row was just pushed");
            row.0.push((k, x, text_w));
            row.1 = row.1.max(lines.len() as f64 * line_h);
            x += entry_w + 18.0;
        }
        let legend_h: f64 = LEGEND_GAP + rows.iter().map(|r| r.1 + 4.0).sum::<f64>();
        let plot_height = (h - legend_h - caption_h - PAD).max(h * 0.4);
        let mut legend = vec![((0.0, 0.0, 0.0, 0.0), Vec::new()); entries.len()];
        let mut y = plot_height + LEGEND_GAP;
        for (row, row_h) in rows {
            for (k, x, text_w) in row {
                let x0 = x + SWATCH_W + 6.0;
                let box_h = entries[k].len() as f64 * line_h;
                legend[k] = ((x0, y, x0 + text_w, y + box_h), entries[k].clone());
            }
            y += row_h + 4.0;
        }
        Layout {
            legend,
            caption: (caption, y + 4.0),
            plot_height,
        }
    }
}

/// Maps a plotters error (generic over the backend's) to ours.
fn chart_err(e: impl std::fmt::Display) -> Error {
    Error::Other(format!("chart: {e}"))
}

/// Draws `charts` side by side on `root`, every length multiplied by `scale`.
fn draw_all<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    charts: &[LineChart],
    scale: f64,
) -> Result<()> {
    root.fill(&WHITE).map_err(chart_err)?;
    let panels = root.split_evenly((1, charts.len().max(1)));
    for (chart, area) in charts.iter().zip(&panels) {
        draw_chart(area, chart, scale)?;
    }
    root.present().map_err(chart_err)
}

/// One chart: axes and grid, bands, reference lines, mean lines with markers, then the legend
/// and caption under it.
fn draw_chart<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    ch: &LineChart,
    s: f64,
) -> Result<()> {
    let layout = ch.layout();
    let (plot_area, _) = area.split_vertically((layout.plot_height * s).round() as i32);
    let ((x0, x1), (y0, y1)) = ch.ranges();
    let x_axis = TickedAxis::new(x0, x1, 8);
    let y_axis = TickedAxis::new(y0, y1, 8);
    let (xs, ys) = (x_axis.step, y_axis.step);
    let y_label_w = y_axis
        .ticks
        .iter()
        .map(|v| font::text_width(&tick_label(*v, ys), TICK_SIZE))
        .fold(0.0, f64::max);
    draw_title(area, ch, s)?;
    let mut chart = ChartBuilder::on(&plot_area)
        .margin_top((PAD + TITLE_SIZE * 1.6) * s)
        .margin_right(2.0 * PAD * s)
        .margin_left(PAD * s)
        .x_label_area_size((LABEL_SIZE + TICK_SIZE + 16.0) * s)
        .y_label_area_size((y_label_w + LABEL_SIZE + 20.0) * s)
        .build_cartesian_2d(x_axis, y_axis)
        .map_err(chart_err)?;
    let tick_font = (font::FAMILY, TICK_SIZE * s).into_font().color(&BLACK);
    let label_font = (font::FAMILY, LABEL_SIZE * s).into_font().color(&BLACK);
    chart
        .configure_mesh()
        .x_label_formatter(&|v| tick_label(*v, xs))
        .y_label_formatter(&|v| tick_label(*v, ys))
        .x_label_style(tick_font.clone())
        .y_label_style(tick_font)
        .x_desc(ch.x_label.as_str())
        .y_desc(ch.y_label.as_str())
        .axis_desc_style(label_font)
        .bold_line_style(RGBColor(225, 225, 225).stroke_width(px(1.0, s)))
        .axis_style(RGBColor(60, 60, 60).stroke_width(px(1.0, s)))
        .set_all_tick_mark_size(px(4.0, s))
        .draw()
        .map_err(chart_err)?;
    let clamp = ClampTo {
        x: (x0, x1),
        y: (y0, y1),
    };
    for (k, series) in ch.series.iter().enumerate() {
        draw_band(&mut chart, series, k, &clamp)?;
    }
    draw_h_lines(&mut chart, ch, &clamp, s)?;
    for (k, series) in ch.series.iter().enumerate() {
        draw_line(&mut chart, series, k, &clamp, s)?;
    }
    draw_legend(area, &layout, s)?;
    draw_caption(area, &layout, s)
}

/// The title centred above the plot, in a smaller size if it would not fit the width.
fn draw_title<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    ch: &LineChart,
    s: f64,
) -> Result<()> {
    let room = f64::from(ch.width) - 2.0 * PAD;
    let size = TITLE_SIZE.min(TITLE_SIZE * room / font::text_width(&ch.title, TITLE_SIZE).max(1.0));
    let style = (font::FAMILY, size * s)
        .into_font()
        .color(&BLACK)
        .pos(Pos::new(HPos::Center, VPos::Top));
    let x = (f64::from(ch.width) / 2.0 * s).round() as i32;
    area.draw(&Text::new(
        ch.title.clone(),
        (x, (PAD * s).round() as i32),
        style,
    ))
    .map_err(chart_err)
}

/// A stroke width in backend pixels, at least one.
fn px(v: f64, s: f64) -> u32 {
    (v * s).round().max(1.0) as u32
}

/// Clamps points into the shown ranges, so nothing is drawn over the axes.
struct ClampTo {
    x: (f64, f64),
    y: (f64, f64),
}

impl ClampTo {
    fn at(&self, x: f64, y: f64) -> (f64, f64) {
        let c = |v: f64, (a, b): (f64, f64)| v.clamp(a.min(b), a.max(b));
        (c(x, self.x), c(y, self.y))
    }
}

type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<TickedAxis, TickedAxis>>;

/// Runs of consecutive indices at which all of `vals` are finite.
fn finite_runs(n: usize, finite: impl Fn(usize) -> bool) -> Vec<Range<usize>> {
    let mut runs = Vec::new();
    let mut start = None;
    for i in 0..=n {
        match (i < n && finite(i), start) {
            (true, None) => start = Some(i),
            (false, Some(a)) => {
                runs.push(a..i);
                start = None;
            }
            _ => {}
        }
    }
    runs
}

/// The spread band of one series: a translucent polygon per run of finite points.
fn draw_band<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    s: &Series,
    k: usize,
    clamp: &ClampTo,
) -> Result<()> {
    let (rgb, _, _) = style_of(k);
    let fill = RGBColor(rgb.0, rgb.1, rgb.2).mix(BAND_ALPHA).filled();
    let ok = |i: usize| s.x[i].is_finite() && s.lo[i].is_finite() && s.hi[i].is_finite();
    for run in finite_runs(s.x.len(), ok) {
        if run.len() < 2 {
            continue;
        }
        let upper = run.clone().map(|i| clamp.at(s.x[i], s.hi[i]));
        let lower = run.clone().rev().map(|i| clamp.at(s.x[i], s.lo[i]));
        let pts: Vec<(f64, f64)> = upper.chain(lower).collect();
        chart
            .draw_series(std::iter::once(Polygon::new(pts, fill)))
            .map_err(chart_err)?;
    }
    Ok(())
}

/// The reference lines, dashed grey across the plot, each labelled just above its left end.
fn draw_h_lines<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    ch: &LineChart,
    clamp: &ClampTo,
    s: f64,
) -> Result<()> {
    let grey = RGBColor(110, 110, 110);
    for (v, label) in &ch.h_lines {
        let (lo, hi) = (clamp.y.0.min(clamp.y.1), clamp.y.0.max(clamp.y.1));
        if !(v.is_finite() && *v >= lo && *v <= hi) {
            continue;
        }
        let line = [(clamp.x.0, *v), (clamp.x.1, *v)];
        chart
            .draw_series(DashedLineSeries::new(
                line,
                px(6.0, s),
                px(4.0, s),
                grey.stroke_width(px(1.0, s)),
            ))
            .map_err(chart_err)?;
        let font = (font::FAMILY, TICK_SIZE * s).into_font().color(&grey);
        let offset = (px(4.0, s) as i32, -(px(TICK_SIZE + 3.0, s) as i32));
        let label = EmptyElement::at((clamp.x.0, *v)) + Text::new(label.clone(), offset, font);
        chart
            .draw_series(std::iter::once(label))
            .map_err(chart_err)?;
    }
    Ok(())
}

/// One series' mean line in its dash pattern, with its marker at about ten evenly spaced
/// points (a lone finite point between gaps is a marker alone).
fn draw_line<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    s: &Series,
    k: usize,
    clamp: &ClampTo,
    scale: f64,
) -> Result<()> {
    let (rgb, dash, marker) = style_of(k);
    let color = RGBColor(rgb.0, rgb.1, rgb.2);
    let stroke = color.stroke_width(px(2.0, scale));
    let ok = |i: usize| s.x[i].is_finite() && s.mean[i].is_finite();
    for run in finite_runs(s.x.len(), ok) {
        let pts: Vec<(f64, f64)> = run.clone().map(|i| clamp.at(s.x[i], s.mean[i])).collect();
        match dash {
            None => chart.draw_series(LineSeries::new(pts.clone(), stroke)),
            Some((on, off)) => chart.draw_series(DashedLineSeries::new(
                pts.clone(),
                px(f64::from(on), scale),
                px(f64::from(off), scale),
                stroke,
            )),
        }
        .map_err(chart_err)?;
    }
    let finite: Vec<usize> = (0..s.x.len()).filter(|&i| ok(i)).collect();
    let every = finite.len().div_ceil(10).max(1);
    // Offsetting each series' markers keeps markers of overlapping lines apart.
    let shift = (k * every / 3) % every;
    let at: Vec<(f64, f64)> = finite
        .iter()
        .skip(shift)
        .step_by(every)
        .map(|&i| clamp.at(s.x[i], s.mean[i]))
        .collect();
    for p in at {
        draw_marker(chart.plotting_area(), p, marker, color, scale)?;
    }
    Ok(())
}

/// One marker centred on `at` (in the area's own coordinates), as pixel offsets around it so
/// it keeps its shape whatever the axes' scales.
fn draw_marker<DB: DrawingBackend, CT: CoordTranslate>(
    area: &DrawingArea<DB, CT>,
    at: CT::From,
    marker: Marker,
    color: RGBColor,
    s: f64,
) -> Result<()>
where
    CT::From: Clone,
{
    let r = (4.0 * s).round() as i32;
    let filled = color.filled();
    let line = color.stroke_width(px(1.8, s));
    let e = |r: std::result::Result<(), DrawingAreaErrorKind<DB::ErrorType>>| r.map_err(chart_err);
    let here = || EmptyElement::at(at.clone());
    match marker {
        Marker::Circle => e(area.draw(&(here() + Circle::new((0, 0), r, filled)))),
        Marker::Ring => e(area.draw(&(here() + Circle::new((0, 0), r, line)))),
        Marker::Square => {
            e(area.draw(&(here() + Rectangle::new([(1 - r, 1 - r), (r - 1, r - 1)], filled))))
        }
        Marker::Triangle => {
            e(area
                .draw(&(here() + Polygon::new(vec![(0, -r - 1), (-r, r - 1), (r, r - 1)], filled))))
        }
        Marker::Cross => {
            e(area.draw(&(here() + PathElement::new(vec![(-r, -r), (r, r)], line))))?;
            e(area.draw(&(here() + PathElement::new(vec![(-r, r), (r, -r)], line))))
        }
    }
}

/// The legend entries where [`LineChart::layout`] put them: a swatch (the band's tint with the
/// line and marker through it) left of each name.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    layout: &Layout,
    s: f64,
) -> Result<()> {
    let font = (font::FAMILY, LEGEND_SIZE * s).into_font().color(&BLACK);
    let q = |v: f64| (v * s).round() as i32;
    for (k, ((x0, y0, _, _), lines)) in layout.legend.iter().enumerate() {
        let (rgb, dash, marker) = style_of(k);
        let color = RGBColor(rgb.0, rgb.1, rgb.2);
        let sw = (x0 - 6.0 - SWATCH_W, y0 + 2.0);
        let mid = sw.1 + LEGEND_SIZE * 0.55;
        area.draw(&Rectangle::new(
            [
                (q(sw.0), q(sw.1)),
                (q(sw.0 + SWATCH_W), q(sw.1 + LEGEND_SIZE)),
            ],
            color.mix(BAND_ALPHA).filled(),
        ))
        .map_err(chart_err)?;
        let seg = [(q(sw.0), q(mid)), (q(sw.0 + SWATCH_W), q(mid))];
        let stroke = color.stroke_width(px(2.0, s));
        match dash {
            None => area.draw(&PathElement::new(seg.to_vec(), stroke)),
            Some((on, off)) => area.draw(&DashedPathElement::new(
                seg,
                px(f64::from(on), s),
                px(f64::from(off), s),
                stroke,
            )),
        }
        .map_err(chart_err)?;
        draw_marker(area, (q(sw.0 + SWATCH_W / 2.0), q(mid)), marker, color, s)?;
        for (i, line) in lines.iter().enumerate() {
            let y = y0 + i as f64 * LEGEND_SIZE * 1.35;
            area.draw(&Text::new(line.clone(), (q(*x0), q(y)), font.clone()))
                .map_err(chart_err)?;
        }
    }
    Ok(())
}

/// The caption lines, left-aligned under the legend.
fn draw_caption<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    layout: &Layout,
    s: f64,
) -> Result<()> {
    let font = (font::FAMILY, CAPTION_SIZE * s)
        .into_font()
        .color(&RGBColor(70, 70, 70));
    let (lines, top) = &layout.caption;
    for (i, line) in lines.iter().enumerate() {
        let y = top + i as f64 * CAPTION_SIZE * 1.3;
        area.draw(&Text::new(
            line.clone(),
            ((PAD * s).round() as i32, (y * s).round() as i32),
            font.clone(),
        ))
        .map_err(chart_err)?;
    }
    Ok(())
}

/// Checks the charts and the combined figure's nominal size (panels side by side).
fn figure_size(charts: &[LineChart]) -> Result<(u32, u32)> {
    if charts.is_empty() {
        return Err(Error::Usage("a figure needs at least one chart".into()));
    }
    for c in charts {
        c.check()?;
    }
    let w = charts.iter().map(|c| c.width).sum();
    let h = charts.iter().map(|c| c.height).max().unwrap_or(0);
    Ok((w, h))
}

/// The charts side by side as RGB pixels at `scale` times their nominal size:
/// `(width, height, row-major RGB bytes)`.
pub fn render_rgb(charts: &[LineChart], scale: u32) -> Result<(u32, u32, Vec<u8>)> {
    font::register_with_plotters();
    let (w, h) = figure_size(charts)?;
    let scale = scale.max(1);
    let (w, h) = (w * scale, h * scale);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = raster::Raster(BitMapBackend::with_buffer(&mut buf, (w, h))).into_drawing_area();
        draw_all(&root, charts, f64::from(scale))?;
    }
    Ok((w, h, buf))
}

/// The charts side by side as an SVG document at their nominal size.
pub fn render_svg(charts: &[LineChart]) -> Result<String> {
    font::register_with_plotters();
    let size = figure_size(charts)?;
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, size).into_drawing_area();
        draw_all(&root, charts, 1.0)?;
    }
    Ok(out)
}

/// Encodes RGB pixels as a PNG.
pub fn encode_png(width: u32, height: u32, rgb: &[u8]) -> Result<Vec<u8>> {
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, width, height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc
            .write_header()
            .map_err(|e| Error::Other(format!("PNG: {e}")))?;
        w.write_image_data(rgb)
            .map_err(|e| Error::Other(format!("PNG: {e}")))?;
    }
    Ok(bytes)
}

/// The picture formats a figure can be saved in, by file extension.
pub const FORMATS: &str = ".png (2x resolution) or .svg";

/// Saves the charts side by side in the format `path`'s extension names (`.png` at twice the
/// nominal size, or `.svg`), atomically.
pub fn save(charts: &[LineChart], path: &Path) -> Result<()> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let bytes = match ext.as_deref() {
        Some("png") => {
            let (w, h, rgb) = render_rgb(charts, 2)?;
            encode_png(w, h, &rgb)?
        }
        Some("svg") => render_svg(charts)?.into_bytes(),
        _ => {
            return Err(Error::invalid(
                "figure file",
                path.display().to_string(),
                format!("a name ending in {FORMATS}"),
            ));
        }
    };
    metarl_core::io::write_atomic(path, &bytes)
}

/// Saves the charts as `path` (a `.png`) and as the SVG beside it; returns both paths.
pub fn save_png_and_svg(charts: &[LineChart], path: &Path) -> Result<[PathBuf; 2]> {
    let png = path.with_extension("png");
    let svg = path.with_extension("svg");
    save(charts, &png)?;
    save(charts, &svg)?;
    Ok([png, svg])
}

/// Saves the charts as `path`: a `.png` gets its SVG beside it (every study figure has
/// both), an `.svg` is written alone. Returns the files written.
pub fn save_with_svg(charts: &[LineChart], path: &Path) -> Result<Vec<PathBuf>> {
    let is_png = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if is_png {
        Ok(save_png_and_svg(charts, path)?.to_vec())
    } else {
        save(charts, path)?;
        Ok(vec![path.to_path_buf()])
    }
}

/// Pixel size of the PNG [`save`] writes for `charts` (twice the nominal size).
pub fn png_size(charts: &[LineChart]) -> Result<(u32, u32)> {
    let (w, h) = figure_size(charts)?;
    Ok((2 * w, 2 * h))
}

impl LineChart {
    /// Saves this chart as PNG and SVG (see [`save_png_and_svg`]).
    pub fn save(&self, path: &Path) -> Result<[PathBuf; 2]> {
        save_png_and_svg(std::slice::from_ref(self), path)
    }
}

mod raster;
#[cfg(test)]
mod tests;
