//! Mode `paper`: the literal method of §2.3.3. Unnormalised normals minimise
//! `E = Σ_D (Yᵢ − Nᵢ·L)² + λ Σ_pairs |Nᵢ − Nⱼ|²` (Eq. 11, a quadratic form,
//! Eq. 12); each free pixel's update solves `(L Lᵀ + λ dᵢ I) Nᵢ = Yᵢ L + λ Σⱼ Nⱼ`
//! in closed form (Sherman–Morrison: `N = (b − L (L·b)/(λd + 1)) / (λd)`),
//! over-relaxed (SOR) in red-black order; the constraints of Eqs. 13–15 fix
//! the other pixels. The normals are normalised at the end (`n_z ≥ 0`).
//!
//! Exact when the light is frontal; with oblique light its normalised
//! minimiser is biased (SPEC §5.12: 9–28° on a sphere lit 15–45° off axis),
//! which is why it is not the default.

use rayon::prelude::*;

use super::coupled::{FREE, Field, IN_D};
use super::split::{Split, shift};
use crate::node::NodeError;

/// Over-relaxation factor.
pub const OMEGA: f32 = 1.9;

/// One SOR sweep (red then black); returns Σ |ΔN| (chord).
pub fn sor_sweep(field: &Field, n: &mut Split<[f32; 3]>, lambda: f32, light: [f32; 3]) -> f64 {
    let (hw, h, w) = (field.y.hw, field.y.h, field.y.w);
    if hw == 0 {
        return 0.0;
    }
    let l = light;
    let mut change = 0.0;
    for c in 0..2 {
        let [n0, n1] = &mut n.c;
        let (nm, no): (&mut Vec<[f32; 3]>, &Vec<[f32; 3]>) =
            if c == 0 { (n0, n1) } else { (n1, n0) };
        let rows: Vec<f64> = nm
            .par_chunks_mut(hw)
            .enumerate()
            .with_min_len(super::split::rows_per_task(hw))
            .map(|(y, row)| {
                let t = shift(c, y);
                let fl = field.flags.row(c, y);
                let yv = field.y.row(c, y);
                let dg = field.degree.row(c, y);
                let nor = &no[y * hw..(y + 1) * hw];
                let mut ch = 0.0f64;
                for k in 0..hw {
                    if fl[k] & FREE == 0 {
                        continue;
                    }
                    let mut s = [0f32; 3];
                    let mut add = |v: [f32; 3]| {
                        s[0] += v[0];
                        s[1] += v[1];
                        s[2] += v[2];
                    };
                    if k + t >= 1 {
                        add(nor[k + t - 1]);
                    }
                    if k + t < hw && 2 * k + t + 1 < w {
                        add(nor[k + t]);
                    }
                    if y > 0 {
                        add(no[(y - 1) * hw + k]);
                    }
                    if y + 1 < h {
                        add(no[(y + 1) * hw + k]);
                    }
                    let ld = lambda * dg[k];
                    let b = [
                        yv[k] * l[0] + lambda * s[0],
                        yv[k] * l[1] + lambda * s[1],
                        yv[k] * l[2] + lambda * s[2],
                    ];
                    let lb = (b[0] * l[0] + b[1] * l[1] + b[2] * l[2]) / (ld + 1.0);
                    let old = row[k];
                    let mut d2 = 0.0;
                    let mut nn = old;
                    for i in 0..3 {
                        let gs = (b[i] - l[i] * lb) / ld;
                        let dn = OMEGA * (gs - old[i]);
                        nn[i] = old[i] + dn;
                        d2 += dn * dn;
                    }
                    row[k] = nn;
                    ch += f64::from(d2.sqrt());
                }
                ch
            })
            .collect();
        change += rows.iter().sum::<f64>();
    }
    change
}

/// The paper's energy (Eq. 11) of unnormalised normals.
pub fn energy(field: &Field, n: &Split<[f32; 3]>, lambda: f32, light: [f32; 3]) -> f64 {
    let (w, h) = (field.y.w, field.y.h);
    let rows: Vec<f64> = (0..h)
        .into_par_iter()
        .map(|y| {
            let mut e = 0f64;
            for x in 0..w {
                let ind = field.flags.get(x, y) & IN_D != 0;
                let v = n.get(x, y);
                if ind {
                    let r =
                        field.y.get(x, y) - (v[0] * light[0] + v[1] * light[1] + v[2] * light[2]);
                    e += f64::from(r * r);
                }
                let mut pair = |x2: usize, y2: usize| {
                    if ind || field.flags.get(x2, y2) & IN_D != 0 {
                        let m = n.get(x2, y2);
                        let d = [v[0] - m[0], v[1] - m[1], v[2] - m[2]];
                        e += f64::from(lambda * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]));
                    }
                };
                if x + 1 < w {
                    pair(x + 1, y);
                }
                if y + 1 < h {
                    pair(x, y + 1);
                }
            }
            e
        })
        .collect();
    rows.iter().sum()
}

/// SOR to convergence: stops when the mean change over D in one sweep is
/// below `tol_deg` (degrees, as a chord) or after `max_sweeps`. Returns the
/// sweeps run and the last mean change.
#[allow(clippy::too_many_arguments)]
pub fn solve(
    field: &Field,
    n: &mut Split<[f32; 3]>,
    lambda: f32,
    light: [f32; 3],
    tol_deg: f64,
    max_sweeps: usize,
    in_d: usize,
    mut check: impl FnMut(usize) -> Result<(), NodeError>,
) -> Result<(usize, f64), NodeError> {
    let per = 180.0 / std::f64::consts::PI / in_d.max(1) as f64;
    let mut last = 0.0;
    for s in 0..max_sweeps {
        check(s)?;
        last = sor_sweep(field, n, lambda, light) * per;
        if last < tol_deg {
            return Ok((s + 1, last));
        }
    }
    Ok((max_sweeps, last))
}

/// Normalises with `n_z ≥ 0` (a zero vector becomes `(0, 0, 1)`).
pub fn normalise(n: [f32; 3]) -> [f32; 3] {
    let v = [n[0], n[1], n[2].max(0.0)];
    let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if len > 1e-12 && len.is_finite() {
        v.map(|c| c / len)
    } else {
        [0.0, 0.0, 1.0]
    }
}
