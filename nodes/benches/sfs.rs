//! Benchmarks of shape from shading at 1 MP and 20 MP (the paper's camera,
//! 5472×3648), to compare with the reference peer run back to back
//! (`shared/peers/peer_pipeline.py sfs`, 200 projected-Jacobi iterations
//! from N = (0, 0, 1) on its scene's true shading, λ = 0.5):
//!
//! * `race`: our red-black unit-norm solver ([`rilievo_nodes::sfs::unit`]) on
//!   the same input and the same energy, run until its energy is at most the
//!   peer's final energy (printed by the peer with `--check`; the values
//!   measured on this machine are the constants below);
//! * `sweeps200`: 200 of its sweeps, to compare with the memory-bandwidth
//!   floor of the bytes a sweep reads and writes (28 B/px: three normal
//!   planes read, the shading read, three planes written);
//! * `heights`: heights from normals (Eq. 16) on a 20 MP masked domain;
//! * `preview`: the `sfs` node's solve (default mode, and `paper` mode) at
//!   1/4 scale of a 20 MP painting (1368×912) after a change of λ.
//!
//! Set `SFS_BENCH_REPORT=1` to print energies and sweep counts first
//! (`SFS_BENCH_REPORT=lambda`: only the preview's λ re-runs, per level;
//! `SFS_BENCH_REPORT=truth`: the preview's error to the scene's true normals,
//! with `SFS_BENCH_TOL`, `SFS_BENCH_MAX`, `SFS_BENCH_LEVELS` for the solver
//! and `SFS_BENCH_INIT=paper` to start from the paper mode's answer;
//! `SFS_BENCH_REPORT=scalegap`: the converged preview against the same scene
//! solved at twice its resolution, and a looser stop against both; the
//! reference's own stop is `SFS_BENCH_REF_TOL`, default the node's),
//! `SFS_BENCH_ONLY=1MP` (or `20MP`) to run one size, `SFS_BENCH_GROUP=race`
//! (or `heights`, `preview`) to run one group and `SFS_OMEGA` to override
//! the race's over-relaxation.
#![allow(missing_docs, clippy::unwrap_used)]

mod common;

use criterion::{Criterion, criterion_group, criterion_main};
use rilievo_nodes::sfs::heights::{HeightsOptions, heights_from_normals};
use rilievo_nodes::sfs::unit::{self, UnitState};
use rilievo_nodes::sfs::{Job, Mode, Settings, Shape, sfs};
use rilievo_nodes::testing::peer_scene_labels as peer_labels;
use rilievo_nodes::value::Labels;
use rilievo_nodes::{CancelToken, EvalCtx, Limits, Raster};

const SIZES: &[(&str, usize, usize)] = &[("1MP", 1024, 1024), ("20MP", 5472, 3648)];

/// The peer's final energies after its 200 iterations, measured on this
/// machine (`peer_pipeline.py sfs --size WxH --variants cv2_numpy`, JSON
/// `info.energy_final_cv2_numpy`).
fn peer_final_energy(name: &str) -> f64 {
    match name {
        "1MP" => 444.930_719_866_140_6,
        _ => 2_938.789_418_222_342_6,
    }
}

/// The peer's light (`LIGHT`, normalised in f64, used in f32) and λ.
fn light() -> [f32; 3] {
    let l = [-0.45f64, -0.55, 0.70];
    let n = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
    l.map(|c| (c / n) as f32)
}
const LAMBDA: f32 = 0.5;

/// The peer scene's shading (`make_scene(W, H)["shade"]`), computed in
/// `f32` in the same order of operations.
pub fn peer_shade(w: usize, h: usize) -> Vec<f32> {
    let hf = h as f32;
    let ys: Vec<f32> = (0..h).map(|y| (y as f32 + 0.5) / hf).collect();
    let l = light();
    let amb = 0.06f32;
    let yh = 0.42f32;
    let mut shade = vec![0f32; w * h];
    let ndotl_floor = (-l[1]).max(0.0);
    for (y, &yv) in ys.iter().enumerate() {
        let d = 0.5f32 / (yv - yh).max(1e-6);
        let s_floor = amb + (1.0 - amb) * ndotl_floor / (1.0 + 0.04f32 * d);
        for x in 0..w {
            shade[y * w + x] = if yv < yh { 1.0 } else { s_floor };
        }
    }
    for (i, n) in peer_normals(w, h).into_iter().enumerate() {
        if let Some(n) = n {
            let ndl = (n[0] * l[0] + n[1] * l[1] + n[2] * l[2]).max(0.0);
            shade[i] = amb + (1.0 - amb) * ndl;
        }
    }
    shade
}

