//! 2×2 max pooling with stride 2 (floor on odd sizes), f32 NCHW on the CPU, with a direct backward that routes each
//! gradient to the first maximum of its window (candle's own backward goes through upsampling and comparisons).

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

fn dims(l: &Layout) -> Result<(usize, usize, usize, usize)> {
    let (b, c, h, w) = l.shape().dims4()?;
    if h < 2 || w < 2 {
        candle_core::bail!("max_pool2x2: input {:?} is smaller than the 2×2 window", l.shape());
    }
    Ok((b, c, h, w))
}

/// Index (0..4) of the first maximum among the window's four values, in row-major order.
#[inline]
fn argmax4(v: [f32; 4]) -> usize {
    let mut best = 0;
    for i in 1..4 {
        if v[i] > v[best] {
            best = i;
        }
    }
    best
}

struct MaxPoolFwd;

impl CustomOp1 for MaxPoolFwd {
    fn name(&self) -> &'static str {
        "pp-max-pool2x2"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let (b, c, h, w) = dims(l)?;
        let x = super::f32_slice(s, l, "max_pool2x2", "input")?;
        let (ho, wo) = (h / 2, w / 2);
        let mut out = vec![0f32; b * c * ho * wo];
        out.par_chunks_mut(ho * wo).enumerate().for_each(|(plane, o)| {
            let xp = &x[plane * h * w..(plane + 1) * h * w];
            for i in 0..ho {
                let (r0, r1) = (&xp[2 * i * w..], &xp[(2 * i + 1) * w..]);
                for j in 0..wo {
                    o[i * wo + j] = r0[2 * j].max(r0[2 * j + 1]).max(r1[2 * j].max(r1[2 * j + 1]));
                }
            }
        });
        Ok((CpuStorage::F32(out), Shape::from((b, c, ho, wo))))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(arg.apply_op2_no_bwd(&grad.contiguous()?, &MaxPoolBwd)?))
    }
}

/// `(x, grad_out) → grad_x`.
struct MaxPoolBwd;

impl CustomOp2 for MaxPoolBwd {
    fn name(&self) -> &'static str {
        "pp-max-pool2x2-bwd"
    }

    fn cpu_fwd(&self, sx: &CpuStorage, lx: &Layout, sg: &CpuStorage, lg: &Layout) -> Result<(CpuStorage, Shape)> {
        let (b, c, h, w) = dims(lx)?;
        let (x, g) = (
            super::f32_slice(sx, lx, "max_pool2x2", "input")?,
            super::f32_slice(sg, lg, "max_pool2x2", "gradient")?,
        );
        let (ho, wo) = (h / 2, w / 2);
        if g.len() != b * c * ho * wo {
            candle_core::bail!(
                "max_pool2x2 backward: gradient {:?} does not match input {:?}",
                lg.shape(),
                lx.shape()
            );
        }
        let mut gx = vec![0f32; b * c * h * w];
        gx.par_chunks_mut(h * w).enumerate().for_each(|(plane, gp)| {
            let xp = &x[plane * h * w..(plane + 1) * h * w];
            let gop = &g[plane * ho * wo..(plane + 1) * ho * wo];
            for i in 0..ho {
                for j in 0..wo {
                    let idx = [
                        2 * i * w + 2 * j,
                        2 * i * w + 2 * j + 1,
                        (2 * i + 1) * w + 2 * j,
                        (2 * i + 1) * w + 2 * j + 1,
                    ];
                    let k = argmax4([xp[idx[0]], xp[idx[1]], xp[idx[2]], xp[idx[3]]]);
                    gp[idx[k]] = gop[i * wo + j];
                }
            }
        });
        Ok((CpuStorage::F32(gx), lx.shape().clone()))
    }
}

/// 2×2 max pooling with stride 2: `[B,C,H,W] → [B,C,H/2,W/2]` (floor). f32 on the CPU runs the custom op; any
/// other device or dtype reshapes into windows and takes `max` twice (candle's reduce-max backward routes the
/// gradient correctly, unlike its `max_pool2d` backward, which scales it by 1/4).
pub fn max_pool2x2(x: &Tensor) -> Result<Tensor> {
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        x.contiguous()?.apply_op1(MaxPoolFwd)
    } else {
        let (b, c, h, w) = x.dims4()?;
        let (ho, wo) = (h / 2, w / 2);
        x.narrow(2, 0, 2 * ho)?
            .narrow(3, 0, 2 * wo)?
            .reshape((b, c, ho, 2, wo, 2))?
            .max(5)?
            .max(3)
    }
}
