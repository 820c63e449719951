//! Heat maps of a matrix with the bitmap font: a title, a caption above the columns, names
//! on both axes and a text in every cell, coloured white (0) to dark blue (1). The confusion
//! matrices of `eval` and the train x test accuracy matrices of `robustness` are both drawn
//! here.

use super::font::{draw_text, draw_text_up, text_width, GLYPH_HEIGHT};
use crate::error::{Error, Result};
use std::path::Path;

/// What a heat map shows; every `rows x cols` matrix must match the names.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HeatMap {
    pub title: String,
    /// Above the column names (e.g. "predicted").
    pub col_caption: String,
    /// Below the cells (e.g. "rows: true class").
    pub footer: String,
    pub row_names: Vec<String>,
    /// Drawn across when every name fits its cell, else reading upwards.
    pub col_names: Vec<String>,
    /// Colour of each cell, 0 (white) to 1 (dark blue); values outside are clamped.
    pub shares: Vec<Vec<f64>>,
    /// Text of each cell, white on cells darker than 0.5.
    pub cells: Vec<Vec<String>>,
}

/// Font scale and the smallest cell side (pixels).
const SCALE: usize = 2;
const MIN_CELL: usize = 48;

/// Renders `map` into interleaved 8-bit RGB: (width, height, pixels).
///
/// ```
/// use clothsort::plot::{heat_map_rgb, HeatMap};
/// let map = HeatMap {
///     title: "accuracy (%)".into(),
///     row_names: vec!["a".into(), "b".into()],
///     col_names: vec!["a".into(), "b".into()],
///     shares: vec![vec![0.9, 0.4], vec![0.5, 0.8]],
///     cells: vec![vec!["90".into(), "40".into()], vec!["50".into(), "80".into()]],
///     ..HeatMap::default()
/// };
/// let (w, h, rgb) = heat_map_rgb(&map)?;
/// assert_eq!(rgb.len(), w * h * 3);
/// # Ok::<(), clothsort::error::Error>(())
/// ```
pub fn heat_map_rgb(map: &HeatMap) -> Result<(usize, usize, Vec<u8>)> {
    validate(map)?;
    let (rows, cols, s) = (map.row_names.len(), map.col_names.len(), SCALE);
    let widest = |names: Vec<&String>| names.iter().map(|t| text_width(t, s)).max().unwrap_or(0);
    let cell = MIN_CELL.max(widest(map.cells.iter().flatten().collect()) + 10);
    let name_width = widest(map.row_names.iter().collect());
    let line = GLYPH_HEIGHT * s + 6;
    let col_width = widest(map.col_names.iter().collect());
    let across = col_width <= cell;
    let col_band = if across { line } else { col_width + 6 };
    let (left, top) = (name_width + 16, 6 + 2 * line + col_band + 4);
    let width = (left + cols * cell + 8).max(text_width(&map.title, s) + 16);
    let height = top + rows * cell + GLYPH_HEIGHT * s + 16;
    let mut rgb = vec![255u8; width * height * 3];
    let black = [0, 0, 0];
    draw_text(&mut rgb, width, 8, 6, &map.title, s, black);
    draw_text(&mut rgb, width, left, 6 + line + 4, &map.col_caption, s, black);
    for (i, name) in map.row_names.iter().enumerate() {
        let y = top + i * cell + (cell - GLYPH_HEIGHT * s) / 2;
        draw_text(&mut rgb, width, left - 8 - text_width(name, s), y, name, s, black);
    }
    for (j, name) in map.col_names.iter().enumerate() {
        let y = 6 + 2 * line + 4;
        if across {
            let x = left + j * cell + cell.saturating_sub(text_width(name, s)) / 2;
            draw_text(&mut rgb, width, x, y, name, s, black);
        } else {
            let x = left + j * cell + (cell - GLYPH_HEIGHT * s) / 2;
            let y = y + col_width - text_width(name, s);
            draw_text_up(&mut rgb, width, x, y, name, s, black);
        }
    }
    draw_text(&mut rgb, width, 8, top + rows * cell + 8, &map.footer, s, black);
    for (i, (shares, texts)) in map.shares.iter().zip(&map.cells).enumerate() {
        for (j, (&share, text)) in shares.iter().zip(texts).enumerate() {
            let colour = heat(share);
            let (x0, y0) = (left + j * cell, top + i * cell);
            for y in y0..y0 + cell - 1 {
                rgb[(y * width + x0) * 3..(y * width + x0 + cell - 1) * 3]
                    .chunks_exact_mut(3)
                    .for_each(|px| px.copy_from_slice(&colour));
            }
            let ink = if share > 0.5 { [255, 255, 255] } else { black };
            let x = x0 + (cell - 1).saturating_sub(text_width(text, s)) / 2;
            let y = y0 + (cell - 1).saturating_sub((GLYPH_HEIGHT - 1) * s) / 2;
            draw_text(&mut rgb, width, x, y, text, s, ink);
        }
    }
    Ok((width, height, rgb))
}