/// The true normals of the peer scene's objects (image frame, y down; `None`
/// off them): a vertical cylinder, then three spheres painted over it.
fn peer_normals(w: usize, h: usize) -> Vec<Option<[f32; 3]>> {
    let hf = h as f32;
    let xs: Vec<f32> = (0..w).map(|x| (x as f32 + 0.5) / hf).collect();
    let ys: Vec<f32> = (0..h).map(|y| (y as f32 + 0.5) / hf).collect();
    let xc = (0.5 * w as f64 / h as f64) as f32;
    let mut out = vec![None; w * h];
    let (xcyl, rcyl) = (xc + 0.42f32, 0.11f32);
    for (y, &yv) in ys.iter().enumerate() {
        for (x, &xv) in xs.iter().enumerate() {
            let nx = ((xv - xcyl) / rcyl).clamp(-1.0, 1.0);
            if (xv - xcyl).abs() < rcyl && yv > 0.22 && yv < 0.80 {
                let nz = (1.0 - nx * nx).max(0.0).sqrt();
                out[y * w + x] = Some([nx, 0.0, nz]);
            }
        }
    }
    for (sx, sy, r) in [
        (xc - 0.40, 0.63f32, 0.19f32),
        (xc - 0.12, 0.74, 0.13),
        (xc + 0.12, 0.46, 0.085),
    ] {
        for (y, &yv) in ys.iter().enumerate() {
            for (x, &xv) in xs.iter().enumerate() {
                let dx = (xv - sx) / r;
                let dy = (yv - sy) / r;
                let rr = dx * dx + dy * dy;
                if rr < 1.0 {
                    out[y * w + x] = Some([dx, dy, (1.0 - rr).max(0.0).sqrt()]);
                }
            }
        }
    }
    out
}

