//! A small paletted raster canvas: rectangles, triangles, lines and text in the embedded
//! typeface (antialiased through a few grey palette shades), saved as PNG or as frames of an
//! animated GIF. Drawing in palette indices means GIF frames need no colour quantisation and
//! every picture uses exactly the colours of the legend.

use metarl_core::io::AtomicFile;
use metarl_core::{Error, Result};
use std::io::BufWriter;
use std::path::Path;

/// Number of entries of the diverging scale at the start of the palette.
pub const SCALE_LEN: u8 = 201;
/// Palette index of the scale's midpoint (value 0).
pub const SCALE_MID: u8 = 100;
/// Background.
pub const BG: u8 = 201;
/// Text and outlines.
pub const INK: u8 = 202;
/// Walls.
pub const WALL: u8 = 203;
/// Goal cells.
pub const GOAL: u8 = 204;
/// Pit cells.
pub const PIT: u8 = 205;
/// Bonus cells.
pub const BONUS: u8 = 206;
/// White.
pub const WHITE: u8 = 207;
/// Grid lines.
pub const GRID: u8 = 208;
/// Agent / highlight.
pub const AGENT: u8 = 209;
/// Line colours of chart series (Tableau 10's first six), in legend order.
pub const SERIES: [u8; 6] = [210, 211, 212, 213, 214, 215];
/// Light tints of [`SERIES`] (a quarter of the colour on white) for spread bands.
pub const SERIES_BAND: [u8; 6] = [216, 217, 218, 219, 220, 221];
/// Light grey for chart grid lines.
pub const LIGHT_GRID: u8 = 222;
/// Ink at 1/8 .. 7/8 coverage over the background, lightest first: antialiased text.
pub const TEXT_SHADES: [u8; 7] = [223, 224, 225, 226, 227, 228, 229];

/// RGB of [`SERIES`].
const SERIES_RGB: [[u8; 3]; 6] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
];

/// The palette as RGB triples: 201 diverging shades (red for negative through near-white to
/// blue for positive, after ColorBrewer's RdBu), then the named colours.
pub fn palette() -> Vec<u8> {
    let neg = [178.0, 24.0, 43.0];
    let mid = [247.0, 247.0, 247.0];
    let pos = [33.0, 102.0, 172.0];
    let mut p = Vec::with_capacity(256 * 3);
    for i in 0..SCALE_LEN as usize {
        let t = (i as f64 - SCALE_MID as f64) / SCALE_MID as f64;
        let (a, b, u) = if t < 0.0 {
            (mid, neg, -t)
        } else {
            (mid, pos, t)
        };
        for k in 0..3 {
            p.push((a[k] + (b[k] - a[k]) * u).round() as u8);
        }
    }
    let named: [[u8; 3]; 9] = [
        [255, 255, 255], // BG
        [20, 20, 20],    // INK
        [70, 70, 80],    // WALL
        [26, 120, 60],   // GOAL
        [140, 20, 30],   // PIT
        [230, 170, 20],  // BONUS
        [255, 255, 255], // WHITE
        [150, 150, 150], // GRID
        [250, 120, 0],   // AGENT
    ];
    for c in named {
        p.extend_from_slice(&c);
    }
    p.extend(SERIES_RGB.iter().flatten());
    // A band drawn at 25 % opacity over white, precomputed because the canvas is paletted.
    p.extend(
        SERIES_RGB
            .iter()
            .flatten()
            .map(|&c| (0.25 * f64::from(c) + 0.75 * 255.0).round() as u8),
    );
    p.extend_from_slice(&[225, 225, 225]);
    // Ink (20) over the background (255) at coverage k/8.
    for k in 1..=TEXT_SHADES.len() {
        let v = (255.0 - (255.0 - 20.0) * k as f64 / 8.0).round() as u8;
        p.extend_from_slice(&[v, v, v]);
    }
    while p.len() < 256 * 3 {
        p.push(0);
    }
    p
}

