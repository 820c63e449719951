//! A built-in 5x8 bitmap font for chart text (ASCII 32..=126), drawn enlarged by an integer
//! factor, so that plots need no font crate and render identically everywhere.
//!
//! Each glyph is 5 pixels wide and 8 tall: capitals and digits fill rows 0..7, lower-case
//! letters rows 2..7, and descenders (g j p q y , _) reach row 7. Glyphs advance by 6 pixels
//! (one blank column between letters). Characters outside the table draw as a hollow box.

/// Width of a glyph in font pixels.
pub const GLYPH_WIDTH: usize = 5;
/// Height of a glyph in font pixels, descender row included.
pub const GLYPH_HEIGHT: usize = 8;
/// Horizontal distance from one glyph to the next, in font pixels.
pub const ADVANCE: usize = 6;

/// The glyphs of ASCII 32..=126 as pictures: 8 rows of 5 columns, `#` = ink.
#[rustfmt::skip]
const ART: [[&str; GLYPH_HEIGHT]; 95] = [
    [".....", ".....", ".....", ".....", ".....", ".....", ".....", "....."], // ' '
    ["..#..", "..#..", "..#..", "..#..", "..#..", ".....", "..#..", "....."], // !
    [".#.#.", ".#.#.", ".#.#.", ".....", ".....", ".....", ".....", "....."], // "
    [".#.#.", ".#.#.", "#####", ".#.#.", "#####", ".#.#.", ".#.#.", "....."], // #
    ["..#..", ".####", "#.#..", ".###.", "..#.#", "####.", "..#..", "....."], // $
    ["##...", "##..#", "...#.", "..#..", ".#...", "#..##", "...##", "....."], // %
    [".##..", "#..#.", "#.#..", ".#...", "#.#.#", "#..#.", ".##.#", "....."], // &
    ["..#..", "..#..", ".#...", ".....", ".....", ".....", ".....", "....."], // '
    ["...#.", "..#..", ".#...", ".#...", ".#...", "..#..", "...#.", "....."], // (
    [".#...", "..#..", "...#.", "...#.", "...#.", "..#..", ".#...", "....."], // )
    [".....", "..#..", "#.#.#", ".###.", "#.#.#", "..#..", ".....", "....."], // *
    [".....", "..#..", "..#..", "#####", "..#..", "..#..", ".....", "....."], // +
    [".....", ".....", ".....", ".....", ".....", ".##..", "..#..", ".#..."], // ,
    [".....", ".....", ".....", "#####", ".....", ".....", ".....", "....."], // -
    [".....", ".....", ".....", ".....", ".....", ".##..", ".##..", "....."], // .
    [".....", "....#", "...#.", "..#..", ".#...", "#....", ".....", "....."], // /
    [".###.", "#...#", "#..##", "#.#.#", "##..#", "#...#", ".###.", "....."], // 0
    ["..#..", ".##..", "..#..", "..#..", "..#..", "..#..", ".###.", "....."], // 1
    [".###.", "#...#", "....#", "...#.", "..#..", ".#...", "#####", "....."], // 2
    ["#####", "...#.", "..#..", "...#.", "....#", "#...#", ".###.", "....."], // 3
    ["...#.", "..##.", ".#.#.", "#..#.", "#####", "...#.", "...#.", "....."], // 4
    ["#####", "#....", "####.", "....#", "....#", "#...#", ".###.", "....."], // 5
    ["..##.", ".#...", "#....", "####.", "#...#", "#...#", ".###.", "....."], // 6
    ["#####", "....#", "...#.", "..#..", ".#...", ".#...", ".#...", "....."], // 7
    [".###.", "#...#", "#...#", ".###.", "#...#", "#...#", ".###.", "....."], // 8
    [".###.", "#...#", "#...#", ".####", "....#", "...#.", ".##..", "....."], // 9
    [".....", ".##..", ".##..", ".....", ".##..", ".##..", ".....", "....."], // :
    [".....", ".##..", ".##..", ".....", ".##..", "..#..", ".#...", "....."], // ;
    ["...#.", "..#..", ".#...", "#....", ".#...", "..#..", "...#.", "....."], // <
    [".....", ".....", "#####", ".....", "#####", ".....", ".....", "....."], // =
    [".#...", "..#..", "...#.", "....#", "...#.", "..#..", ".#...", "....."], // >
    [".###.", "#...#", "....#", "...#.", "..#..", ".....", "..#..", "....."], // ?
    [".###.", "#...#", "....#", ".##.#", "#.#.#", "#.#.#", ".###.", "....."], // @
    [".###.", "#...#", "#...#", "#####", "#...#", "#...#", "#...#", "....."], // A
    ["####.", "#...#", "#...#", "####.", "#...#", "#...#", "####.", "....."], // B
    [".###.", "#...#", "#....", "#....", "#....", "#...#", ".###.", "....."], // C
    ["###..", "#..#.", "#...#", "#...#", "#...#", "#..#.", "###..", "....."], // D
    ["#####", "#....", "#....", "####.", "#....", "#....", "#####", "....."], // E
    ["#####", "#....", "#....", "####.", "#....", "#....", "#....", "....."], // F
    [".###.", "#...#", "#....", "#.###", "#...#", "#...#", ".####", "....."], // G
    ["#...#", "#...#", "#...#", "#####", "#...#", "#...#", "#...#", "....."], // H
    [".###.", "..#..", "..#..", "..#..", "..#..", "..#..", ".###.", "....."], // I
    ["..###", "...#.", "...#.", "...#.", "...#.", "#..#.", ".##..", "....."], // J
    ["#...#", "#..#.", "#.#..", "##...", "#.#..", "#..#.", "#...#", "....."], // K
    ["#....", "#....", "#....", "#....", "#....", "#....", "#####", "....."], // L
    ["#...#", "##.##", "#.#.#", "#.#.#", "#...#", "#...#", "#...#", "....."], // M
    ["#...#", "#...#", "##..#", "#.#.#", "#..##", "#...#", "#...#", "....."], // N
    [".###.", "#...#", "#...#", "#...#", "#...#", "#...#", ".###.", "....."], // O
    ["####.", "#...#", "#...#", "####.", "#....", "#....", "#....", "....."], // P
    [".###.", "#...#", "#...#", "#...#", "#.#.#", "#..#.", ".##.#", "....."], // Q
    ["####.", "#...#", "#...#", "####.", "#.#..", "#..#.", "#...#", "....."], // R
    [".####", "#....", "#....", ".###.", "....#", "....#", "####.", "....."], // S
    ["#####", "..#..", "..#..", "..#..", "..#..", "..#..", "..#..", "....."], // T
    ["#...#", "#...#", "#...#", "#...#", "#...#", "#...#", ".###.", "....."], // U
    ["#...#", "#...#", "#...#", "#...#", "#...#", ".#.#.", "..#..", "....."], // V
    ["#...#", "#...#", "#...#", "#.#.#", "#.#.#", "#.#.#", ".#.#.", "....."], // W
    ["#...#", "#...#", ".#.#.", "..#..", ".#.#.", "#...#", "#...#", "....."], // X
    ["#...#", "#...#", ".#.#.", "..#..", "..#..", "..#..", "..#..", "....."], // Y
    ["#####", "....#", "...#.", "..#..", ".#...", "#....", "#####", "....."], // Z
    [".###.", ".#...", ".#...", ".#...", ".#...", ".#...", ".###.", "....."], // [
    [".....", "#....", ".#...", "..#..", "...#.", "....#", ".....", "....."], // \
    [".###.", "...#.", "...#.", "...#.", "...#.", "...#.", ".###.", "....."], // ]
    ["..#..", ".#.#.", "#...#", ".....", ".....", ".....", ".....", "....."], // ^
    [".....", ".....", ".....", ".....", ".....", ".....", ".....", "#####"], // _
    [".#...", "..#..", ".....", ".....", ".....", ".....", ".....", "....."], // `
    [".....", ".....", ".###.", "....#", ".####", "#...#", ".####", "....."], // a
    ["#....", "#....", "#.##.", "##..#", "#...#", "#...#", "####.", "....."], // b
    [".....", ".....", ".###.", "#....", "#....", "#...#", ".###.", "....."], // c
    ["....#", "....#", ".##.#", "#..##", "#...#", "#...#", ".####", "....."], // d
    [".....", ".....", ".###.", "#...#", "#####", "#....", ".###.", "....."], // e
    ["..##.", ".#..#", ".#...", "###..", ".#...", ".#...", ".#...", "....."], // f
    [".....", ".....", ".####", "#...#", "#...#", ".####", "....#", ".###."], // g
    ["#....", "#....", "#.##.", "##..#", "#...#", "#...#", "#...#", "....."], // h
    ["..#..", ".....", ".##..", "..#..", "..#..", "..#..", ".###.", "....."], // i
    ["...#.", ".....", "..##.", "...#.", "...#.", "...#.", "#..#.", ".##.."], // j
    ["#....", "#....", "#..#.", "#.#..", "##...", "#.#..", "#..#.", "....."], // k
    [".##..", "..#..", "..#..", "..#..", "..#..", "..#..", ".###.", "....."], // l
    [".....", ".....", "##.#.", "#.#.#", "#.#.#", "#.#.#", "#.#.#", "....."], // m
    [".....", ".....", "#.##.", "##..#", "#...#", "#...#", "#...#", "....."], // n
    [".....", ".....", ".###.", "#...#", "#...#", "#...#", ".###.", "....."], // o
    [".....", ".....", "####.", "#...#", "#...#", "####.", "#....", "#...."], // p
    [".....", ".....", ".####", "#...#", "#...#", ".####", "....#", "....#"], // q
    [".....", ".....", "#.##.", "##..#", "#....", "#....", "#....", "....."], // r
    [".....", ".....", ".####", "#....", ".###.", "....#", "####.", "....."], // s
    [".#...", ".#...", "###..", ".#...", ".#...", ".#..#", "..##.", "....."], // t
    [".....", ".....", "#...#", "#...#", "#...#", "#..##", ".##.#", "....."], // u
    [".....", ".....", "#...#", "#...#", "#...#", ".#.#.", "..#..", "....."], // v
    [".....", ".....", "#...#", "#...#", "#.#.#", "#.#.#", ".#.#.", "....."], // w
    [".....", ".....", "#...#", ".#.#.", "..#..", ".#.#.", "#...#", "....."], // x
    [".....", ".....", "#...#", "#...#", "#...#", ".####", "....#", ".###."], // y
    [".....", ".....", "#####", "...#.", "..#..", ".#...", "#####", "....."], // z
    ["...#.", "..#..", "..#..", ".#...", "..#..", "..#..", "...#.", "....."], // {
    ["..#..", "..#..", "..#..", "..#..", "..#..", "..#..", "..#..", "....."], // |
    [".#...", "..#..", "..#..", "...#.", "..#..", "..#..", ".#...", "....."], // }
    [".....", ".....", ".#...", "#.#.#", "...#.", ".....", ".....", "....."], // ~
];

