//! Mozart (Zhang et al. 1999, `nodes/tests/data/sfs`, see its PROVENANCE.md):
//! mean normal error and depth RMSE after the best affine fit for Z_rough,
//! Z_main and their blend, lit from (0, 0, 1) (the provided rendering) and
//! from (1, 0, 1) (the survey's own 8-bit image Mozart101).

use super::tests::{angle, z_rough_of};
use super::*;

const N: usize = 256;

fn data(name: &str) -> Vec<u8> {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/sfs")
        .join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// A `<f8` C-order 256×256 `.npy` (format version 1).
fn npy(name: &str) -> Vec<f64> {
    let b = data(name);
    assert_eq!(&b[..6], b"\x93NUMPY");
    let hl = usize::from(u16::from_le_bytes([b[8], b[9]]));
    let header = std::str::from_utf8(&b[10..10 + hl]).unwrap();
    assert!(
        header.contains("'<f8'") && header.contains("False") && header.contains("(256, 256)"),
        "{header}"
    );
    b[10 + hl..]
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

/// An 8-bit binary PGM scaled to [0, 1].
fn pgm(name: &str) -> Vec<f32> {
    let b = data(name);
    // Tokens: P5, width, height, maxval; comments start with '#'.
    let (mut tokens, mut i) = (Vec::new(), 0);
    while tokens.len() < 4 {
        if b[i] == b'#' {
            while b[i] != b'\n' {
                i += 1;
            }
        } else if b[i].is_ascii_whitespace() {
            i += 1;
        } else {
            let s = i;
            while !b[i].is_ascii_whitespace() {
                i += 1;
            }
            tokens.push(String::from_utf8(b[s..i].to_vec()).unwrap());
        }
    }
    assert_eq!(tokens, ["P5", "256", "256", "255"]);
    b[i + 1..i + 1 + N * N]
        .iter()
        .map(|&v| f32::from(v) / 255.0)
        .collect()
}

/// The bust: the largest 4-connected component of depth > 0, holes filled.
fn bust_mask(depth: &[f64]) -> Vec<bool> {
    let pos: Vec<bool> = depth.iter().map(|&d| d > 0.0).collect();
    let mut comp = vec![usize::MAX; N * N];
    let mut best = (0, 0);
    for s in 0..N * N {
        if !pos[s] || comp[s] != usize::MAX {
            continue;
        }
        let (mut stack, mut size) = (vec![s], 0);
        comp[s] = s;
        while let Some(i) = stack.pop() {
            size += 1;
            let (x, y) = (i % N, i / N);
            for j in [
                (x > 0).then(|| i - 1),
                (x + 1 < N).then(|| i + 1),
                (y > 0).then(|| i - N),
                (y + 1 < N).then(|| i + N),
            ]
            .into_iter()
            .flatten()
            {
                if pos[j] && comp[j] == usize::MAX {
                    comp[j] = s;
                    stack.push(j);
                }
            }
        }
        if size > best.1 {
            best = (s, size);
        }
    }
    let m: Vec<bool> = comp.iter().map(|&c| c == best.0).collect();
    // Fill holes: whatever the outside cannot reach from the border is inside.
    let mut out = vec![false; N * N];
    let mut stack: Vec<usize> = (0..N * N)
        .filter(|&i| (i % N == 0 || i % N == N - 1 || i / N == 0 || i / N == N - 1) && !m[i])
        .collect();
    stack.iter().for_each(|&i| out[i] = true);
    while let Some(i) = stack.pop() {
        let (x, y) = (i % N, i / N);
        for j in [
            (x > 0).then(|| i - 1),
            (x + 1 < N).then(|| i + 1),
            (y > 0).then(|| i - N),
            (y + 1 < N).then(|| i + N),
        ]
        .into_iter()
        .flatten()
        {
            if !m[j] && !out[j] {
                out[j] = true;
                stack.push(j);
            }
        }
    }
    out.iter().map(|&o| !o).collect()
}

/// Normals of heights by central differences (one-sided at the domain's
/// edge), paper frame: n ∝ (−∂z/∂col, +∂z/∂row, 1).
fn normals_of(z: &[f64], dom: &[bool]) -> Vec<[f32; 3]> {
    let d = |i: usize, j: Option<usize>, k: Option<usize>| -> f64 {
        let ok = |v: Option<usize>| v.filter(|&v| dom[v]);
        match (ok(j), ok(k)) {
            (Some(a), Some(b)) => (z[b] - z[a]) / 2.0,
            (Some(a), None) => z[i] - z[a],
            (None, Some(b)) => z[b] - z[i],
            (None, None) => 0.0,
        }
    };
    (0..N * N)
        .map(|i| {
            let (x, y) = (i % N, i / N);
            let zx = d(i, (x > 0).then(|| i - 1), (x + 1 < N).then(|| i + 1));
            let zy = d(i, (y > 0).then(|| i - N), (y + 1 < N).then(|| i + N));
            let n = (zx * zx + zy * zy + 1.0).sqrt();
            [(-zx / n) as f32, (zy / n) as f32, (1.0 / n) as f32]
        })
        .collect()
}

/// Mean angular error over `eval` (and over its lit part).
fn normal_error(n: &[[f32; 3]], truth: &[[f32; 3]], eval: &[bool]) -> f64 {
    let e: Vec<f64> = (0..N * N)
        .filter(|&i| eval[i])
        .map(|i| angle(n[i], truth[i]))
        .collect();
    e.iter().sum::<f64>() / e.len() as f64
}

/// RMSE of `z` against `truth` over `eval` after the best affine fit a·z + b, and `a`.
fn depth_rmse(z: &[f64], truth: &[f64], eval: &[bool]) -> (f64, f64) {
    let idx: Vec<usize> = (0..N * N).filter(|&i| eval[i]).collect();
    let n = idx.len() as f64;
    let (mz, mt) = (
        idx.iter().map(|&i| z[i]).sum::<f64>() / n,
        idx.iter().map(|&i| truth[i]).sum::<f64>() / n,
    );
    let (mut szt, mut szz) = (0.0, 0.0);
    for &i in &idx {
        szt += (z[i] - mz) * (truth[i] - mt);
        szz += (z[i] - mz).powi(2);
    }
    let a = if szz > 0.0 { szt / szz } else { 0.0 };
    (
        (idx.iter()
            .map(|&i| (a * (z[i] - mz) + mt - truth[i]).powi(2))
            .sum::<f64>()
            / n)
            .sqrt(),
        a,
    )
}

/// One row per variant: (name, normal error ° at the variant's own scale,
/// normal error ° of the fitted heights a·z, depth RMSE px after the fit).
pub(super) fn mozart_table(side: bool, settings: &Settings) -> Vec<(&'static str, f64, f64, f64)> {
    let depth = npy("mozart_depth.npy");
    let (y, light) = if side {
        let s = std::f32::consts::FRAC_1_SQRT_2;
        (pgm("Mozart101_256.pgm"), [s, 0.0, s])
    } else {
        (
            npy("mozart_I_light_0_0_1.npy")
                .iter()
                .map(|&v| v as f32)
                .collect(),
            [0.0, 0.0, 1.0],
        )
    };
    let mask = bust_mask(&depth);
    // Evaluate on the bust without its filled holes, eroded by 1 px.
    let eval: Vec<bool> = (0..N * N)
        .map(|i| {
            let (x, yy) = (i % N, i / N);
            x > 0
                && yy > 0
                && x + 1 < N
                && yy + 1 < N
                && [i, i - 1, i + 1, i - N, i + N]
                    .iter()
                    .all(|&j| mask[j] && depth[j] > 0.0)
        })
        .collect();
    let truth = normals_of(&depth, &mask);
    let labels = Labels::from_raster(
        Raster::from_vec(N, N, mask.iter().map(|&m| u32::from(m)).collect()).unwrap(),
    );
    let yr = Raster::from_vec(N, N, y).unwrap();
    let zr = z_rough_of(&labels);
    let jobs = vec![Job {
        label: 1,
        shape: Shape::Convex,
        marks: vec![],
    }];
    let (_, nmain, rep) = sfs(&yr, &labels, light, &zr, &jobs, settings, &|_| Ok(())).unwrap();
    let r = &rep.segments[0].1;
    // Raw heights in pixels on the full grid.
    let mut zmain = vec![0f64; N * N];
    let [x0, y0, cw, _] = r.crop;
    for (k, &v) in r.z.iter().enumerate() {
        if r.in_d[k] {
            zmain[(y0 + k / cw) * N + x0 + k % cw] = f64::from(v);
        }
    }
    // Z_rough in pixels as the solver starts from it (× inscribed radius).
    let z0: Vec<f64> = zr
        .data()
        .iter()
        .map(|&v| f64::from(v) * f64::from(r.radius))
        .collect();
    let blend: Vec<f64> = z0
        .iter()
        .zip(&zmain)
        .map(|(a, b)| 0.5 * a + 0.5 * b)
        .collect();
    let mut rows = vec![];
    for (name, z) in [
        ("Z_rough", &z0),
        ("Z_main (heights)", &zmain),
        ("blend ½ Z_rough + ½ Z_main", &blend),
    ] {
        let (rmse, a) = depth_rmse(z, &depth, &eval);
        let fitted: Vec<f64> = z.iter().map(|v| a * v).collect();
        rows.push((
            name,
            normal_error(&normals_of(z, &mask), &truth, &eval),
            normal_error(&normals_of(&fitted, &mask), &truth, &eval),
            rmse,
        ));
    }
    let e = normal_error(nmain.data(), &truth, &eval);
    rows.push(("Z_main (solved normals)", e, e, f64::NAN));
    let lv: Vec<String> = r
        .levels
        .iter()
        .map(|l| format!("{}x{}:{}", l.size.0, l.size.1, l.iterations))
        .collect();
    eprintln!(
        "Mozart {} {:?}: levels {}",
        if side { "(1,0,1) Mozart101" } else { "(0,0,1)" },
        settings.mode,
        lv.join(" → ")
    );
    for (name, e, ef, d) in &rows {
        // The solved normals have no depth of their own.
        let depth = if d.is_nan() {
            "     — ".to_string()
        } else {
            format!("{d:6.2} px")
        };
        eprintln!(
            "  {name:<28} normal error {e:6.2}° (of the fitted heights {ef:6.2}°)  depth RMSE (affine fit) {depth}"
        );
    }
    rows
}

fn check(rows: &[(&str, f64, f64, f64)]) {
    // Against Z_rough at its best scale (the fit) and at the scale the solver starts from.
    let rough = rows[0].1.min(rows[0].2);
    let main = rows[3].1;
    assert!(
        main < rough,
        "Z_main's normals ({main:.2}°) do not beat Z_rough's ({rough:.2}°)"
    );
    assert!(
        rows[1].1 < rough,
        "the normals of Z_main's heights ({:.2}°) do not beat Z_rough's ({rough:.2}°)",
        rows[1].1
    );
}

/// Budget-limited so that it runs in seconds in debug: 100 outer iterations per level.
#[test]
fn mozart_z_main_beats_z_rough_on_normals() {
    let s = Settings {
        max_iterations: 100,
        ..Settings::default()
    };
    check(&mozart_table(false, &s));
    check(&mozart_table(true, &s));
}

#[test]
#[ignore = "long: both lights run to convergence in both modes (run with --release)"]
fn mozart_table_converged() {
    for side in [false, true] {
        check(&mozart_table(side, &Settings::default()));
        mozart_table(
            side,
            &Settings {
                mode: Mode::Paper,
                ..Settings::default()
            },
        );
    }
}
