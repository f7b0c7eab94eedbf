//! The one typeface every picture uses: Ubuntu Light (Ubuntu Font Licence), embedded in the
//! binary through the `epaint_default_fonts` crate, so no picture depends on the fonts a
//! machine happens to have.
//!
//! Charts reach it through plotters (registered as `sans-serif`, which is also the family an
//! SVG names, so a viewer without Ubuntu falls back to its own sans-serif); the paletted
//! canvas rasterises it directly with [`ab_glyph`].

use ab_glyph::{Font, FontRef, ScaleFont};
use std::sync::OnceLock;

/// The family name charts ask plotters for.
pub const FAMILY: &str = "sans-serif";

/// The parsed typeface.
pub fn face() -> &'static FontRef<'static> {
    static FACE: OnceLock<FontRef<'static>> = OnceLock::new();
    FACE.get_or_init(|| {
        // The bytes are a font shipped by a crate we pin, so a failure is a build defect.
        FontRef::try_from_slice(epaint_default_fonts::UBUNTU_LIGHT)
            .expect("the embedded Ubuntu Light font parses")
    })
}

/// Registers the typeface with plotters under [`FAMILY`] (once per process).
pub fn register_with_plotters() {
    static DONE: OnceLock<()> = OnceLock::new();
    DONE.get_or_init(|| {
        // Only fails on bytes that are not a font, which `face` has already ruled out.
        let _ = plotters::style::register_font(
            FAMILY,
            plotters::style::FontStyle::Normal,
            epaint_default_fonts::UBUNTU_LIGHT,
        );
    });
}

/// Advance width of `text` at `size` pixels per em, kerning included: the measure plotters
/// itself lays text out with, so a layout computed here matches what it draws.
pub fn text_width(text: &str, size: f64) -> f64 {
    let font = face().as_scaled(size as f32);
    let mut w = 0f32;
    let mut prev = None;
    for c in text.chars() {
        let id = font.glyph_id(c);
        if let Some(p) = prev {
            w += font.kern(p, id);
        }
        w += font.h_advance(id);
        prev = Some(id);
    }
    f64::from(w)
}

/// Ascent (baseline to the top of the tallest letters) at `size` pixels per em.
pub fn ascent(size: f64) -> f64 {
    f64::from(face().as_scaled(size as f32).ascent())
}

/// Calls `plot(x, y, coverage)` for every pixel the glyphs of `text` touch, with the top of
/// the line at `y` and the text starting at `x`; coverage is in (0, 1].
pub fn rasterize(text: &str, x: f64, y: f64, size: f64, mut plot: impl FnMut(i64, i64, f32)) {
    let font = face().as_scaled(size as f32);
    let baseline = y + f64::from(font.ascent());
    let mut pen = x;
    let mut prev = None;
    for c in text.chars() {
        let id = font.glyph_id(c);
        if let Some(p) = prev {
            pen += f64::from(font.kern(p, id));
        }
        prev = Some(id);
        let glyph =
            id.with_scale_and_position(size as f32, ab_glyph::point(pen as f32, baseline as f32));
        pen += f64::from(font.h_advance(id));
        if let Some(outline) = face().outline_glyph(glyph) {
            let b = outline.px_bounds();
            outline.draw(|gx, gy, cov| {
                if cov > 0.0 {
                    plot(
                        b.min.x as i64 + i64::from(gx),
                        b.min.y as i64 + i64::from(gy),
                        cov.min(1.0),
                    );
                }
            });
        }
    }
}

/// Breaks `text` at spaces into lines at most `width` pixels wide at `size` (a single word
/// wider than that gets a line of its own).
pub fn wrap(text: &str, size: f64, width: f64) -> Vec<String> {
    let mut lines = Vec::new();
    let mut line = String::new();
    for word in text.split_whitespace() {
        let candidate = if line.is_empty() {
            word.to_string()
        } else {
            format!("{line} {word}")
        };
        if !line.is_empty() && text_width(&candidate, size) > width {
            lines.push(std::mem::replace(&mut line, word.to_string()));
        } else {
            line = candidate;
        }
    }
    if !line.is_empty() {
        lines.push(line);
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mixed_case_text_has_real_glyphs_and_widths() {
        // Lower case is narrower than upper case in a real typeface (the old bitmap font drew
        // both as the same capitals).
        assert!(text_width("mmmm", 12.0) != text_width("MMMM", 12.0));
        assert!(text_width("iiii", 12.0) < text_width("WWWW", 12.0));
        let mut hits = 0;
        rasterize("Reach", 0.0, 0.0, 12.0, |x, y, c| {
            assert!((0..60).contains(&x) && (0..16).contains(&y), "({x}, {y})");
            assert!(c > 0.0 && c <= 1.0);
            hits += 1;
        });
        assert!(hits > 30, "{hits}");
    }

    #[test]
    fn wrapping_keeps_every_line_within_the_width() {
        let text = "eval return (deterministic, 1000-step episodes; mean of 3 seeds, band min-max)";
        let lines = wrap(text, 12.0, 200.0);
        assert!(lines.len() >= 2, "{lines:?}");
        assert!(
            lines.iter().all(|l| text_width(l, 12.0) <= 200.0),
            "{lines:?}"
        );
        assert_eq!(lines.join(" "), text);
    }
}