/// Drawn for characters outside ASCII 32..=126.
const MISSING: [u8; GLYPH_HEIGHT] =
    [0b11111, 0b10001, 0b10001, 0b10001, 0b10001, 0b10001, 0b11111, 0];

/// [`ART`] as bit rows (bit 4 = leftmost column), converted at compile time; a malformed
/// picture is a compile error.
const GLYPHS: [[u8; GLYPH_HEIGHT]; 95] = {
    let mut out = [[0u8; GLYPH_HEIGHT]; 95];
    let mut g = 0;
    while g < 95 {
        let mut r = 0;
        while r < GLYPH_HEIGHT {
            let row = ART[g][r].as_bytes();
            assert!(row.len() == GLYPH_WIDTH, "glyph rows are 5 characters");
            let mut c = 0;
            while c < GLYPH_WIDTH {
                match row[c] {
                    b'#' => out[g][r] |= 1 << (GLYPH_WIDTH - 1 - c),
                    b'.' => {}
                    _ => panic!("glyph pictures use only '#' and '.'"),
                }
                c += 1;
            }
            r += 1;
        }
        g += 1;
    }
    out
};

/// The bit rows of `c` (bit 4 = leftmost column); a hollow box for unsupported characters.
pub fn glyph(c: char) -> [u8; GLYPH_HEIGHT] {
    match c {
        ' '..='~' => GLYPHS[c as usize - ' ' as usize],
        _ => MISSING,
    }
}