/// Renders `map` (see [`heat_map_rgb`]) and writes it to `path` as a PNG, atomically.
pub fn write_heat_map(map: &HeatMap, path: &Path) -> Result<()> {
    let (width, height, rgb) = heat_map_rgb(map)?;
    crate::io::write_png_rgb8(path, width, height, &rgb)
}

fn validate(map: &HeatMap) -> Result<()> {
    let bad = |why: String| Error::parameter(format!("heat map {:?}: {why}", map.title));
    let (rows, cols) = (map.row_names.len(), map.col_names.len());
    if rows == 0 || cols == 0 {
        return Err(bad("no rows or no columns".into()));
    }
    let shaped = |lens: Vec<usize>| lens.len() == rows && lens.iter().all(|&l| l == cols);
    if !shaped(map.shares.iter().map(Vec::len).collect())
        || !shaped(map.cells.iter().map(Vec::len).collect())
    {
        return Err(bad(format!("shares and cells must be {rows} x {cols}")));
    }
    if map.shares.iter().flatten().any(|v| !v.is_finite()) {
        return Err(bad("a share is not finite".into()));
    }
    Ok(())
}

/// White to dark blue.
fn heat(share: f64) -> [u8; 3] {
    let t = share.clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
    [lerp(255.0, 8.0), lerp(255.0, 48.0), lerp(255.0, 140.0)]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(cols: &[&str]) -> HeatMap {
        let n = cols.len();
        HeatMap {
            title: "t".into(),
            row_names: cols.iter().map(|c| c.to_string()).collect(),
            col_names: cols.iter().map(|c| c.to_string()).collect(),
            shares: vec![vec![1.0; n]; n],
            cells: vec![vec!["1".into(); n]; n],
            ..HeatMap::default()
        }
    }

    #[test]
    fn cells_are_coloured_and_long_column_names_turn_upwards() {
        let (w, h, rgb) = heat_map_rgb(&map(&["a", "b"])).unwrap();
        // 2 x 2 cells of 48 px; the row names are one glyph (10 px) wide: left = 26.
        assert_eq!(w, 26 + 2 * 48 + 8);
        let top = 6 + 3 * (16 + 6) + 4;
        assert_eq!(h, top + 2 * 48 + 16 + 16);
        let at = |x: usize, y: usize| &rgb[(y * w + x) * 3..(y * w + x) * 3 + 3];
        assert_eq!(at(26 + 2, top + 2), [8, 48, 140], "a cell of share 1 is dark blue");
        assert_eq!(at(26 + 47, top + 2), [255, 255, 255], "cells have a 1 px gap");
        let long = "a-condition-name";
        let (_, h2, _) = heat_map_rgb(&map(&[long, "b"])).unwrap();
        // The column band grows from one line to the name's length (plus 6 px); the wider
        // row names do not change the height.
        assert_eq!(h2, h - 22 + text_width(long, 2) + 6);
    }

    #[test]
    fn a_mismatched_matrix_is_refused() {
        let mut m = map(&["a", "b"]);
        m.cells.pop();
        assert!(heat_map_rgb(&m).is_err());
        let mut m = map(&["a"]);
        m.shares[0][0] = f64::NAN;
        assert!(heat_map_rgb(&m).is_err());
        assert!(heat_map_rgb(&HeatMap::default()).is_err());
    }
}