/// The scale index for `v` in [-scale, scale] (clamped).
pub fn scale_index(v: f64, scale: f64) -> u8 {
    if scale.is_nan() || scale <= 0.0 || !v.is_finite() {
        return SCALE_MID;
    }
    let t = (v / scale).clamp(-1.0, 1.0);
    (SCALE_MID as f64 + t * SCALE_MID as f64).round() as u8
}

/// A paletted image.
#[derive(Clone, Debug, PartialEq)]
pub struct Canvas {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Palette indices, row-major.
    pub pixels: Vec<u8>,
}

impl Canvas {
    /// A canvas filled with `color`.
    pub fn new(width: usize, height: usize, color: u8) -> Self {
        Canvas {
            width,
            height,
            pixels: vec![color; width * height],
        }
    }

    /// The canvases side by side, left to right, top-aligned; `color` fills below the shorter
    /// ones.
    pub fn hstack(panels: &[Canvas], color: u8) -> Canvas {
        let width = panels.iter().map(|p| p.width).sum();
        let height = panels.iter().map(|p| p.height).max().unwrap_or(0);
        let mut out = Canvas::new(width, height, color);
        let mut x0 = 0;
        for p in panels {
            for y in 0..p.height {
                let row = &p.pixels[y * p.width..(y + 1) * p.width];
                out.pixels[y * width + x0..y * width + x0 + p.width].copy_from_slice(row);
            }
            x0 += p.width;
        }
        out
    }

