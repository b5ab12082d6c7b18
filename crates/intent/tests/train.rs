//! The intent trainer's pieces: epoch batches, seeded rebalancing, the loss names.

use dlp_data::{Lot, Scene};
use intent::dataset::{Sample, SampleConfig};
use intent::train::{balanced_subset, epoch_batches, samples_of, IntentLoss};
use intent::IntentConfig;
use raster::Renderer;

/// Samples with the given group sizes (spots + bypass), labelled bypass.
fn fake_samples(sizes: &[usize]) -> Vec<Sample> {
    let spot = |id: u32| raster::SpotCandidate {
        spot_id: id,
        position_m: glam::DVec2::ZERO,
        ego_position_m: glam::DVec2::ZERO,
        heading_rad: 0.0,
        distance_m: 1.0,
        bearing_abs_rad: 0.0,
    };
    sizes
        .iter()
        .enumerate()
        .map(|(i, &n)| Sample {
            scene: 0,
            instance: dlp_data::token::InstanceToken::parse_hex(&"0".repeat(40)).expect("40 hex digits"),
            frame_index: i,
            spots: (1..n as u32).map(spot).collect(),
            lane_positions_m: Vec::new(),
            label: n - 1,
        })
        .collect()
}

#[test]
fn epoch_batches_cover_every_item_once_and_keep_groups_whole() {
    let samples = fake_samples(&[3, 5, 2, 12, 4, 7, 2, 9]);
    let total: usize = samples.iter().map(Sample::group_size).sum();
    let sorted = |b: &[Vec<(usize, usize)>]| {
        let mut v: Vec<(usize, usize)> = b.concat();
        v.sort_unstable();
        v
    };
    let every: Vec<(usize, usize)> = (0..samples.len())
        .flat_map(|i| (0..samples[i].group_size()).map(move |k| (i, k)))
        .collect();

    // BCE: shuffled images; full batches, the last one kept unless it holds one image.
    let bce = epoch_batches(&samples, IntentLoss::Bce, 8, 3);
    assert_eq!(bce, epoch_batches(&samples, IntentLoss::Bce, 8, 3));
    assert_ne!(bce, epoch_batches(&samples, IntentLoss::Bce, 8, 4));
    assert_eq!(bce.len(), total / 8 + usize::from(total % 8 > 1));
    assert!(bce.iter().all(|b| b.len() <= 8 && b.len() > 1));
    if total % 8 != 1 {
        assert_eq!(sorted(&bce), every);
    }

    // Group softmax: whole groups, at most 8 images unless one group is larger, every group once.
    let grouped = epoch_batches(&samples, IntentLoss::GroupSoftmax, 8, 3);
    assert_eq!(grouped, epoch_batches(&samples, IntentLoss::GroupSoftmax, 8, 3));
    assert_eq!(sorted(&grouped), every);
    for b in &grouped {
        let mut seen = Vec::new();
        let mut j = 0;
        while j < b.len() {
            let i = b[j].0;
            let n = samples[i].group_size();
            assert!(b[j..j + n].iter().map(|it| it.1).eq(0..n), "{b:?}: group {i} not whole");
            seen.push(i);
            j += n;
        }
        assert!(b.len() <= 8 || seen.len() == 1, "{b:?}");
    }
    // The 12-candidate group makes a batch alone.
    assert!(grouped.iter().any(|b| b.len() == 12));
}

#[test]
fn balanced_subset_draws_the_asked_share_of_spot_groups() -> anyhow::Result<()> {
    let cfg = dlp_synth::SynthConfig {
        duration_s: 60.0,
        ..dlp_synth::SynthConfig::with_seed(3)
    };
    let lot = Lot::dlp();
    let scenes: Vec<Scene> = (1..=3)
        .map(|i| dlp_synth::generate_scene(&cfg, &lot, i).map(|o| o.scene))
        .collect::<Result<_, _>>()?;
    let names: Vec<String> = scenes.iter().map(|s| s.name().to_string()).collect();
    let renderer = Renderer::new(&lot, IntentConfig::preset("cpu")?.raster)?;
    let all = samples_of(&scenes, &names, &renderer, &SampleConfig::default())?;
    let spots = all.iter().filter(|s| !s.is_bypass()).count();
    let bypass = all.len() - spots;
    assert!(spots >= 2 && bypass >= 2, "{spots} spot and {bypass} bypass groups");
    let max = (2 * spots.min(bypass)).min(20);
    let b = balanced_subset(all.clone(), max, 0.5, 9)?;
    assert_eq!(b.len(), max);
    assert_eq!(b.iter().filter(|s| !s.is_bypass()).count(), max / 2);
    // Deterministic, and a share beyond the available spot groups takes them all.
    assert_eq!(b, balanced_subset(all.clone(), max, 0.5, 9)?);
    let all_spots = balanced_subset(all.clone(), all.len(), 1.0, 9)?;
    assert_eq!(all_spots.iter().filter(|s| !s.is_bypass()).count(), spots);
    assert!(balanced_subset(all, 4, 1.5, 9).is_err());
    Ok(())
}

#[test]
fn losses_parse_print_and_refuse_unknown_names() {
    for (name, loss) in IntentLoss::ALL {
        assert_eq!(name.parse::<IntentLoss>().ok(), Some(loss));
        assert_eq!(loss.to_string(), name);
    }
    let e = match "hinge".parse::<IntentLoss>() {
        Ok(l) => panic!("`hinge` parsed as {l:?}"),
        Err(e) => e.to_string(),
    };
    assert!(e.contains("hinge") && e.contains("group-softmax"), "{e}");
}
