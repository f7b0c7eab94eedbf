//! Pictures of a gridworld's Q-table: each cell split into four triangles coloured by Q(s, a)
//! on the canvas's diverging scale, the greedy action as an arrow. The gridworld lab's GIFs,
//! the environment renderer and the browser demo's colours all come from here.

use crate::canvas::{self, Canvas};
use metarl_envs::gridworld::{Cell, Gridworld};

/// The colour scale for Q-table pictures: the largest |Q*| (`q_star`, the exact solution's
/// table) or |Q|, so colours mean the same in every frame and match the exact solution's range.
pub fn color_scale(q_star: &[f64], q: &[f64]) -> f64 {
    let m = q_star
        .iter()
        .chain(q.iter())
        .filter(|v| v.is_finite())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    if m > 0.0 { m } else { 1.0 }
}

/// Side of a cell in [`draw_q_table`]'s pictures, pixels.
pub const CELL: i64 = 64;
const MARGIN: i64 = 8;
const HEADER: i64 = 26;
const FOOTER: i64 = 50;

/// Width and height of [`draw_q_table`]'s picture of `world`.
pub fn q_table_size(world: &Gridworld) -> (usize, usize) {
    let (h, w) = (world.map.height as i64, world.map.width as i64);
    let width = (w * CELL + 2 * MARGIN).max(260);
    (
        width as usize,
        (h * CELL + HEADER + FOOTER + MARGIN) as usize,
    )
}

/// Top-left pixel of cell (`row`, `col`) in [`draw_q_table`]'s picture of `world`.
pub fn cell_origin(world: &Gridworld, row: usize, col: usize) -> (i64, i64) {
    let (width, _) = q_table_size(world);
    let x_off = (width as i64 - world.map.width as i64 * CELL) / 2;
    (x_off + col as i64 * CELL, HEADER + row as i64 * CELL)
}

/// Draws a Q-table: each cell split into four triangles coloured by Q(s, a) on a diverging
/// scale (red negative, blue positive), the greedy action as an arrow, walls, terminals with
/// their rewards, bonus cells outlined, a title, and a footer of up to two lines (split at
/// `\n`) with the colour legend beside the second.
pub fn draw_q_table(world: &Gridworld, q: &[f64], scale: f64, title: &str, footer: &str) -> Canvas {
    let (h, w) = (world.map.height as i64, world.map.width as i64);
    let (width, height) = q_table_size(world);
    let mut c = Canvas::new(width, height, canvas::BG);
    let width = width as i64;
    let x_off = (width - w * CELL) / 2;
    // High enough that descenders (the q of "q-learning") stay clear of the grid.
    c.text(MARGIN, 5, title, 2, canvas::INK);
    for r in 0..h {
        for col in 0..w {
            let (x0, y0) = (x_off + col * CELL, HEADER + r * CELL);
            draw_cell(&mut c, world, q, scale, r as usize, col as usize, x0, y0);
        }
    }
    // Grid outline.
    for r in 0..=h {
        let y = HEADER + r * CELL;
        c.fill_rect(x_off, y, x_off + w * CELL + 1, y + 1, canvas::INK);
    }
    for col in 0..=w {
        let x = x_off + col * CELL;
        c.fill_rect(x, HEADER, x + 1, HEADER + h * CELL + 1, canvas::INK);
    }
    // Footer: the episode line, then the exploration value and the colour legend.
    let fy = HEADER + h * CELL + 8;
    let (line1, line2) = footer.split_once('\n').unwrap_or((footer, ""));
    c.text(MARGIN, fy, line1, 2, canvas::INK);
    let y2 = fy + 20;
    let used = MARGIN + c.text(MARGIN, y2, line2, 2, canvas::INK);
    let label = format!("{scale:.2}");
    let lw = 48;
    let legend_w = lw + Canvas::text_width(&label, 1) * 2 + 16;
    let lx = width - MARGIN - legend_w;
    if lx > used + 8 {
        c.text(lx, y2 + 4, &format!("-{label}"), 1, canvas::INK);
        let bx = lx + Canvas::text_width(&label, 1) + 10;
        for i in 0..lw {
            let v = (i as f64 / (lw - 1) as f64 * 2.0 - 1.0) * scale;
            c.fill_rect(
                bx + i,
                y2,
                bx + i + 1,
                y2 + 14,
                canvas::scale_index(v, scale),
            );
        }
        c.text(bx + lw + 3, y2 + 4, &format!("+{label}"), 1, canvas::INK);
    }
    c
}