    /// Sets one pixel (ignored outside the canvas).
    #[inline]
    pub fn put(&mut self, x: i64, y: i64, color: u8) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            self.pixels[y as usize * self.width + x as usize] = color;
        }
    }

    /// Fills the rectangle with corners (x0, y0) inclusive and (x1, y1) exclusive.
    pub fn fill_rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, color: u8) {
        for y in y0.max(0)..y1.min(self.height as i64) {
            for x in x0.max(0)..x1.min(self.width as i64) {
                self.pixels[y as usize * self.width + x as usize] = color;
            }
        }
    }

    /// Fills a triangle (pixel centres inside or on the edges).
    pub fn fill_triangle(&mut self, p: [(f64, f64); 3], color: u8) {
        let min_x = p.iter().map(|q| q.0).fold(f64::INFINITY, f64::min).floor() as i64;
        let max_x = p
            .iter()
            .map(|q| q.0)
            .fold(f64::NEG_INFINITY, f64::max)
            .ceil() as i64;
        let min_y = p.iter().map(|q| q.1).fold(f64::INFINITY, f64::min).floor() as i64;
        let max_y = p
            .iter()
            .map(|q| q.1)
            .fold(f64::NEG_INFINITY, f64::max)
            .ceil() as i64;
        let edge = |a: (f64, f64), b: (f64, f64), c: (f64, f64)| {
            (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0)
        };
        let area = edge(p[0], p[1], p[2]);
        if area == 0.0 {
            return;
        }
        for y in min_y..=max_y {
            for x in min_x..=max_x {
                let c = (x as f64 + 0.5, y as f64 + 0.5);
                let w0 = edge(p[1], p[2], c) / area;
                let w1 = edge(p[2], p[0], c) / area;
                let w2 = edge(p[0], p[1], c) / area;
                if w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0 {
                    self.put(x, y, color);
                }
            }
        }
    }

    /// Draws a line `thickness` pixels wide.
    pub fn line(&mut self, a: (f64, f64), b: (f64, f64), thickness: f64, color: u8) {
        let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
        let steps = (len * 2.0).ceil().max(1.0) as usize;
        let r = (thickness / 2.0).max(0.5);
        for i in 0..=steps {
            let t = i as f64 / steps as f64;
            let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
            let (x0, x1) = ((x - r).round() as i64, (x + r).round() as i64);
            let (y0, y1) = ((y - r).round() as i64, (y + r).round() as i64);
            self.fill_rect(x0, y0, x1.max(x0 + 1), y1.max(y0 + 1), color);
        }
    }

    /// Draws an arrow from `a` to `b` with a filled head.
    pub fn arrow(&mut self, a: (f64, f64), b: (f64, f64), thickness: f64, color: u8) {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let len = (dx * dx + dy * dy).sqrt().max(1e-9);
        let (ux, uy) = (dx / len, dy / len);
        let head = (len * 0.45).max(3.0);
        let base = (b.0 - ux * head, b.1 - uy * head);
        self.line(a, base, thickness, color);
        let w = head * 0.6;
        self.fill_triangle(
            [
                b,
                (base.0 - uy * w, base.1 + ux * w),
                (base.0 + uy * w, base.1 - ux * w),
            ],
            color,
        );
    }

    /// Writes `text` in the embedded typeface ([`crate::font`]) at (x, y), `scale` 1 being
    /// small print (11 px, capitals about 7 px tall from `y` down) and 2 a title; returns the
    /// width drawn.
    ///
    /// The canvas is paletted, so antialiasing maps a glyph's coverage onto the
    /// [`TEXT_SHADES`] when ink lands on the background; any other colour or background gets
    /// the pixels at least half covered, so a picture keeps exactly the colours of its legend.
    pub fn text(&mut self, x: i64, y: i64, text: &str, scale: i64, color: u8) -> i64 {
        let size = text_size(scale);
        // Put the top of the capitals at `y`, where the old 5x7 font had them.
        let top = y as f64 - (crate::font::ascent(size) - CAP_HEIGHT * size);
        crate::font::rasterize(text, x as f64, top, size, |px, py, cov| {
            if px < 0 || py < 0 || px as usize >= self.width || py as usize >= self.height {
                return;
            }
            let i = py as usize * self.width + px as usize;
            let under = self.pixels[i];
            // The light typeface's thin strokes rarely cover a whole pixel at 11 px; boosting
            // coverage keeps small print as dark as the old bitmap font.
            let cov = (cov * 1.5).min(1.0);
            if color == INK && (under == BG || under == WHITE || TEXT_SHADES.contains(&under)) {
                let level = (cov * (TEXT_SHADES.len() + 1) as f32).round() as usize;
                let have = TEXT_SHADES
                    .iter()
                    .position(|&s| s == under)
                    .map_or(0, |k| k + 1);
                // Overlapping glyph edges keep the darker shade.
                if level > TEXT_SHADES.len() {
                    self.pixels[i] = INK;
                } else if level > have {
                    self.pixels[i] = TEXT_SHADES[level - 1];
                }
            } else if cov >= 0.5 {
                self.pixels[i] = color;
            }
        });
        Self::text_width(text, scale)
    }

    /// Width in pixels that [`Canvas::text`] would draw.
    pub fn text_width(text: &str, scale: i64) -> i64 {
        crate::font::text_width(text, text_size(scale)).ceil() as i64
    }

    /// The picture as row-major RGB triples (`height * width * 3` bytes), through
    /// [`palette`]: what an `rgb_array` frame of Gymnasium holds.
    pub fn to_rgb(&self) -> Vec<u8> {
        let p = palette();
        let mut out = Vec::with_capacity(self.pixels.len() * 3);
        for &i in &self.pixels {
            let k = usize::from(i) * 3;
            out.extend_from_slice(&p[k..k + 3]);
        }
        out
    }

    /// Saves as an indexed PNG, atomically.
    pub fn save_png(&self, path: &Path) -> Result<()> {
        let mut bytes = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut bytes, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Indexed);
            enc.set_depth(png::BitDepth::Eight);
            enc.set_palette(palette());
            let mut w = enc
                .write_header()
                .map_err(|e| Error::Other(format!("PNG: {e}")))?;
            w.write_image_data(&self.pixels)
                .map_err(|e| Error::Other(format!("PNG: {e}")))?;
        }
        metarl_core::io::write_atomic(path, &bytes)
    }
}

/// Writes canvases as the frames of a looping GIF (into an [`AtomicFile`], committed when done:
/// an unfinished GIF never appears at the path, and a failed one leaves no temporary).
pub struct GifWriter {
    encoder: gif::Encoder<BufWriter<AtomicFile>>,
    path: std::path::PathBuf,
    width: usize,
    height: usize,
}

