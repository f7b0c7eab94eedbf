//! Text maps: the small file format for custom gridworlds, and the parsed [`GridMap`].
//!
//! ```text
//! ; a comment line
//! gamma = 0.9          ; optional settings before the grid (any GridParams field)
//! goal_reward = 1
//! S..G
//! .#.P
//! ....
//! ```
//!
//! Symbols: `.` empty, `#` wall, `S` start (exactly one), `G` goal (terminal, `goal_reward`),
//! `P` pit (terminal, `pit_reward`), `B` bonus (not terminal; `bonus_reward` every time it is
//! entered). Outside the grid is wall.

use metarl_core::limits::MAX_MAP_CELLS;
use metarl_core::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// What a cell of the grid is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Cell {
    /// Free to walk on.
    Empty,
    /// Blocks movement; bumping into it leaves the agent where it was.
    Wall,
    /// Where every episode starts (free to walk on).
    Start,
    /// Terminal cell paying `goal_reward`.
    Goal,
    /// Terminal cell paying `pit_reward`.
    Pit,
    /// Non-terminal cell paying `bonus_reward` each time it is entered (it "respawns").
    Bonus,
}

impl Cell {
    /// The map symbol of this cell.
    pub fn symbol(self) -> char {
        match self {
            Cell::Empty => '.',
            Cell::Wall => '#',
            Cell::Start => 'S',
            Cell::Goal => 'G',
            Cell::Pit => 'P',
            Cell::Bonus => 'B',
        }
    }

    fn from_symbol(c: char) -> Option<Cell> {
        Some(match c {
            '.' => Cell::Empty,
            '#' => Cell::Wall,
            'S' => Cell::Start,
            'G' => Cell::Goal,
            'P' => Cell::Pit,
            'B' => Cell::Bonus,
            _ => return None,
        })
    }

    /// Whether entering this cell ends the episode.
    pub fn is_terminal(self) -> bool {
        matches!(self, Cell::Goal | Cell::Pit)
    }
}

/// A rectangular grid of cells, row 0 at the top.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GridMap {
    /// Number of columns.
    pub width: usize,
    /// Number of rows.
    pub height: usize,
    /// Row-major cells, row 0 first (top).
    pub cells: Vec<Cell>,
}

/// A parsed map file: the grid plus the `key = value` settings written above it.
#[derive(Clone, Debug, PartialEq)]
pub struct MapFile {
    /// The grid.
    pub map: GridMap,
    /// Settings in file order, values as written (parsed later against the scenario's
    /// parameters so that unknown keys and bad values get the usual config errors).
    pub settings: Vec<(String, String)>,
}

impl GridMap {
    /// Parses the grid lines of a map (no settings, no comments), as used for built-in maps.
    pub fn from_rows(rows: &[&str]) -> Result<GridMap> {
        let text = rows.join("\n");
        Ok(parse_map(&text, None)?.map)
    }

    /// The cell at (row, col).
    pub fn at(&self, row: usize, col: usize) -> Cell {
        self.cells[row * self.width + col]
    }

    /// The start cell's (row, col).
    pub fn start(&self) -> (usize, usize) {
        let i = self
            .cells
            .iter()
            .position(|c| *c == Cell::Start)
            .unwrap_or(0);
        (i / self.width, i % self.width)
    }

    /// The map in its own text format (grid lines only).
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        for r in 0..self.height {
            for c in 0..self.width {
                s.push(self.at(r, c).symbol());
            }
            s.push('\n');
        }
        s
    }
}

/// Reads and parses a map file.
pub fn load_map_file(path: &Path) -> Result<MapFile> {
    let text = metarl_core::io::read_input_text(path, "map", metarl_core::limits::MAX_INPUT_BYTES)?;
    parse_map(&text, Some(path))
}

