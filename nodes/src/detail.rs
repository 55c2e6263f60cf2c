//! `detail` → Z_detail (paper §2.3.4, Eqs. 17–20): fine detail from the
//! albedo-normalised brightness, either the brightness itself used as a
//! height (Eq. 17) or the magnitude of its gradient with the 3×3 Prewitt
//! kernels (Eqs. 18–20), borders replicated.
//!
//! Neither is a true shape — the paper says so — which is why the blend
//! gives it a weight below 0.05. The Prewitt pass is written as column sums
//! and differences over three rows, so each output row costs a handful of
//! vectorisable additions and one square root per pixel.

use std::sync::Arc;

use rayon::prelude::*;

use crate::node::{
    EvalCtx, Inputs, Node, NodeError, Outputs, ParamKind, ParamSpec, Params, PortSpec,
};
use crate::raster::Raster;
use crate::value::{PortType, Value};

/// Prewitt gradient magnitude `√(∇x² + ∇y²)` of `y` (Eq. 19–20), replicated borders.
pub fn prewitt_magnitude(y: &Raster<f32>) -> Raster<f32> {
    let (w, h) = y.size();
    let mut out = Raster::filled(w, h, 0.0f32);
    if w == 0 || h == 0 {
        return out;
    }
    out.par_rows_mut().for_each_init(
        || (vec![0f32; w + 2], vec![0f32; w + 2]),
        |(sum, diff), (row, dst)| {
            let r0 = y.row(row.saturating_sub(1));
            let r1 = y.row(row);
            let r2 = y.row((row + 1).min(h - 1));
            // Column sums (for ∇x) and top-minus-bottom differences (for ∇y),
            // padded by one replicated column on each side.
            for x in 0..w {
                sum[x + 1] = r0[x] + r1[x] + r2[x];
                diff[x + 1] = r0[x] - r2[x];
            }
            sum[0] = sum[1];
            sum[w + 1] = sum[w];
            diff[0] = diff[1];
            diff[w + 1] = diff[w];
            for x in 0..w {
                let gx = sum[x] - sum[x + 2];
                let gy = diff[x] + diff[x + 1] + diff[x + 2];
                dst[x] = (gx * gx + gy * gy).sqrt();
            }
        },
    );
    out
}

/// The `detail` node.
pub struct Detail;

const INPUTS: &[PortSpec] = &[PortSpec::new(
    "gray",
    PortType::Gray,
    "albedo-normalised brightness (or plain lightness)",
)];
const OUTPUTS: &[PortSpec] = &[PortSpec::new("z_detail", PortType::Height, "Z_detail")];
const PARAMS: &[ParamSpec] = &[ParamSpec {
    name: "mode",
    kind: ParamKind::Choice {
        default: "brightness",
        choices: &["brightness", "gradient"],
    },
    doc: "brightness: Z = Y (Eq. 17); gradient: Z = |∇Y| with Prewitt kernels (Eqs. 18–20)",
}];

impl Node for Detail {
    fn kind(&self) -> &'static str {
        "detail"
    }
    fn label(&self) -> &'static str {
        "Fine detail"
    }
    fn category(&self) -> &'static str {
        "Volume"
    }
    fn doc(&self) -> &'static str {
        "Z_detail (paper §2.3.4): the albedo-normalised brightness used as a height (Eq. 17), \
         or its gradient magnitude with 3x3 Prewitt kernels (Eqs. 18-20). Blend it with a \
         weight below 0.05."
    }
    fn inputs(&self) -> &'static [PortSpec] {
        INPUTS
    }
    fn outputs(&self) -> &'static [PortSpec] {
        OUTPUTS
    }
    fn params(&self) -> &'static [ParamSpec] {
        PARAMS
    }
    fn eval(
        &self,
        inputs: &Inputs<'_>,
        params: &Params<'_>,
        _ctx: &EvalCtx<'_>,
    ) -> Result<Outputs, NodeError> {
        let y = inputs.gray("gray")?;
        let z = match params.text("mode")? {
            "gradient" => prewitt_magnitude(y),
            _ => y.map(|v| if v.is_finite() { *v } else { 0.0 }),
        };
        Ok(Outputs::new(vec![Value::Height(Arc::new(z))]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Direct evaluation of Eq. 20 for comparison.
    fn prewitt_naive(y: &Raster<f32>) -> Raster<f32> {
        let (w, h) = y.size();
        let at = |x: isize, yy: isize| {
            *y.at(
                x.clamp(0, w as isize - 1) as usize,
                yy.clamp(0, h as isize - 1) as usize,
            )
        };
        Raster::from_fn(w, h, |x, yy| {
            let (x, yy) = (x as isize, yy as isize);
            let mut gx = 0.0;
            let mut gy = 0.0;
            for d in -1..=1 {
                gx += at(x - 1, yy + d) - at(x + 1, yy + d);
                gy += at(x + d, yy - 1) - at(x + d, yy + 1);
            }
            (gx * gx + gy * gy).sqrt()
        })
    }

    #[test]
    fn matches_the_kernels_of_eq_20() {
        let y = Raster::from_fn(13, 7, |x, y| ((x * 7 + y * 13) % 11) as f32 / 11.0);
        let fast = prewitt_magnitude(&y);
        let slow = prewitt_naive(&y);
        for (a, b) in fast.data().iter().zip(slow.data()) {
            assert!((a - b).abs() < 1e-5, "{a} {b}");
        }
    }

    #[test]
    fn a_vertical_step_gives_three_times_the_jump() {
        let y = Raster::from_fn(6, 3, |x, _| if x < 3 { 0.0 } else { 1.0 });
        let g = prewitt_magnitude(&y);
        assert_eq!(*g.at(2, 1), 3.0);
        assert_eq!(*g.at(3, 1), 3.0);
        assert_eq!(*g.at(0, 1), 0.0);
    }

    #[test]
    fn single_pixel_and_empty_inputs() {
        assert_eq!(prewitt_magnitude(&Raster::filled(1, 1, 0.5)).data(), &[0.0]);
        assert!(prewitt_magnitude(&Raster::filled(0, 0, 0.5)).is_empty());
    }
}