impl GifWriter {
    /// Starts a GIF of the given size.
    pub fn create(path: &Path, width: usize, height: usize) -> Result<Self> {
        let gif_err = |e: gif::EncodingError| Error::Other(format!("GIF {}: {e}", path.display()));
        let file = AtomicFile::create(path)?;
        let mut encoder = gif::Encoder::new(
            BufWriter::new(file),
            width as u16,
            height as u16,
            &palette(),
        )
        .map_err(gif_err)?;
        encoder.set_repeat(gif::Repeat::Infinite).map_err(gif_err)?;
        Ok(GifWriter {
            encoder,
            path: path.to_path_buf(),
            width,
            height,
        })
    }

    /// Adds a frame shown for `delay_cs` hundredths of a second.
    pub fn frame(&mut self, canvas: &Canvas, delay_cs: u16) -> Result<()> {
        if canvas.width != self.width || canvas.height != self.height {
            return Err(Error::Other(
                "GIF frames must all have the same size".into(),
            ));
        }
        let mut f = gif::Frame::from_indexed_pixels(
            self.width as u16,
            self.height as u16,
            canvas.pixels.clone(),
            None,
        );
        f.delay = delay_cs;
        self.encoder
            .write_frame(&f)
            .map_err(|e| Error::Other(format!("GIF {}: {e}", self.path.display())))
    }

    /// Finishes the file and moves it into place.
    pub fn finish(self) -> Result<()> {
        let GifWriter { encoder, path, .. } = self;
        let inner = encoder
            .into_inner()
            .map_err(|e| Error::Other(format!("GIF {}: {e}", path.display())))?;
        let file = inner
            .into_inner()
            .map_err(|e| Error::io(&path, e.into_error()))?;
        file.commit()
    }
}

/// Pixels per em of text at `scale`.
fn text_size(scale: i64) -> f64 {
    11.0 * scale.max(1) as f64
}

/// Height of the typeface's capitals as a fraction of the em.
const CAP_HEIGHT: f64 = 0.693;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shapes_land_where_asked() {
        let mut c = Canvas::new(20, 20, BG);
        c.fill_triangle([(0.0, 0.0), (20.0, 0.0), (10.0, 10.0)], INK);
        assert_eq!(c.pixels[20 + 10], INK);
        assert_eq!(c.pixels[15 * 20 + 10], BG);
        // Text in a colour other than ink keeps exactly that colour (no shades of it).
        let mut c = Canvas::new(40, 30, BG);
        let w = c.text(0, 12, "Ab1", 1, GOAL);
        assert_eq!(w, Canvas::text_width("Ab1", 1));
        assert!(w > 10 && w < 30, "{w}");
        let goal = c.pixels.iter().filter(|&&p| p == GOAL).count();
        assert!(goal > 15, "{goal} pixels of text");
        assert!(c.pixels.iter().all(|&p| p == GOAL || p == BG));
        // Nothing above the capitals' top; the capitals reach down about 7 px.
        let rows: Vec<usize> = (0..30)
            .filter(|y| c.pixels[y * 40..(y + 1) * 40].contains(&GOAL))
            .collect();
        assert!(
            *rows.first().unwrap() >= 11 && *rows.last().unwrap() <= 20,
            "{rows:?}"
        );
        // Ink on the background is antialiased through the grey text shades.
        let mut c = Canvas::new(60, 30, BG);
        c.text(2, 10, "Reach", 1, INK);
        assert!(c.pixels.contains(&INK));
        assert!(c.pixels.iter().any(|p| TEXT_SHADES.contains(p)));
        let p = palette();
        let grey = |i: u8| p[3 * i as usize];
        assert!(
            TEXT_SHADES.windows(2).all(|w| grey(w[0]) > grey(w[1])),
            "shades darken"
        );
    }

    #[test]
    fn diverging_scale_is_symmetric_and_clamped() {
        assert_eq!(scale_index(0.0, 1.0), SCALE_MID);
        assert_eq!(scale_index(1.0, 1.0), 200);
        assert_eq!(scale_index(-5.0, 1.0), 0);
        assert_eq!(
            scale_index(0.5, 1.0) - SCALE_MID,
            SCALE_MID - scale_index(-0.5, 1.0)
        );
        assert_eq!(palette().len(), 768);
    }
}
