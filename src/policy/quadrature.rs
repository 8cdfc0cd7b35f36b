//! Adaptive Gauss–Kronrod (7, 15) quadrature: the reference that the distribution tests check
//! entropies and normalisation against, and how `crane-rl dist` gets the squashed Gaussian's
//! action-space entropy and mean, which have no closed form.

/// Kronrod nodes on [0, 1] (symmetric) and weights; Gauss weights of the 7-point rule on the
/// odd-indexed nodes.
const XK: [f64; 8] = [
    0.991_455_371_120_812_6,
    0.949_107_912_342_758_5,
    0.864_864_423_359_769_1,
    0.741_531_185_599_394_4,
    0.586_087_235_467_691_1,
    0.405_845_151_377_397_2,
    0.207_784_955_007_898_5,
    0.0,
];
const WK: [f64; 8] = [
    0.022_935_322_010_529_22,
    0.063_092_092_629_978_55,
    0.104_790_010_322_250_2,
    0.140_653_259_715_525_9,
    0.169_004_726_639_267_9,
    0.190_350_578_064_785_4,
    0.204_432_940_075_298_9,
    0.209_482_141_084_727_8,
];
const WG: [f64; 4] = [
    0.129_484_966_168_869_7,
    0.279_705_391_489_276_7,
    0.381_830_050_505_118_9,
    0.417_959_183_673_469_4,
];

fn gk15(f: &mut dyn FnMut(f64) -> f64, a: f64, b: f64) -> (f64, f64) {
    let c = 0.5 * (a + b);
    let h = 0.5 * (b - a);
    let fc = f(c);
    let mut k = WK[7] * fc;
    let mut g = WG[3] * fc;
    for i in 0..7 {
        let dx = h * XK[i];
        let s = f(c - dx) + f(c + dx);
        k += WK[i] * s;
        if i % 2 == 1 {
            g += WG[i / 2] * s;
        }
    }
    (k * h, ((k - g) * h).abs())
}

fn adapt(f: &mut dyn FnMut(f64) -> f64, a: f64, b: f64, tol: f64, depth: u32) -> f64 {
    let (k, err) = gk15(f, a, b);
    // The relative floor stops refinement where only rounding is left to gain.
    if err <= tol.max(1e-13 * k.abs()) || depth == 0 {
        return k;
    }
    let m = 0.5 * (a + b);
    adapt(f, a, m, 0.5 * tol, depth - 1) + adapt(f, m, b, 0.5 * tol, depth - 1)
}

/// ∫ f over [a, b], split at `breaks` (sorted, inside (a, b)) and into `panels` equal panels
/// between them, each refined adaptively to an absolute tolerance of `tol` in all.
pub fn integrate(f: &mut dyn FnMut(f64) -> f64, a: f64, b: f64, breaks: &[f64], tol: f64) -> f64 {
    let mut pts = vec![a];
    pts.extend(breaks.iter().copied().filter(|x| *x > a && *x < b));
    pts.push(b);
    let panels = 16;
    let n = (pts.len() - 1) * panels;
    let mut total = 0.0;
    for w in pts.windows(2) {
        let step = (w[1] - w[0]) / panels as f64;
        for j in 0..panels {
            let lo = w[0] + step * j as f64;
            let hi = if j + 1 == panels { w[1] } else { lo + step };
            total += adapt(f, lo, hi, tol / n as f64, 24);
        }
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integrates_known_functions() {
        let v = integrate(&mut |x: f64| x.exp(), 0.0, 1.0, &[], 1e-14);
        assert!((v - (std::f64::consts::E - 1.0)).abs() < 1e-14);
        // A narrow peak found through a break point.
        let s = 1e-4;
        let g = integrate(
            &mut |x: f64| (-(x - 0.3) * (x - 0.3) / (2.0 * s * s)).exp(),
            0.0,
            1.0,
            &[0.3],
            1e-16,
        );
        let exact = s * (2.0 * std::f64::consts::PI).sqrt();
        assert!((g - exact).abs() < 1e-12 * exact.max(1.0), "{g} vs {exact}");
        // An integrable log singularity at the end.
        let l = integrate(&mut |x: f64| x.ln(), 0.0, 1.0, &[1e-12, 1e-8, 1e-4], 1e-12);
        assert!((l + 1.0).abs() < 1e-9, "{l}");
    }
}