/// Parses map text; `path` only labels errors.
pub fn parse_map(text: &str, path: Option<&Path>) -> Result<MapFile> {
    let label = path
        .map(|p| p.to_path_buf())
        .unwrap_or_else(|| "<map>".into());
    let err = |what: String| Error::Parse {
        path: label.clone(),
        what,
    };
    let mut settings = Vec::new();
    let mut rows: Vec<(usize, Vec<Cell>)> = Vec::new();
    // Counted while parsing, so an oversized map is refused before its tables are allocated.
    let mut cells_so_far = 0usize;
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        // Comments start with ';' because '#' is a wall.
        let line = raw.split(';').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        if let Some((k, v)) = line.split_once('=') {
            if !rows.is_empty() {
                return Err(err(format!(
                    "line {line_no}: setting `{}` after the grid started (settings go above the grid)",
                    k.trim()
                )));
            }
            settings.push((k.trim().to_string(), v.trim().to_string()));
            continue;
        }
        let mut row = Vec::with_capacity(line.len());
        for (col, ch) in line.chars().enumerate() {
            match Cell::from_symbol(ch) {
                Some(c) => row.push(c),
                None => {
                    return Err(err(format!(
                        "line {line_no}, column {}: unknown symbol {ch:?} (allowed: . # S G P B)",
                        col + 1
                    )));
                }
            }
        }
        cells_so_far += row.len();
        if cells_so_far > MAX_MAP_CELLS {
            return Err(err(format!(
                "line {line_no}: the map has more than {MAX_MAP_CELLS} cells (1000 x 1000), \
                 the most a gridworld may have"
            )));
        }
        rows.push((line_no, row));
    }
    if rows.is_empty() {
        return Err(err("the map has no grid rows".into()));
    }
    let width = rows[0].1.len();
    for (line_no, row) in &rows {
        if row.len() != width {
            return Err(err(format!(
                "line {line_no}: ragged row of length {} (the first row has length {width}; all rows must be equally long)",
                row.len()
            )));
        }
    }
    let cells: Vec<Cell> = rows.iter().flat_map(|(_, r)| r.iter().copied()).collect();
    let starts = cells.iter().filter(|c| **c == Cell::Start).count();
    if starts != 1 {
        return Err(err(format!(
            "the map has {starts} start cells `S` (exactly one is required)"
        )));
    }
    Ok(MapFile {
        map: GridMap {
            width,
            height: rows.len(),
            cells,
        },
        settings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_map_larger_than_a_million_cells_is_refused_while_parsing() {
        let row = ".".repeat(1000);
        let mut text = format!("S{}\n", &row[1..]);
        for _ in 0..999 {
            text.push_str(&row);
            text.push('\n');
        }
        assert_eq!(parse_map(&text, None).unwrap().map.cells.len(), 1_000_000);
        text.push_str(&row);
        let e = parse_map(&text, None).unwrap_err();
        assert!(e.to_string().contains("more than 1000000 cells"), "{e}");
        assert_eq!(e.exit_code(), 2);
    }

    #[test]
    fn parses_settings_comments_and_grid() {
        let m = parse_map("; hello\ngamma = 0.9\nS.G ; trailing\n.#P\n", None).unwrap();
        assert_eq!(m.settings, vec![("gamma".to_string(), "0.9".to_string())]);
        assert_eq!((m.map.width, m.map.height), (3, 2));
        assert_eq!(m.map.at(1, 1), Cell::Wall);
        assert_eq!(m.map.start(), (0, 0));
        assert_eq!(m.map.to_text(), "S.G\n.#P\n");
    }

    #[test]
    fn malformed_maps_are_named() {
        let e = parse_map("...\n..G\n", None).unwrap_err().to_string();
        assert!(e.contains("0 start cells"), "{e}");
        let e = parse_map("S..\n.G\n", None).unwrap_err().to_string();
        assert!(e.contains("line 2: ragged row of length 2"), "{e}");
        let e = parse_map("S.x\n", None).unwrap_err().to_string();
        assert!(e.contains("line 1, column 3: unknown symbol 'x'"), "{e}");
        let e = parse_map("SS\n", None).unwrap_err().to_string();
        assert!(e.contains("2 start cells"), "{e}");
        let e = parse_map("; only comments\n", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no grid rows"), "{e}");
        let e = parse_map("S.G\ngamma = 1\n", None).unwrap_err().to_string();
        assert!(e.contains("after the grid"), "{e}");
    }
}