/// The angle between two unit normals, in degrees.
fn angle_deg(a: [f32; 3], b: [f32; 3]) -> f64 {
    f64::from(a[0] * b[0] + a[1] * b[1] + a[2] * b[2])
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

/// An environment variable's value, or `default` when unset or unparsable.
fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// The over-relaxation of the race (`SFS_OMEGA`, default [`OMEGA`]).
fn omega() -> f32 {
    env_or("SFS_OMEGA", OMEGA)
}

/// The race's over-relaxation, chosen from the `SFS_BENCH_REPORT` table.
const OMEGA: f32 = 1.7;

/// The sizes to run (`SFS_BENCH_ONLY=1MP` keeps one).
fn sizes() -> Vec<(&'static str, usize, usize)> {
    let only = std::env::var("SFS_BENCH_ONLY").ok();
    SIZES
        .iter()
        .copied()
        .filter(|s| only.as_deref().is_none_or(|o| o == s.0))
        .collect()
}

/// `SFS_BENCH_GROUP=race` (or `heights`, `preview`) runs one group.
fn group(name: &str) -> bool {
    std::env::var("SFS_BENCH_GROUP").map_or(true, |g| g == name)
}

fn report() -> bool {
    std::env::var_os("SFS_BENCH_REPORT").is_some()
}

fn bench_race(c: &mut Criterion) {
    if !group("race") {
        return;
    }
    let mut g = c.benchmark_group("sfs_race");
    g.sample_size(10);
    for (name, w, h) in sizes() {
        let shade = peer_shade(w, h);
        let mut p = unit::problem(w, h, &shade, light(), LAMBDA);
        let target = peer_final_energy(name);
        if report() {
            for omega in [1.0f32, 1.3, 1.5, 1.7, 1.8, 1.9] {
                p.omega = omega;
                let t0 = std::time::Instant::now();
                let (_, sweeps, e) = unit::solve_to(&p, target, 400, 1);
                eprintln!(
                    "race {name} ω {omega}: reached {e:.4} (target {target:.4}) after {sweeps} sweeps \
                     in {:.3} s (checking every sweep)",
                    t0.elapsed().as_secs_f64()
                );
            }
        }
        p.omega = omega();
        if let Ok(path) = std::env::var("SFS_BENCH_SHADE_DUMP") {
            // Compare with `make_scene(W, H)["shade"]` written as raw little-endian f32.
            if let Ok(bytes) = std::fs::read(&path)
                && bytes.len() == 4 * w * h
            {
                let (mut maxd, mut count, mut first) = (0f32, 0usize, None);
                for (i, c) in bytes.chunks_exact(4).enumerate() {
                    let v = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
                    let d = (v - shade[i]).abs();
                    if d > 0.0 {
                        count += 1;
                        first.get_or_insert((i % w, i / w, v, shade[i]));
                    }
                    maxd = maxd.max(d);
                }
                eprintln!("shade vs {path}: {count} pixels differ, max {maxd:e}, first {first:?}");
            }
        }
        if report() {
            let e0 = unit::energy(&p, &UnitState::flat(w, h));
            let t0 = std::time::Instant::now();
            let (_, sweeps, e) = unit::solve_to(&p, target, 400, 1);
            eprintln!(
                "race {name}: E(flat) {e0:.4}, peer target {target:.4}; reached {e:.4} after \
                 {sweeps} sweeps in {:.3} s (checking every sweep)",
                t0.elapsed().as_secs_f64()
            );
        }
        // Sweeps needed, found once; the timed run sweeps that many and checks the energy once.
        let (_, sweeps, _) = unit::solve_to(&p, target, 400, 1);
        // The energy is checked once outside the timing (the peer's timing has no energy either).
        let mut st = UnitState::flat(w, h);
        for _ in 0..sweeps {
            unit::sweep(&p, &mut st);
        }
        assert!(unit::energy(&p, &st) <= target);
        g.bench_function(format!("to_peer_energy/{name}"), |b| {
            b.iter(|| {
                let mut st = UnitState::flat(w, h);
                for _ in 0..sweeps {
                    unit::sweep(&p, &mut st);
                }
                st
            })
        });
        g.bench_function(format!("sweeps200/{name}"), |b| {
            let mut st = UnitState::flat(w, h);
            b.iter(|| {
                for _ in 0..200 {
                    unit::sweep(&p, &mut st);
                }
            })
        });
    }
    g.finish();
}

/// A smooth surface on an irregular blob covering most of the image.
fn heights_input(w: usize, h: usize) -> (Raster<[f32; 3]>, Raster<bool>) {
    let (wf, hf) = (w as f64, h as f64);
    let mask = Raster::from_fn(w, h, |x, y| {
        let (u, v) = (x as f64 / wf - 0.5, y as f64 / hf - 0.5);
        let r = (u * u + v * v).sqrt();
        r < 0.45 + 0.04 * (5.0 * v.atan2(u)).sin() && ((u - 0.1).powi(2) + v * v).sqrt() > 0.05
    });
    let normals = Raster::from_fn(w, h, |x, y| {
        let (u, v) = (x as f64 / wf - 0.5, y as f64 / hf - 0.5);
        let a = 0.25 * wf;
        let zx = a * (-3.0 * (3.0 * u).sin() * (2.0 * v).cos()) / wf;
        let zy = a * (-2.0 * (3.0 * u).cos() * (2.0 * v).sin()) / hf;
        let n = (zx * zx + zy * zy + 1.0).sqrt();
        [(-zx / n) as f32, (zy / n) as f32, (1.0 / n) as f32]
    });
    (normals, mask)
}

fn bench_heights(c: &mut Criterion) {
    if !group("heights") {
        return;
    }
    let mut g = c.benchmark_group("sfs_heights");
    g.sample_size(10);
    for (name, w, h) in sizes() {
        let (normals, mask) = heights_input(w, h);
        let opts = HeightsOptions::default();
        if report() {
            let t0 = std::time::Instant::now();
            let (_, rep) = heights_from_normals(&normals, &mask, None, &opts, |_| Ok(())).unwrap();
            eprintln!(
                "heights {name}: {rep:?} in {:.3} s",
                t0.elapsed().as_secs_f64()
            );
            // Where the time goes (the steps of `heights_from_normals`).
            use rilievo_nodes::sfs::heights::HeightSystem;
            use rilievo_nodes::sfs::split::Split;
            let t = std::time::Instant::now();
            let mut lap = {
                let mut last = 0.0;
                move || {
                    let now = t.elapsed().as_secs_f64();
                    let d = now - last;
                    last = now;
                    d
                }
            };
            let d = mask.data();
            let horizontal: Vec<bool> = normals.data().iter().map(|n| n[2] <= 1e-6).collect();
            let anchors = HeightSystem::outline_anchors(w, h, d);
            let t_anchor = lap();
            let mut sys = HeightSystem::new(w, h, d, &horizontal, &anchors);
            let t_new = lap();
            let (qx, qy) = sys.steps(normals.data());
            let t_steps = lap();
            let b = sys.rhs_from_steps(&qx, &qy);
            let t_rhs = lap();
            let mut z = Split::filled(w, h, 0f32);
            let r = sys
                .solve(&b, &mut z, opts.tolerance, opts.max_iterations, |_| {
                    Ok::<(), ()>(())
                })
                .unwrap();
            let t_solve = lap();
            let e = sys.energy_steps(&z, &qx, &qy);
            let t_energy = lap();
            let out = sys.finish(&z);
            let t_fin = lap();
            eprintln!(
                "  flags+anchors {t_anchor:.3} s, system {t_new:.3} s, steps {t_steps:.3} s, \
                 rhs {t_rhs:.3} s, solve {t_solve:.3} s ({} it, {:.2e}), energy {t_energy:.3} s \
                 ({e:.4}), finish {t_fin:.3} s",
                r.iterations, r.relative_residual
            );
            if std::env::var_os("SFS_BENCH_TIGHT").is_some() {
                // Accuracy against the exact surface (up to its constant) per tolerance.
                let (wf, hf) = (w as f64, h as f64);
                let exact = |x: usize, y: usize| {
                    let (u, v) = (x as f64 / wf - 0.5, y as f64 / hf - 0.5);
                    0.25 * wf * (3.0 * u).cos() * (2.0 * v).cos()
                };
                let rmse_exact = |z: &[f32]| {
                    let (mut s, mut k) = (0f64, 0usize);
                    for (i, &v) in z.iter().enumerate() {
                        if d[i] {
                            s += exact(i % w, i / w) - f64::from(v);
                            k += 1;
                        }
                    }
                    let off = s / k as f64;
                    let mut sq = 0f64;
                    for (i, &v) in z.iter().enumerate() {
                        if d[i] {
                            sq += (f64::from(v) + off - exact(i % w, i / w)).powi(2);
                        }
                    }
                    (sq / k as f64).sqrt()
                };
                // RMS and largest difference over the domain.
                let diff = |a: &[f32], b: &[f32]| {
                    let (mut sq, mut mx, mut k) = (0f64, 0f32, 0usize);
                    for (i, (&a, &b)) in a.iter().zip(b).enumerate() {
                        if d[i] {
                            sq += f64::from(a - b).powi(2);
                            mx = mx.max((a - b).abs());
                            k += 1;
                        }
                    }
                    ((sq / k.max(1) as f64).sqrt(), mx)
                };
                let mut ztight = Split::filled(w, h, 0f32);
                sys.solve(&b, &mut ztight, 1e-7, 400, |_| Ok::<(), ()>(()))
                    .unwrap();
                let tight = sys.finish(&ztight);
                eprintln!("  tight 1e-7: rmse vs exact {:.4e} px", rmse_exact(&tight));
                for tol in [1e-5, 3e-5, 1e-4, 3e-4, 1e-3, 3e-3] {
                    let mut zt = Split::filled(w, h, 0f32);
                    let rt = sys
                        .solve(&b, &mut zt, tol, 400, |_| Ok::<(), ()>(()))
                        .unwrap();
                    let zo = sys.finish(&zt);
                    let (rms, mx) = diff(&zo, &tight);
                    eprintln!(
                        "  tol {tol:e}: {} it ({:.2e}), rmse vs exact {:.4e} px, vs tight rms {rms:.3e} max {mx:.3e} px",
                        rt.iterations,
                        rt.relative_residual,
                        rmse_exact(&zo),
                    );
                }

                // The default tolerance against a tight solve of the same system.
                let mut zt = Split::filled(w, h, 0f32);
                let rt = sys
                    .solve(&b, &mut zt, 1e-7, 400, |_| Ok::<(), ()>(()))
                    .unwrap();
                let tight = sys.finish(&zt);
                let (lo, hi) = tight
                    .iter()
                    .zip(d)
                    .filter(|(_, in_d)| **in_d)
                    .fold((f32::MAX, f32::MIN), |(lo, hi), (&v, _)| {
                        (lo.min(v), hi.max(v))
                    });
                let (rms, mx) = diff(&out, &tight);
                eprintln!(
                    "  vs tight solve ({} it, {:.2e}): rms {rms:.3e} px, max {mx:.3e} px, range {:.1} px",
                    rt.iterations,
                    rt.relative_residual,
                    hi - lo
                );
            }
        }
        g.bench_function(format!("masked/{name}"), |b| {
            b.iter(|| heights_from_normals(&normals, &mask, None, &opts, |_| Ok(())).unwrap())
        });
    }
    g.finish();
}

/// Z_rough of `labels` (inflation's default smoothing) at preview `scale`.
fn z_rough(labels: &Labels, scale: f64) -> Raster<f32> {
    let cancel = CancelToken::new();
    let ctx = EvalCtx::new(scale, Limits::default(), &cancel, &|_| {});
    rilievo_nodes::inflate::z_rough(labels, 0.01, rilievo_nodes::inflate::Method::Fast, &ctx)
        .unwrap()
}

fn bench_preview(c: &mut Criterion) {
    if !group("preview") {
        return;
    }
    let mut g = c.benchmark_group("sfs_preview");
    g.sample_size(10);
    let (w, h) = (5472 / 4, 3648 / 4);
    let shade = peer_shade(w, h);
    let y = Raster::from_vec(w, h, shade).unwrap();
    let labels = peer_labels(w, h);
    let zr = z_rough(&labels, 0.25);
    // The peer shades with image-frame normals (y down); the node's light is
    // in the paper frame (y up).
    let l = light();
    let light = [l[0], -l[1], l[2]];
    // The objects (cylinder and spheres): the segments an artist would solve.
    let jobs: Vec<Job> = [400u32, 401, 402, 403]
        .iter()
        .map(|&label| Job {
            label,
            shape: Shape::Convex,
            marks: vec![],
        })
        .collect();
    if std::env::var("SFS_BENCH_REPORT").is_ok_and(|v| v == "truth") {
        report_truth(&y, &labels, light, &zr, &jobs);
        return;
    }
    if std::env::var("SFS_BENCH_REPORT").is_ok_and(|v| v == "scalegap") {
        report_scale_gap(&y, &labels, light, &zr, &jobs);
        return;
    }
    // `SFS_BENCH_REPORT=lambda` prints only the λ re-runs.
    if report() && std::env::var("SFS_BENCH_REPORT").is_ok_and(|v| v != "lambda") {
        // Budgets: time and mean angle to the converged normals over the objects.
        let (_, n_ref, _) = sfs(
            &y,
            &labels,
            light,
            &zr,
            &jobs,
            &Settings::default(),
            &|_| Ok(()),
        )
        .unwrap();
        for (tol, cap) in [(0.01, 3000), (0.05, 3000), (1e-3, 30), (1e-3, 10)] {
            let s = Settings {
                tolerance_deg: tol,
                max_iterations: cap,
                ..Settings::default()
            };
            let t0 = std::time::Instant::now();
            let (_, n, _) = sfs(&y, &labels, light, &zr, &jobs, &s, &|_| Ok(())).unwrap();
            let dt = t0.elapsed().as_secs_f64();
            let (mut sum, mut k) = (0f64, 0usize);
            for (i, (&a, &b)) in n.data().iter().zip(n_ref.data()).enumerate() {
                if jobs.iter().any(|j| j.label == labels.raster.data()[i]) {
                    sum += angle_deg(a, b);
                    k += 1;
                }
            }
            eprintln!(
                "preview budget tol {tol}° cap {cap}: {dt:.3} s, mean angle to converged {:.2}°",
                sum / k.max(1) as f64
            );
        }
    }
    if report() {
        let runs = [
            (2.25, 0.0),
            (4.0, 0.0),
            (Settings::default().lambda, LIGHT_TURN_DEG),
        ];
        for (lambda, turn) in runs {
            let s = Settings {
                lambda,
                ..Settings::default()
            };
            let l = turn_light(light, turn);
            let t0 = std::time::Instant::now();
            let (z, n, rep) = sfs(&y, &labels, l, &zr, &jobs, &s, &|_| Ok(())).unwrap();
            let dt = t0.elapsed().as_secs_f64();
            // A hash of the output's bits, to tell a same-bits change.
            let bits = z
                .data()
                .iter()
                .map(|v| v.to_bits())
                .chain(n.data().iter().flat_map(|v| v.map(f32::to_bits)))
                .fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
                    (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
                });
            eprintln!("preview λ {lambda} light +{turn}°: {dt:.3} s, output bits {bits:016x}");
            for (l, r) in &rep.segments {
                let lv: Vec<_> = r
                    .levels
                    .iter()
                    .map(|l| (l.size, l.iterations, l.cg))
                    .collect();
                eprintln!("  segment {l}: r {:.1} E {:.3} {lv:?}", r.radius, r.energy);
            }
        }
    }
    // The default mode, and the literal one (which the Tabitha graph uses),
    // after a change of λ (2.25 and 4, alternately) and after a change of
    // light (the scene's light and the same light turned by
    // `LIGHT_TURN_DEG` about the view axis, a drag of the light widget,
    // alternately, at the default λ).
    let turned = turn_light(light, LIGHT_TURN_DEG);
    let d = Settings::default();
    let mut flip = false;
    for (name, mode, by_light) in [
        ("quarter_of_20MP_lambda_change", Mode::Coupled, false),
        ("quarter_of_20MP_lambda_change_paper", Mode::Paper, false),
        ("quarter_of_20MP_light_change", Mode::Coupled, true),
        ("quarter_of_20MP_light_change_paper", Mode::Paper, true),
    ] {
        g.bench_function(name, |b| {
            b.iter(|| {
                flip = !flip;
                let (lambda, l) = match (by_light, flip) {
                    (false, true) => (2.25, light),
                    (false, false) => (4.0, light),
                    (true, true) => (d.lambda, turned),
                    (true, false) => (d.lambda, light),
                };
                let s = Settings { mode, lambda, ..d };
                sfs(&y, &labels, l, &zr, &jobs, &s, &|_| Ok(())).unwrap()
            })
        });
    }
    g.finish();
}

