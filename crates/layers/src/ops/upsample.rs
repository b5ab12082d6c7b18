//! Nearest-neighbour ×2 upsampling, f32 NCHW on the CPU, with a direct backward: each input cell's gradient is the
//! sum of its 2×2 block's (candle's own `upsample_nearest2d` backward goes through a general path that measured
//! 27× slower than PyTorch's at the dense model's shapes, `bench-models --ops`).

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

struct Upsample2xFwd;

impl CustomOp1 for Upsample2xFwd {
    fn name(&self) -> &'static str {
        "pp-upsample-nearest2x"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let (b, c, h, w) = l.shape().dims4()?;
        let x = super::f32_slice(s, l, "upsample_nearest2x", "input")?;
        let (ho, wo) = (2 * h, 2 * w);
        let mut out = vec![0f32; b * c * ho * wo];
        if h > 0 && w > 0 {
            out.par_chunks_mut(ho * wo).enumerate().for_each(|(plane, o)| {
                let xp = &x[plane * h * w..(plane + 1) * h * w];
                for (i, row) in xp.chunks_exact(w).enumerate() {
                    let (top, bottom) = o[2 * i * wo..(2 * i + 2) * wo].split_at_mut(wo);
                    for (pair, &v) in top.chunks_exact_mut(2).zip(row) {
                        pair[0] = v;
                        pair[1] = v;
                    }
                    bottom.copy_from_slice(top);
                }
            });
        }
        Ok((CpuStorage::F32(out), Shape::from((b, c, ho, wo))))
    }

    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1_no_bwd(&Upsample2xBwd)?))
    }
}

/// `grad_out [B,C,2H,2W] → grad_x [B,C,H,W]`: the sum of each 2×2 block.
struct Upsample2xBwd;

impl CustomOp1 for Upsample2xBwd {
    fn name(&self) -> &'static str {
        "pp-upsample-nearest2x-bwd"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let (b, c, ho, wo) = l.shape().dims4()?;
        if ho % 2 != 0 || wo % 2 != 0 {
            candle_core::bail!("upsample_nearest2x backward: gradient {:?} has an odd size", l.shape());
        }
        let g = super::f32_slice(s, l, "upsample_nearest2x", "gradient")?;
        let (h, w) = (ho / 2, wo / 2);
        let mut gx = vec![0f32; b * c * h * w];
        if h > 0 && w > 0 {
            gx.par_chunks_mut(h * w).enumerate().for_each(|(plane, gp)| {
                let gop = &g[plane * ho * wo..(plane + 1) * ho * wo];
                for (i, row) in gp.chunks_exact_mut(w).enumerate() {
                    let (top, bottom) = (
                        &gop[2 * i * wo..(2 * i + 1) * wo],
                        &gop[(2 * i + 1) * wo..(2 * i + 2) * wo],
                    );
                    for ((d, t), u) in row.iter_mut().zip(top.chunks_exact(2)).zip(bottom.chunks_exact(2)) {
                        *d = (t[0] + t[1]) + (u[0] + u[1]);
                    }
                }
            });
        }
        Ok((CpuStorage::F32(gx), Shape::from((b, c, h, w))))
    }
}

/// Nearest-neighbour ×2 upsampling: `[B,C,H,W] → [B,C,2H,2W]`, each cell copied to its 2×2 block. f32 on the
/// CPU runs the custom op; any other device or dtype uses candle's `upsample_nearest2d`.
pub fn upsample_nearest2x(x: &Tensor) -> Result<Tensor> {
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        x.contiguous()?.apply_op1(Upsample2xFwd)
    } else {
        let (_, _, h, w) = x.dims4()?;
        x.upsample_nearest2d(2 * h, 2 * w)
    }
}
