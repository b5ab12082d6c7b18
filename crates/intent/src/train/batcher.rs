//! The only code of intent training that builds tensors' contents: an epoch's batches of `(group, candidate)`
//! items, and their rendering into images, features, targets and whole-group spans.

use dlp_data::Scene;
use raster::Renderer;

use crate::config::IntentConfig;
use crate::dataset::{candidate_item, group_inputs, Sample};
use crate::error::Result;
use crate::model::GroupSpan;
use crate::train::config::IntentLoss;

/// A rendered batch, on the host.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// `[n, 3, H, W]` images, row-major.
    pub images: Vec<f32>,
    /// `[n, F]` scaled features.
    pub features: Vec<f32>,
    /// 1 for the taken candidate, else 0.
    pub targets: Vec<f32>,
    /// The whole groups in the batch (consecutive candidates of one sample covering its group).
    pub spans: Vec<GroupSpan>,
}

/// One epoch's batches of `(sample, candidate)` items, shuffled from `seed`.
///
/// - BCE: every candidate image of every group, shuffled, in batches of `batch_size` (a last batch of one image is
///   dropped: batch norm needs two).
/// - Group softmax: the groups shuffled, then packed whole and in order into batches of at most `batch_size`
///   images (a group larger than that makes a batch alone; every group has at least two candidates).
pub fn epoch_batches(samples: &[Sample], loss: IntentLoss, batch_size: usize, seed: u64) -> Vec<Vec<(usize, usize)>> {
    let group = |i: usize| (0..samples[i].group_size()).map(move |k| (i, k));
    match loss {
        IntentLoss::Bce => {
            let mut order: Vec<(usize, usize)> = (0..samples.len()).flat_map(group).collect();
            seeded::shuffle(&mut order, seed);
            order
                .chunks(batch_size.max(1))
                .filter(|c| c.len() > 1)
                .map(<[(usize, usize)]>::to_vec)
                .collect()
        }
        IntentLoss::GroupSoftmax => {
            let mut order: Vec<usize> = (0..samples.len()).collect();
            seeded::shuffle(&mut order, seed);
            let mut out: Vec<Vec<(usize, usize)>> = Vec::new();
            let mut cur: Vec<(usize, usize)> = Vec::new();
            for i in order {
                if !cur.is_empty() && cur.len() + samples[i].group_size() > batch_size {
                    out.push(std::mem::take(&mut cur));
                }
                cur.extend(group(i));
            }
            if !cur.is_empty() {
                out.push(cur);
            }
            out
        }
    }
}

/// Renders a batch: each run of consecutive items of one sample from one rendering of its group (a single item
/// alone); a run that covers its whole group becomes a [`GroupSpan`]. `scenes` are indexed by `Sample::scene`.
pub fn render_batch(
    scenes: &[Scene],
    renderer: &Renderer<'_>,
    cfg: &IntentConfig,
    samples: &[Sample],
    items: &[(usize, usize)],
) -> Result<Batch> {
    let (s_px, f_len) = (cfg.image_size_px(), cfg.features.len());
    let mut batch = Batch {
        images: Vec::with_capacity(items.len() * 3 * s_px * s_px),
        features: Vec::with_capacity(items.len() * f_len),
        targets: Vec::with_capacity(items.len()),
        spans: Vec::new(),
    };
    let mut start = 0;
    while start < items.len() {
        let i = items[start].0;
        let len = items[start..].iter().take_while(|it| it.0 == i).count();
        let run = &items[start..start + len];
        let s = &samples[i];
        let scene = &scenes[s.scene];
        if len == 1 {
            let (img, f, y) = candidate_item(scene, renderer, cfg, s, run[0].1)?;
            batch.images.extend_from_slice(&img);
            batch.features.extend_from_slice(&f);
            batch.targets.push(y);
        } else {
            let g = group_inputs(scene, renderer, cfg, s)?;
            for &(_, k) in run {
                let img = g.painted.get(k).unwrap_or(&g.base);
                batch.images.extend_from_slice(&img.to_chw_f32());
                batch
                    .features
                    .extend_from_slice(&g.features[k * f_len..(k + 1) * f_len]);
                batch.targets.push(if k == s.label { 1.0 } else { 0.0 });
            }
        }
        if run.iter().map(|it| it.1).eq(0..s.group_size()) {
            batch.spans.push(GroupSpan {
                start,
                len,
                label: s.label,
            });
        }
        start += len;
    }
    Ok(batch)
}