/// How far the light-change bench turns the light about the view axis.
const LIGHT_TURN_DEG: f32 = 10.0;

/// `l` turned by `deg` about the view axis.
fn turn_light(l: [f32; 3], deg: f32) -> [f32; 3] {
    let (s, c) = deg.to_radians().sin_cos();
    [l[0] * c - l[1] * s, l[0] * s + l[1] * c, l[2]]
}

/// `SFS_BENCH_REPORT=truth`: the preview's λ re-runs with the settings of
/// `SFS_BENCH_TOL`, `SFS_BENCH_MAX` and `SFS_BENCH_LEVELS` (default: the
/// node's; `SFS_BENCH_INIT=paper` starts from the paper mode's heights),
/// each object's mean angle to its true normals, and per level the crop and
/// the outer iterations.
fn report_truth(y: &Raster<f32>, labels: &Labels, light: [f32; 3], zr: &Raster<f32>, jobs: &[Job]) {
    let (w, h) = y.size();
    // The node's light and normals are in the paper frame (y up).
    let truth: Vec<Option<[f32; 3]>> = peer_normals(w, h)
        .into_iter()
        .map(|n| n.map(|n| [n[0], -n[1], n[2]]))
        .collect();
    let d = Settings::default();
    let from_paper = std::env::var("SFS_BENCH_INIT").is_ok_and(|v| v == "paper");
    for lambda in [2.25, 4.0] {
        let zp;
        let zr = if from_paper {
            let t0 = std::time::Instant::now();
            let p = Settings {
                lambda,
                mode: Mode::Paper,
                ..d
            };
            zp = sfs(y, labels, light, zr, jobs, &p, &|_| Ok(())).unwrap().0;
            eprintln!("paper init {:.3} s", t0.elapsed().as_secs_f64());
            &zp
        } else {
            zr
        };
        let s = Settings {
            lambda,
            tolerance_deg: env_or("SFS_BENCH_TOL", d.tolerance_deg),
            max_iterations: env_or("SFS_BENCH_MAX", d.max_iterations),
            max_levels: env_or("SFS_BENCH_LEVELS", d.max_levels),
            ..d
        };
        let t0 = std::time::Instant::now();
        let (_, n, rep) = sfs(y, labels, light, zr, jobs, &s, &|_| Ok(())).unwrap();
        let dt = t0.elapsed().as_secs_f64();
        let errs: Vec<String> = jobs
            .iter()
            .map(|j| {
                let (mut sum, mut k) = (0f64, 0usize);
                for (i, (a, b)) in n.data().iter().zip(&truth).enumerate() {
                    if let (true, Some(b)) = (labels.raster.data()[i] == j.label, b) {
                        sum += angle_deg(*a, *b);
                        k += 1;
                    }
                }
                format!("{}: {:.2}°", j.label, sum / k.max(1) as f64)
            })
            .collect();
        let e: f64 = rep.segments.iter().map(|(_, r)| r.energy).sum();
        eprintln!("truth λ {lambda}: {dt:.3} s, E {e:.2}, mean angle to the true normals {errs:?}");
        for (l, r) in &rep.segments {
            let lv: Vec<_> = r.levels.iter().map(|l| (l.size, l.iterations)).collect();
            eprintln!("  segment {l}: E {:.3} {lv:?}", r.energy);
        }
    }
}