/// Width in pixels of `text` drawn by [`draw_text`] at `scale`: from the first glyph's left
/// edge to the last glyph's right edge (0 for empty text or scale 0).
pub fn text_width(text: &str, scale: usize) -> usize {
    match text.chars().count() {
        0 => 0,
        n => (n - 1).saturating_mul(ADVANCE).saturating_add(GLYPH_WIDTH).saturating_mul(scale),
    }
}

/// Height in pixels of a line of text at `scale`, descenders included.
pub fn text_height(scale: usize) -> usize {
    GLYPH_HEIGHT.saturating_mul(scale)
}

/// Draws one line of `text` into an interleaved RGB buffer `width` pixels wide, its top-left
/// corner at (`x`, `y`), each font pixel as a `scale` x `scale` square of `ink`.
///
/// The image height is `rgb.len() / (3 * width)`; whatever falls outside is clipped, so
/// any position and scale is safe. The ink stays within [`text_width`] x [`text_height`].
///
/// ```
/// use clothsort::plot::{draw_text, text_width};
/// let (w, h) = (120, 30);
/// let mut rgb = vec![255u8; w * h * 3];
/// let label = "acc 42.5%";
/// draw_text(&mut rgb, w, (w - text_width(label, 2)) / 2, 7, label, 2, [0, 0, 0]);
/// ```
pub fn draw_text(
    rgb: &mut [u8],
    width: usize,
    x: usize,
    y: usize,
    text: &str,
    scale: usize,
    ink: [u8; 3],
) {
    let (x, y) = (x as u128, y as u128);
    draw_glyphs(
        rgb,
        width,
        text,
        scale,
        |(tx0, tx1), (ty0, ty1)| ((x + tx0, x + tx1), (y + ty0, y + ty1)),
        ink,
    );
}

