//! The exact Euclidean distance transform of Felzenszwalb & Huttenlocher
//! ("Distance transforms of sampled functions", 2012): a 1-D distance along
//! every column, then along every row the lower envelope of the parabolas
//! `(x − q)² + g(q)²`. Linear time; squared distances are integers and the
//! envelope is computed in `f64`, so the result is exact.

use rayon::prelude::*;

use crate::raster::Raster;

/// Columns per task in the column pass.
const STRIP: usize = 256;

/// Distance from each pixel centre to the nearest `true` pixel centre, in
/// pixels (0 on `true` pixels). Without any `true` pixel every distance is 0.
pub fn edt(sources: &Raster<bool>) -> Raster<f32> {
    let (w, h) = sources.size();
    if w == 0 || h == 0 || !sources.data().iter().any(|&s| s) {
        return Raster::filled(w, h, 0.0);
    }
    // Column pass: g = vertical distance to the nearest source (u32::MAX: none).
    let mut g = Raster::filled(w, h, u32::MAX);
    {
        let mut strips: Vec<Vec<&mut [u32]>> = (0..w.div_ceil(STRIP)).map(|_| Vec::new()).collect();
        for row in g.data_mut().chunks_exact_mut(w) {
            for (s, piece) in row.chunks_mut(STRIP).enumerate() {
                strips[s].push(piece);
            }
        }
        strips.into_par_iter().enumerate().for_each(|(s, mut rows)| {
            let x0 = s * STRIP;
            let n = rows[0].len();
            let mut prev = vec![u32::MAX; n];
            for (y, row) in rows.iter_mut().enumerate() {
                let src = &sources.row(y)[x0..x0 + n];
                for x in 0..n {
                    let v = if src[x] { 0 } else { prev[x].saturating_add(1) };
                    row[x] = v;
                    prev[x] = v;
                }
            }
            prev.fill(u32::MAX);
            for row in rows.iter_mut().rev() {
                for x in 0..n {
                    let v = row[x].min(prev[x].saturating_add(1));
                    row[x] = v;
                    prev[x] = v;
                }
            }
        });
    }
    // Row pass: lower envelope of parabolas.
    let mut out = Raster::filled(w, h, 0f32);
    out.par_rows_mut().for_each_init(
        || (vec![0usize; w], vec![0f64; w + 1], vec![0f64; w]),
        |(v, z, f), (y, dst)| {
            let gr = g.row(y);
            for x in 0..w {
                f[x] = if gr[x] == u32::MAX {
                    f64::INFINITY
                } else {
                    let d = f64::from(gr[x]);
                    d * d
                };
            }
            envelope(f, v, z, dst);
        },
    );
    out
}

/// One row of the envelope: `dst[x] = √ minₚ ((x − q)² + f[q])`.
fn envelope(f: &[f64], v: &mut [usize], z: &mut [f64], dst: &mut [f32]) {
    let n = f.len();
    let mut k = 0usize;
    let mut started = false;
    for q in 0..n {
        if !f[q].is_finite() {
            continue;
        }
        if !started {
            v[0] = q;
            z[0] = f64::NEG_INFINITY;
            z[1] = f64::INFINITY;
            started = true;
            continue;
        }
        let fq = f[q] + (q * q) as f64;
        loop {
            let p = v[k];
            let s = (fq - (f[p] + (p * p) as f64)) / (2.0 * (q as f64 - p as f64));
            // z[0] = −∞, so the envelope never pops its first parabola.
            if k > 0 && s <= z[k] {
                k -= 1;
                continue;
            }
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f64::INFINITY;
            break;
        }
    }
    if !started {
        dst.fill(f32::MAX);
        return;
    }
    let mut k = 0usize;
    for (x, d) in dst.iter_mut().enumerate() {
        while z[k + 1] < x as f64 {
            k += 1;
        }
        let p = v[k];
        let dx = x as f64 - p as f64;
        *d = (dx * dx + f[p]).sqrt() as f32;
    }
}