/// `SFS_BENCH_REPORT=scalegap`: how far the preview's converged normals lie
/// from those of the same scene solved at twice the preview's resolution
/// (averaged back onto the preview's pixels), against how far a looser stop
/// (`SFS_BENCH_TOL`, default 1e-2°) lies from the converged preview.
fn report_scale_gap(
    y: &Raster<f32>,
    labels: &Labels,
    light: [f32; 3],
    zr: &Raster<f32>,
    jobs: &[Job],
) {
    let (w, h) = y.size();
    let d = Settings::default();
    let solve = |y: &Raster<f32>, labels: &Labels, zr: &Raster<f32>, s: &Settings| {
        let t0 = std::time::Instant::now();
        let (_, n, _) = sfs(y, labels, light, zr, jobs, s, &|_| Ok(())).unwrap();
        (n, t0.elapsed().as_secs_f64())
    };
    let (w2, h2) = (2 * w, 2 * h);
    let y2 = Raster::from_vec(w2, h2, peer_shade(w2, h2)).unwrap();
    let labels2 = peer_labels(w2, h2);
    let zr2 = z_rough(&labels2, 0.5);
    let loose = env_or("SFS_BENCH_TOL", 1e-2);
    for lambda in [2.25, 4.0] {
        let s = Settings { lambda, ..d };
        let (n_conv, t_conv) = solve(
            y,
            labels,
            zr,
            &Settings {
                tolerance_deg: env_or("SFS_BENCH_REF_TOL", d.tolerance_deg),
                ..s
            },
        );
        let (n_loose, t_loose) = solve(
            y,
            labels,
            zr,
            &Settings {
                tolerance_deg: loose,
                ..s
            },
        );
        let (n_half, t_half) = solve(&y2, &labels2, &zr2, &s);
        // The half-scale normals averaged over each preview pixel's 2×2 block,
        // where all four lie in the preview pixel's segment.
        let down: Vec<Option<[f32; 3]>> = (0..w * h)
            .map(|i| {
                let (x, yy) = (i % w, i / w);
                let lab = labels.raster.data()[i];
                let mut a = [0f32; 3];
                for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let j = (2 * yy + dy) * w2 + 2 * x + dx;
                    if labels2.raster.data()[j] != lab {
                        return None;
                    }
                    let v = n_half.data()[j];
                    (0..3).for_each(|c| a[c] += v[c]);
                }
                let l = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
                Some(a.map(|c| c / l))
            })
            .collect();
        for j in jobs {
            let (mut res, mut stop, mut both, mut k) = (0f64, 0f64, 0f64, 0usize);
            for (i, d) in down.iter().enumerate() {
                if let (true, Some(d)) = (labels.raster.data()[i] == j.label, d) {
                    let (c, l) = (n_conv.data()[i], n_loose.data()[i]);
                    res += angle_deg(c, *d);
                    stop += angle_deg(l, c);
                    both += angle_deg(l, *d);
                    k += 1;
                }
            }
            let k = k.max(1) as f64;
            eprintln!(
                "scale gap λ {lambda} segment {}: converged ¼ vs ½ {:.2}°, stop {loose}° vs \
                 converged ¼ {:.2}°, stop vs ½ {:.2}°",
                j.label,
                res / k,
                stop / k,
                both / k
            );
        }
        eprintln!(
            "  times: converged ¼ {t_conv:.2} s, stop {loose}° {t_loose:.2} s, converged ½ \
             {t_half:.2} s"
        );
    }
}

criterion_group!(benches, bench_race, bench_heights, bench_preview);
criterion_main!(benches);
