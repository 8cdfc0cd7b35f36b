//! Drawing one figure twice, as PNG (plotters' bitmap backend, encoded with `png`) and as SVG
//! (text kept as `<text>`), with the DejaVu Sans font embedded in the binary: PNG text renders
//! on a machine without any system font.
//!
//! A figure is a value implementing [`Draw`]; [`render`] draws it on both backends. Colours:
//! one hue per distribution family ([`family_colour`]), shades for several groups of a family.

use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use super::Output;
use crate::error::{Error, Result};

/// The font family name figures ask for; [`render`] registers the embedded font under it.
pub const FONT: &str = "sans-serif";

/// DejaVu Sans 2.37 (Bitstream Vera licence, assets/fonts/LICENSE-DejaVu.txt).
static DEJAVU_SANS: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// Registers the embedded font once per process.
fn ensure_font() -> Result<()> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        let normal = register_font(FONT, FontStyle::Normal, DEJAVU_SANS).is_ok();
        // Bold and italic requests are drawn with the same face rather than failing.
        let bold = register_font(FONT, FontStyle::Bold, DEJAVU_SANS).is_ok();
        normal && bold
    });
    if ok {
        Ok(())
    } else {
        Err(Error::Runtime(
            "the embedded DejaVu Sans font does not load".into(),
        ))
    }
}

/// The result of drawing on a backend.
pub type DrawResult = std::result::Result<(), Box<dyn std::error::Error>>;

/// A figure that can be drawn on any plotters backend.
pub trait Draw {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static;
}

/// A rendered figure: file stem, what it shows (for index.md), and both encodings.
pub struct Figure {
    pub name: String,
    pub caption: String,
    pub png: Vec<u8>,
    pub svg: String,
}

impl Figure {
    /// The PNG and the SVG as report files under `figures/`.
    pub fn outputs(self) -> Vec<Output> {
        vec![
            Output {
                path: format!("figures/{}.png", self.name).into(),
                bytes: self.png,
            },
            Output {
                path: format!("figures/{}.svg", self.name).into(),
                bytes: self.svg.into_bytes(),
            },
        ]
    }
}

fn draw_err(name: &str, e: impl std::fmt::Display) -> Error {
    Error::Runtime(format!("figure {name}: {e}"))
}

/// Draws `fig` as a `size` (width, height in pixels) PNG and SVG.
pub fn render(name: &str, caption: &str, size: (u32, u32), fig: &impl Draw) -> Result<Figure> {
    ensure_font()?;
    let (w, h) = size;
    let mut rgb = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_err(name, e))?;
        fig.draw(&root).map_err(|e| draw_err(name, e))?;
        root.present().map_err(|e| draw_err(name, e))?;
    }
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw_err(name, e))?;
        fig.draw(&root).map_err(|e| draw_err(name, e))?;
        root.present().map_err(|e| draw_err(name, e))?;
    }
    Ok(Figure {
        name: name.into(),
        caption: caption.into(),
        png: encode_png(&rgb, w, h).map_err(|e| draw_err(name, e))?,
        svg,
    })
}

fn encode_png(rgb: &[u8], w: u32, h: u32) -> std::result::Result<Vec<u8>, png::EncodingError> {
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        // Plots are flat colour: no filter and the strongest deflate make them about a tenth
        // of the default encoding's size (1400 × 6500: 7.9 MB → 0.63 MB), which matters for a
        // report kept in git.
        enc.set_compression(png::Compression::Best);
        enc.set_filter(png::FilterType::NoFilter);
        let mut writer = enc.write_header()?;
        writer.write_image_data(rgb)?;
    }
    Ok(bytes)
}

/// The base hue of a distribution family (the same in every figure).
pub fn family_colour(distribution: &str) -> RGBColor {
    match crate::policy::family(distribution) {
        Ok(f) => RGBColor(f.colour.0, f.colour.1, f.colour.2),
        Err(_) => RGBColor(148, 103, 189),
    }
}

/// The colour of the `k`-th group of a family: the base hue, then darker and lighter shades.
pub fn shade(base: RGBColor, k: usize) -> RGBColor {
    let RGBColor(r, g, b) = base;
    let mix = |c: u8, t: f64, to: f64| (c as f64 + (to - c as f64) * t).round() as u8;
    match k % 4 {
        0 => base,
        1 => RGBColor(mix(r, 0.45, 0.0), mix(g, 0.45, 0.0), mix(b, 0.45, 0.0)),
        2 => RGBColor(
            mix(r, 0.45, 255.0),
            mix(g, 0.45, 255.0),
            mix(b, 0.45, 255.0),
        ),
        _ => RGBColor(mix(r, 0.7, 0.0), mix(g, 0.7, 0.0), mix(b, 0.7, 0.0)),
    }
}

/// Colours of a list of groups given by their distributions: the k-th group of a family gets
/// [`shade`]`(family, k)`.
pub fn group_colours<'a>(distributions: impl IntoIterator<Item = &'a str>) -> Vec<RGBColor> {
    let mut seen: Vec<&str> = Vec::new();
    distributions
        .into_iter()
        .map(|d| {
            let k = seen.iter().filter(|s| **s == d).count();
            seen.push(d);
            shade(family_colour(d), k)
        })
        .collect()
}

/// Text style of tick labels, axis descriptions and titles, in pixels.
pub fn text(size: u32) -> TextStyle<'static> {
    (FONT, size).into_font().color(&BLACK)
}
