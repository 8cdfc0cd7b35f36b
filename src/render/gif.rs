//! Frames to an animated GIF with the gif crate: one global palette (the scene's own colours
//! exactly, then a 6×6×6 cube for anti-aliased edges), and each frame after the first stored
//! as the rectangle that changed, so a still background costs nothing.

use std::collections::HashMap;

use gif::{DisposalMethod, Encoder, Frame, Repeat};
use tiny_skia::Pixmap;

use super::scene::Rgb;
use super::RenderError;

/// Maps RGB to palette indices, remembering every colour it has seen.
struct Palette {
    colours: Vec<Rgb>,
    cache: HashMap<Rgb, u8>,
}

impl Palette {
    /// `exact` first (at most 40 colours), then the cube.
    fn new(exact: &[Rgb]) -> Self {
        let mut colours: Vec<Rgb> = Vec::with_capacity(256);
        for c in exact.iter().take(40) {
            if !colours.contains(c) {
                colours.push(*c);
            }
        }
        for r in 0..6u8 {
            for g in 0..6u8 {
                for b in 0..6u8 {
                    colours.push(Rgb(r * 51, g * 51, b * 51));
                }
            }
        }
        Palette {
            colours,
            cache: HashMap::new(),
        }
    }

    fn index(&mut self, c: Rgb) -> u8 {
        if let Some(&i) = self.cache.get(&c) {
            return i;
        }
        let d = |p: &Rgb| {
            let (dr, dg, db) = (
                i32::from(p.0) - i32::from(c.0),
                i32::from(p.1) - i32::from(c.1),
                i32::from(p.2) - i32::from(c.2),
            );
            dr * dr + dg * dg + db * db
        };
        // The first of equally near entries wins, so the result does not depend on hashing.
        let mut best = 0;
        for (i, p) in self.colours.iter().enumerate() {
            if d(p) < d(&self.colours[best]) {
                best = i;
            }
        }
        let i = best as u8;
        self.cache.insert(c, i);
        i
    }

    fn bytes(&self) -> Vec<u8> {
        self.colours.iter().flat_map(|c| [c.0, c.1, c.2]).collect()
    }
}

/// An animated GIF being written into memory.
pub struct GifWriter {
    palette: Palette,
    width: u16,
    height: u16,
    previous: Option<Vec<u8>>,
    frames: Vec<(Vec<u8>, u16)>,
}

impl GifWriter {
    pub fn new(width: u32, height: u32, exact: &[Rgb]) -> Result<Self, RenderError> {
        let size = RenderError::Size { width, height };
        Ok(GifWriter {
            palette: Palette::new(exact),
            width: u16::try_from(width).map_err(|_| size.clone())?,
            height: u16::try_from(height).map_err(|_| size)?,
            previous: None,
            frames: Vec::new(),
        })
    }

    /// Adds a frame shown for `delay_cs` hundredths of a second.
    pub fn push(&mut self, pm: &Pixmap, delay_cs: u16) {
        let indexed: Vec<u8> = pm
            .pixels()
            .iter()
            .map(|p| self.palette.index(Rgb(p.red(), p.green(), p.blue())))
            .collect();
        self.frames.push((indexed, delay_cs.max(2)));
    }

    /// Encodes every frame; the animation loops.
    pub fn finish(mut self) -> Result<Vec<u8>, RenderError> {
        let mut out = Vec::new();
        let palette = self.palette.bytes();
        let encode = |e: gif::EncodingError| RenderError::Encode(e.to_string());
        {
            let mut enc =
                Encoder::new(&mut out, self.width, self.height, &palette).map_err(encode)?;
            enc.set_repeat(Repeat::Infinite).map_err(encode)?;
            let (w, h) = (usize::from(self.width), usize::from(self.height));
            for (indexed, delay) in std::mem::take(&mut self.frames) {
                let (left, top, fw, fh) = match &self.previous {
                    Some(prev) => changed_rect(prev, &indexed, w, h),
                    None => (0, 0, w, h),
                };
                let mut buffer = Vec::with_capacity(fw * fh);
                for y in top..top + fh {
                    buffer.extend_from_slice(&indexed[y * w + left..y * w + left + fw]);
                }
                let frame = Frame {
                    delay,
                    dispose: DisposalMethod::Keep,
                    left: left as u16,
                    top: top as u16,
                    width: fw as u16,
                    height: fh as u16,
                    buffer: buffer.into(),
                    ..Frame::default()
                };
                enc.write_frame(&frame).map_err(encode)?;
                self.previous = Some(indexed);
            }
        }
        Ok(out)
    }
}

/// The smallest rectangle `(left, top, width, height)` holding every pixel that differs
/// (one pixel if none does: a GIF frame cannot be empty).
fn changed_rect(a: &[u8], b: &[u8], w: usize, h: usize) -> (usize, usize, usize, usize) {
    let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
    for y in 0..h {
        let (ra, rb) = (&a[y * w..(y + 1) * w], &b[y * w..(y + 1) * w]);
        if ra == rb {
            continue;
        }
        y0 = y0.min(y);
        y1 = y1.max(y);
        if let Some(first) = ra.iter().zip(rb).position(|(p, q)| p != q) {
            x0 = x0.min(first);
        }
        if let Some(last) = ra.iter().zip(rb).rposition(|(p, q)| p != q) {
            x1 = x1.max(last);
        }
    }
    if x0 > x1 || y0 > y1 {
        return (0, 0, 1, 1);
    }
    (x0, y0, x1 - x0 + 1, y1 - y0 + 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn changed_rect_bounds_exactly_the_differing_pixels() {
        let a = vec![0u8; 5 * 4];
        let mut b = a.clone();
        b[5 + 1] = 1; // (1, 1)
        b[2 * 5 + 3] = 1; // (3, 2)
        assert_eq!(changed_rect(&a, &b, 5, 4), (1, 1, 3, 2));
        assert_eq!(changed_rect(&a, &a, 5, 4), (0, 0, 1, 1));
    }

    #[test]
    fn exact_colours_map_to_themselves() {
        let mut p = Palette::new(&[Rgb(220, 20, 20), Rgb(1, 2, 3)]);
        assert_eq!(p.index(Rgb(220, 20, 20)), 0);
        assert_eq!(p.index(Rgb(1, 2, 3)), 1);
        // Pure white is a cube corner.
        let w = p.index(Rgb(255, 255, 255)) as usize;
        assert_eq!(p.colours[w], Rgb(255, 255, 255));
    }
}