/// Draws `text` rotated a quarter turn anticlockwise (reading bottom to top, as a y-axis
/// label): its box is [`text_height`] wide and [`text_width`] tall, top-left at (`x`, `y`).
pub fn draw_text_up(
    rgb: &mut [u8],
    width: usize,
    x: usize,
    y: usize,
    text: &str,
    scale: usize,
    ink: [u8; 3],
) {
    let n = text.chars().count() as u128;
    let len =
        if n == 0 { 0 } else { ((n - 1) * ADVANCE as u128 + GLYPH_WIDTH as u128) * scale as u128 };
    let (x, y) = (x as u128, y as u128);
    draw_glyphs(
        rgb,
        width,
        text,
        scale,
        |(tx0, tx1), (ty0, ty1)| ((x + ty0, x + ty1), (y + len - tx1, y + len - tx0)),
        ink,
    );
}

/// Paints every inked font pixel of `text` as the image rectangle that `place` maps its
/// text-space square (x0..x1, y0..y1) to, clipped to the buffer.
fn draw_glyphs(
    rgb: &mut [u8],
    width: usize,
    text: &str,
    scale: usize,
    place: impl Fn((u128, u128), (u128, u128)) -> ((u128, u128), (u128, u128)),
    ink: [u8; 3],
) {
    if width == 0 {
        return;
    }
    let height = rgb.len() / 3 / width;
    let s = scale as u128;
    for (k, c) in text.chars().enumerate() {
        for (row, bits) in glyph(c).iter().enumerate() {
            for col in 0..GLYPH_WIDTH {
                if bits & (1 << (GLYPH_WIDTH - 1 - col)) == 0 {
                    continue;
                }
                let tx0 = (k as u128 * ADVANCE as u128 + col as u128) * s;
                let ty0 = row as u128 * s;
                let ((x0, x1), (y0, y1)) = place((tx0, tx0 + s), (ty0, ty0 + s));
                let (x1, y1) = (x1.min(width as u128) as usize, y1.min(height as u128) as usize);
                for py in (y0.min(y1 as u128) as usize)..y1 {
                    for px in (x0.min(x1 as u128) as usize)..x1 {
                        rgb[(py * width + px) * 3..][..3].copy_from_slice(&ink);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bounding box (x0, y0, x1, y1), exclusive, of the pixels that differ from white.
    fn ink_box(rgb: &[u8], width: usize) -> Option<(usize, usize, usize, usize)> {
        let mut b: Option<(usize, usize, usize, usize)> = None;
        for (i, px) in rgb.chunks(3).enumerate() {
            if px != [255, 255, 255] {
                let (x, y) = (i % width, i / width);
                let (x0, y0, x1, y1) = b.unwrap_or((x, y, x + 1, y + 1));
                b = Some((x0.min(x), y0.min(y), x1.max(x + 1), y1.max(y + 1)));
            }
        }
        b
    }

    #[test]
    fn every_printable_character_has_its_own_glyph() {
        for c in '!'..='~' {
            assert!(glyph(c).iter().any(|&r| r != 0), "{c:?} is blank");
            assert_ne!(glyph(c), MISSING, "{c:?} is the missing-glyph box");
        }
        assert!(glyph(' ').iter().all(|&r| r == 0));
        assert_ne!(glyph('O'), glyph('0'));
        assert_ne!(glyph('l'), glyph('1'));
        assert_ne!(glyph('I'), glyph('l'));
        for (i, a) in GLYPHS.iter().enumerate() {
            for b in &GLYPHS[i + 1..] {
                assert_ne!(a, b, "two characters share the glyph of {:?}", (i as u8 + 32) as char);
            }
        }
        assert_eq!(glyph('é'), MISSING);
        assert_eq!(glyph('\t'), MISSING);
    }

    #[test]
    fn text_width_matches_the_inked_pixels() {
        // Texts whose first and last glyphs touch both outer columns.
        for (text, scale) in [("M", 1), ("HIM", 2), ("Acc (%) = 42.5", 3), ("W_W", 1)] {
            let (w, h) = (300, 40);
            let mut rgb = vec![255u8; w * h * 3];
            draw_text(&mut rgb, w, 7, 3, text, scale, [0, 0, 0]);
            let (x0, y0, x1, y1) = ink_box(&rgb, w).unwrap();
            assert_eq!((x0, x1 - x0), (7, text_width(text, scale)), "{text}");
            assert!(y0 >= 3 && y1 - 3 <= text_height(scale), "{text}");
        }
        assert_eq!(text_width("", 4), 0);
        assert_eq!(text_width("ab", 0), 0);
        assert_eq!(text_width("héllo", 1), 5 * ADVANCE - 1);
    }

    #[test]
    fn rotated_text_fits_its_box() {
        let (w, h) = (40, 120);
        let mut rgb = vec![255u8; w * h * 3];
        draw_text_up(&mut rgb, w, 5, 10, "MW", 2, [9, 9, 9]);
        let (x0, y0, x1, y1) = ink_box(&rgb, w).unwrap();
        assert_eq!((y0, y1 - y0), (10, text_width("MW", 2)));
        assert!(x0 >= 5 && x1 - 5 <= text_height(2));
    }

    #[test]
    fn drawing_is_clipped_at_every_edge() {
        let (w, h) = (20, 10);
        let mut rgb = vec![255u8; w * h * 3];
        draw_text(&mut rgb, w, 15, 6, "clipped text", 2, [1, 2, 3]);
        draw_text(&mut rgb, w, usize::MAX - 3, usize::MAX, "x", 5, [1, 2, 3]);
        draw_text_up(&mut rgb, w, 18, 0, "long rotated text", 3, [1, 2, 3]);
        draw_text(&mut rgb, 0, 0, 0, "x", 1, [0, 0, 0]);
        draw_text(&mut [], 5, 0, 0, "x", 1, [0, 0, 0]);
        assert!(rgb.chunks(3).any(|p| p == [1, 2, 3]));
        draw_text(&mut rgb, w, 1, 1, "huge", usize::MAX, [4, 5, 6]);
        draw_text_up(&mut rgb, w, 0, 0, "huge", usize::MAX / 7, [4, 5, 6]);
        assert_eq!(text_width("huge", usize::MAX), usize::MAX);
    }
}