/// Draws cell (`r`, `col`) with its top-left pixel at (`x0`, `y0`): a wall, a terminal with
/// its reward, or a free cell's four Q triangles with its marks (bonus outline, start, greedy
/// arrow).
#[allow(clippy::too_many_arguments)]
fn draw_cell(
    c: &mut Canvas,
    world: &Gridworld,
    q: &[f64],
    scale: f64,
    r: usize,
    col: usize,
    x0: i64,
    y0: i64,
) {
    let Some(s) = world.state_at(r, col) else {
        c.fill_rect(x0, y0, x0 + CELL, y0 + CELL, canvas::WALL);
        return;
    };
    let cell = world.cell_type(s);
    if cell.is_terminal() {
        draw_terminal(c, world, cell, x0, y0);
        return;
    }
    let row = &q[s * 4..s * 4 + 4];
    draw_q_triangles(c, row, scale, x0, y0);
    if cell == Cell::Bonus {
        draw_bonus_outline(c, x0, y0);
    }
    if cell == Cell::Start {
        // Large enough to read on a coloured cell, small enough to stay in the corner.
        c.text(x0 + 4, y0 + 4, "S", 2, canvas::INK);
    }
    draw_greedy_arrow(c, row, x0, y0);
}

/// A goal or pit: filled with its colour, its reward written in the middle. Terminals have no
/// actions, so no Q values are drawn.
fn draw_terminal(c: &mut Canvas, world: &Gridworld, cell: Cell, x0: i64, y0: i64) {
    let (fill, reward) = if cell == Cell::Goal {
        (canvas::GOAL, world.params.goal_reward)
    } else {
        (canvas::PIT, world.params.pit_reward)
    };
    c.fill_rect(x0, y0, x0 + CELL, y0 + CELL, fill);
    let label = format!("{reward:+}");
    let tw = Canvas::text_width(&label, 2);
    c.text(
        x0 + (CELL - tw) / 2,
        y0 + CELL / 2 - 7,
        &label,
        2,
        canvas::WHITE,
    );
}

/// The cell's four triangles, each coloured by the Q value (`row`: the state's four) of the
/// action towards its edge, and the two diagonals between them.
fn draw_q_triangles(c: &mut Canvas, row: &[f64], scale: f64, x0: i64, y0: i64) {
    let (xf, yf, cf) = (x0 as f64, y0 as f64, CELL as f64);
    let centre = (xf + cf / 2.0, yf + cf / 2.0);
    let corners = [(xf, yf), (xf + cf, yf), (xf + cf, yf + cf), (xf, yf + cf)];
    // Triangle a has the cell edge in direction a: up = top edge, right, down, left.
    let edges = [(0, 1), (1, 2), (2, 3), (3, 0)];
    for (a, (i, j)) in edges.iter().enumerate() {
        let color = canvas::scale_index(row[a], scale);
        c.fill_triangle([corners[*i], corners[*j], centre], color);
    }
    c.line(corners[0], corners[2], 1.0, canvas::GRID);
    c.line(corners[1], corners[3], 1.0, canvas::GRID);
}

/// A 3-pixel frame just inside the cell's edges, marking a bonus cell.
fn draw_bonus_outline(c: &mut Canvas, x0: i64, y0: i64) {
    for k in 0..3 {
        let k = k as i64;
        c.fill_rect(x0 + k, y0 + k, x0 + CELL - k, y0 + k + 1, canvas::BONUS);
        c.fill_rect(
            x0 + k,
            y0 + CELL - k - 1,
            x0 + CELL - k,
            y0 + CELL - k,
            canvas::BONUS,
        );
        c.fill_rect(x0 + k, y0 + k, x0 + k + 1, y0 + CELL - k, canvas::BONUS);
        c.fill_rect(
            x0 + CELL - k - 1,
            y0 + k,
            x0 + CELL - k,
            y0 + CELL - k,
            canvas::BONUS,
        );
    }
}

/// An arrow from the centre towards the greedy action (the first of equal best values);
/// none while all four values are equal, where there is no preference to show.
fn draw_greedy_arrow(c: &mut Canvas, row: &[f64], x0: i64, y0: i64) {
    if row.iter().all(|v| *v == row[0]) {
        return;
    }
    let mut best = 0;
    for a in 1..4 {
        if row[a] > row[best] {
            best = a;
        }
    }
    let cf = CELL as f64;
    let centre = (x0 as f64 + cf / 2.0, y0 as f64 + cf / 2.0);
    let d = [(0.0, -1.0), (1.0, 0.0), (0.0, 1.0), (-1.0, 0.0)][best];
    let len = cf * 0.28;
    let from = (centre.0 - d.0 * len * 0.6, centre.1 - d.1 * len * 0.6);
    let to = (centre.0 + d.0 * len, centre.1 + d.1 * len);
    c.arrow(from, to, 3.0, canvas::INK);
}
