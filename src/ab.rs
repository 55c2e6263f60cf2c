//! A/B comparison of two versions of a graph (SPEC §6, `rilievo ab`): the
//! same height port evaluated under two sets of variants and `--set`s, with
//! one engine, so that B recomputes only what its changes reach. The sheet
//! shows A and B shaded under the same raking light side by side and the
//! signed difference B − A (red where B is higher, blue where it is lower,
//! white where they agree, full colour at the largest difference); the
//! metrics give both height ranges and the difference's size.

use rilievo_nodes::Raster;
use rilievo_nodes::render_preview::{RakingLight, relative_heights, shade, srgb8};
use serde_json::{Value as Json, json};

/// The light of the sheet's shaded renders: the render_preview default.
pub const SHEET_LIGHT: RakingLight = RakingLight {
    azimuth_deg: 135.0,
    elevation_deg: 25.0,
    ambient: 0.15,
    shadows: true,
};

/// Gap between the sheet's three panels, in pixels.
pub const GUTTER: usize = 8;

/// Heights without a pitch stand this fraction of the width high in the
/// renders (render_preview's default).
const DEPTH_FRAC: f64 = 0.02;

/// The shaded render of `h`, heights in the unit of `pitch` (or relative).
fn render(h: &Raster<f32>, pitch: Option<f64>) -> Raster<[u8; 3]> {
    let s = match pitch {
        Some(p) => shade(
            &h.map(|&z| if z.is_finite() { z } else { 0.0 }),
            p,
            &SHEET_LIGHT,
        ),
        None => shade(&relative_heights(h, DEPTH_FRAC), 1.0, &SHEET_LIGHT),
    };
    s.map(|&v| {
        let g = srgb8(v);
        [g, g, g]
    })
}

/// The colour of a difference `d` when the largest one is `max`.
fn diff_colour(d: f32, max: f32) -> [u8; 3] {
    let t = if max > 0.0 && d.is_finite() {
        (d / max).clamp(-1.0, 1.0)
    } else {
        0.0
    };
    let fade = |t: f32| (255.0 * (1.0 - t.abs())).round() as u8;
    if t >= 0.0 {
        [255, fade(t), fade(t)]
    } else {
        [fade(t), fade(t), 255]
    }
}

/// The comparison sheet of `a` and `b` (the same size): A shaded, B
/// shaded, B − A, left to right with a gray gutter.
pub fn sheet(a: &Raster<f32>, b: &Raster<f32>, pitch: Option<f64>) -> Raster<[u8; 3]> {
    let (w, h) = a.size();
    let max = a
        .data()
        .iter()
        .zip(b.data())
        .map(|(x, y)| (y - x).abs())
        .filter(|d| d.is_finite())
        .fold(0f32, f32::max);
    let (ra, rb) = (render(a, pitch), render(b, pitch));
    Raster::from_fn(3 * w + 2 * GUTTER, h, |x, y| {
        let (panel, px) = (x / (w + GUTTER), x % (w + GUTTER));
        if px >= w {
            return [128, 128, 128];
        }
        match panel {
            0 => *ra.at(px, y),
            1 => *rb.at(px, y),
            _ => diff_colour(b.at(px, y) - a.at(px, y), max),
        }
    })
}

/// Range and mean of the finite values of `h`.
fn summary(h: &Raster<f32>) -> Json {
    let v: Vec<f64> = h
        .data()
        .iter()
        .filter(|z| z.is_finite())
        .map(|&z| f64::from(z))
        .collect();
    let n = v.len().max(1) as f64;
    json!({
        "min": v.iter().copied().fold(f64::INFINITY, f64::min),
        "max": v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        "mean": v.iter().sum::<f64>() / n,
    })
}

/// The difference B − A: largest magnitude, RMS, mean, and the fraction of
/// samples that differ by more than 10⁻⁶ of A's range.
pub fn difference(a: &Raster<f32>, b: &Raster<f32>) -> Json {
    let (mut max, mut sq, mut sum, mut n) = (0f64, 0f64, 0f64, 0usize);
    let range = {
        let s = summary(a);
        (s["max"].as_f64().unwrap_or(0.0) - s["min"].as_f64().unwrap_or(0.0)).abs()
    };
    let mut changed = 0usize;
    for (x, y) in a.data().iter().zip(b.data()) {
        let d = f64::from(y - x);
        if !d.is_finite() {
            continue;
        }
        n += 1;
        max = max.max(d.abs());
        sq += d * d;
        sum += d;
        changed += usize::from(d.abs() > 1e-6 * range.max(f64::MIN_POSITIVE));
    }
    let n = n.max(1) as f64;
    json!({
        "max_abs": max,
        "rms": (sq / n).sqrt(),
        "mean": sum / n,
        "changed_fraction": changed as f64 / n,
        "identical": changed == 0,
    })
}

/// The metrics of a comparison (see the module doc).
pub fn metrics(a: &Raster<f32>, b: &Raster<f32>) -> Json {
    json!({
        "size": [a.width(), a.height()],
        "a": summary(a),
        "b": summary(b),
        "difference": difference(a, b),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sheet_shows_both_renders_and_where_b_is_higher_or_lower() {
        let a = Raster::from_fn(40, 30, |x, _| x as f32 * 0.1);
        let mut b = a.clone();
        *b.at_mut(5, 5) += 2.0;
        *b.at_mut(30, 20) -= 1.0;
        let s = sheet(&a, &b, Some(1.0));
        assert_eq!(s.size(), (3 * 40 + 2 * GUTTER, 30));
        let d0 = 2 * (40 + GUTTER);
        assert_eq!(*s.at(d0 + 5, 5), [255, 0, 0], "B higher, the largest");
        assert_eq!(*s.at(d0 + 30, 20), [128, 128, 255], "B lower by half of it");
        assert_eq!(*s.at(d0 + 10, 10), [255, 255, 255], "no difference");
        assert_eq!(*s.at(40 + 2, 10), [128, 128, 128], "the gutter");
        // The renders: a slope lit from the upper left, the same in A and B
        // away from the bumps.
        assert_eq!(s.at(20, 25), s.at(40 + GUTTER + 20, 25));
        let m = metrics(&a, &b);
        assert_eq!(m["difference"]["max_abs"], 2.0);
        assert_eq!(m["difference"]["identical"], false);
        let frac = m["difference"]["changed_fraction"].as_f64().unwrap();
        assert!((frac - 2.0 / 1200.0).abs() < 1e-12, "{frac}");
        let same = metrics(&a, &a);
        assert_eq!(same["difference"]["identical"], true);
        assert_eq!(same["difference"]["rms"], 0.0);
    }
}
