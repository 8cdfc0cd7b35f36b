//! Scenes to SVG text: every shape one `<path>`, text included as glyph outlines, so the file
//! looks the same in every viewer.

use std::fmt::Write as _;

use super::scene::{Rgb, Scene, Seg};

fn hex(c: Rgb) -> String {
    format!("#{:02x}{:02x}{:02x}", c.0, c.1, c.2)
}

/// Two decimals are a hundredth of a pixel: finer than any viewer shows.
fn num(x: f32) -> String {
    let s = format!("{x:.2}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.into()
    }
}

pub fn to_svg(scene: &Scene) -> String {
    let (w, h) = (scene.width, scene.height);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\">\n<rect width=\"{w}\" height=\"{h}\" fill=\"{}\"/>\n",
        hex(scene.background)
    );
    for shape in &scene.shapes {
        let mut d = String::new();
        for seg in &shape.path {
            let _ = match *seg {
                Seg::Move(x, y) => write!(d, "M{} {}", num(x), num(y)),
                Seg::Line(x, y) => write!(d, "L{} {}", num(x), num(y)),
                Seg::Quad(a, b, x, y) => write!(d, "Q{} {} {} {}", num(a), num(b), num(x), num(y)),
                Seg::Cubic(a, b, c, e, x, y) => write!(
                    d,
                    "C{} {} {} {} {} {}",
                    num(a),
                    num(b),
                    num(c),
                    num(e),
                    num(x),
                    num(y)
                ),
                Seg::Close => write!(d, "Z"),
            };
        }
        let fill = shape.fill.map_or("none".to_string(), hex);
        let stroke = match shape.stroke {
            Some((c, width)) => format!(
                " stroke=\"{}\" stroke-width=\"{}\" stroke-linecap=\"round\" stroke-linejoin=\"round\"",
                hex(c),
                num(width)
            ),
            None => String::new(),
        };
        let _ = writeln!(s, "<path d=\"{d}\" fill=\"{fill}\"{stroke}/>");
    }
    s.push_str("</svg>\n");
    s
}
