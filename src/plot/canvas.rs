//! An RGB pixel buffer with the few anti-aliased primitives charts need: rectangles, thick
//! line segments and filled marker shapes.

/// An interleaved 8-bit RGB image, rows top to bottom.
pub(crate) struct Canvas {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
}

/// Marker shapes, cycled through by series index.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Marker {
    Circle,
    Square,
    TriangleUp,
    Diamond,
    TriangleDown,
}

impl Marker {
    pub const ALL: [Marker; 5] =
        [Marker::Circle, Marker::Square, Marker::TriangleUp, Marker::Diamond, Marker::TriangleDown];

    /// Whether the offset (`dx`, `dy`) from the centre (y down) lies inside the marker of
    /// radius `r`. The shapes are sized to look about equally heavy.
    fn contains(self, dx: f64, dy: f64, r: f64) -> bool {
        match self {
            Marker::Circle => dx * dx + dy * dy <= r * r,
            Marker::Square => dx.abs().max(dy.abs()) <= 0.85 * r,
            Marker::Diamond => dx.abs() + dy.abs() <= 1.2 * r,
            Marker::TriangleUp => triangle(dx, dy, 1.2 * r),
            Marker::TriangleDown => triangle(dx, -dy, 1.2 * r),
        }
    }
}

/// Inside the upward equilateral triangle of circumradius `r` centred on the origin?
fn triangle(dx: f64, dy: f64, r: f64) -> bool {
    // Bottom edge at y = r/2, apex at y = -r; the sides have slope sqrt(3).
    let s3 = 3f64.sqrt();
    dy <= 0.5 * r && s3 * dx.abs() - dy <= r
}

impl Canvas {
    /// A canvas filled with `background`.
    pub fn new(width: usize, height: usize, background: [u8; 3]) -> Self {
        let rgb = background.iter().copied().cycle().take(width * height * 3).collect();
        Canvas { width, height, rgb }
    }

    /// The colour at (`x`, `y`); `None` outside.
    pub fn get(&self, x: usize, y: usize) -> Option<[u8; 3]> {
        (x < self.width && y < self.height).then(|| {
            let i = (y * self.width + x) * 3;
            [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
        })
    }

    /// Mixes `ink` into (`x`, `y`) with opacity `alpha` in [0, 1]; outside pixels are ignored.
    pub fn blend(&mut self, x: i64, y: i64, ink: [u8; 3], alpha: f64) {
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height || alpha <= 0.0 {
            return;
        }
        let a = alpha.min(1.0);
        let i = (y as usize * self.width + x as usize) * 3;
        for (old, new) in self.rgb[i..i + 3].iter_mut().zip(ink) {
            *old = (f64::from(*old) * (1.0 - a) + f64::from(new) * a).round() as u8;
        }
    }

    /// Fills the pixels x0..x1, y0..y1 (clipped).
    pub fn fill_rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, ink: [u8; 3]) {
        for y in y0.max(0)..y1.min(self.height as i64) {
            for x in x0.max(0)..x1.min(self.width as i64) {
                self.blend(x, y, ink, 1.0);
            }
        }
    }

    /// A one-pixel outline just inside x0..x1, y0..y1.
    pub fn stroke_rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, ink: [u8; 3]) {
        self.fill_rect(x0, y0, x1, y0 + 1, ink);
        self.fill_rect(x0, y1 - 1, x1, y1, ink);
        self.fill_rect(x0, y0, x0 + 1, y1, ink);
        self.fill_rect(x1 - 1, y0, x1, y1, ink);
    }

    /// An anti-aliased segment `thickness` pixels wide with round ends, in pixel-centre
    /// coordinates (pixel (i, j) covers i-0.5..i+0.5).
    pub fn line(
        &mut self,
        (x0, y0): (f64, f64),
        (x1, y1): (f64, f64),
        thickness: f64,
        ink: [u8; 3],
    ) {
        let half = thickness / 2.0;
        let reach = half + 1.0;
        let (dx, dy) = (x1 - x0, y1 - y0);
        let len2 = dx * dx + dy * dy;
        let (xa, xb) = (x0.min(x1) - reach, x0.max(x1) + reach);
        let (ya, yb) = (y0.min(y1) - reach, y0.max(y1) + reach);
        let clip = |v: f64, n: usize| v.clamp(-1.0, n as f64) as i64;
        for py in clip(ya.floor(), self.height)..=clip(yb.ceil(), self.height) {
            for px in clip(xa.floor(), self.width)..=clip(xb.ceil(), self.width) {
                let (qx, qy) = (px as f64 - x0, py as f64 - y0);
                let t = if len2 > 0.0 { ((qx * dx + qy * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
                let d = ((qx - t * dx).powi(2) + (qy - t * dy).powi(2)).sqrt();
                self.blend(px, py, ink, (half + 0.5 - d).clamp(0.0, 1.0));
            }
        }
    }

    /// A filled marker of radius `r` centred on (`cx`, `cy`), edges anti-aliased by 4x4
    /// supersampling. The centre pixel always gets the full `ink`.
    pub fn marker(&mut self, shape: Marker, (cx, cy): (f64, f64), r: f64, ink: [u8; 3]) {
        let reach = (1.3 * r).ceil() as i64 + 1;
        let (ix, iy) = (cx.round() as i64, cy.round() as i64);
        for py in iy - reach..=iy + reach {
            for px in ix - reach..=ix + reach {
                let mut hits = 0;
                for sy in 0..4 {
                    for sx in 0..4 {
                        let dx = px as f64 - 0.375 + 0.25 * f64::from(sx) - cx;
                        let dy = py as f64 - 0.375 + 0.25 * f64::from(sy) - cy;
                        hits += u32::from(shape.contains(dx, dy, r));
                    }
                }
                self.blend(px, py, ink, f64::from(hits) / 16.0);
            }
        }
        if cx.is_finite() && cy.is_finite() {
            self.blend(ix, iy, ink, 1.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_clip_and_hit_their_pixels() {
        let mut c = Canvas::new(30, 20, [255, 255, 255]);
        c.line((-50.0, 10.0), (80.0, 10.0), 3.0, [0, 0, 255]);
        assert_eq!(c.get(15, 10), Some([0, 0, 255]));
        assert_eq!(c.get(15, 5), Some([255, 255, 255]));
        for shape in Marker::ALL {
            c.marker(shape, (5.0, 4.0), 3.0, [200, 0, 0]);
            assert_eq!(c.get(5, 4), Some([200, 0, 0]), "{shape:?}");
        }
        c.marker(Marker::Circle, (-100.0, 1e9), 4.0, [1, 1, 1]);
        c.fill_rect(-5, -5, 100, 2, [0, 0, 0]);
        assert_eq!(c.get(29, 1), Some([0, 0, 0]));
        assert_eq!(c.get(30, 1), None);
    }
}
