//! Crops, candidate images and global frames in two synthetic frames: one at DLP's density (about 48 agent
//! instances per frame) and a very busy one (217 agents, about 4.5 times DLP's mean), both with 40 obstacles and
//! the intent preset's 10-step tails of stride 10.

use criterion::{criterion_group, Criterion, Throughput};
use dlp_data::synthetic::random_walk_scene;
use dlp_data::token::InstanceToken;
use dlp_data::{Lot, Scene};
use raster::{BevImage, RasterConfig, RenderMode, Renderer};

/// A 200-frame scene of random-walk cars and 40 parked ones, with the frame whose agent count is closest to
/// `want` (the busiest when `want` is `usize::MAX`; ties to the earlier frame).
fn scene_with(agents: usize, want: usize) -> (Scene, usize) {
    let scene = random_walk_scene("BENCH", 200, agents, 40, 7).expect("synthetic scene");
    let (k, _) = scene
        .frames()
        .enumerate()
        .map(|(k, f)| (k, f.instances.len()))
        .min_by_key(|&(k, n)| (n.abs_diff(want), k))
        .expect("frames");
    (scene, k)
}

/// The agent instance of frame `k` nearest the lot centre (the busiest window).
fn central_instance(scene: &Scene, k: usize) -> InstanceToken {
    let frame = scene.frame_by_index(k).expect("frame");
    let d = |t: &InstanceToken| {
        scene
            .instance(*t)
            .map_or(f64::INFINITY, |i| i.coords_m.distance(glam::DVec2::new(70.0, 40.0)))
    };
    *frame
        .instances
        .iter()
        .min_by(|a, b| d(a).total_cmp(&d(b)))
        .expect("instances")
}

fn bench_frame(c: &mut Criterion, label: &str, scene: &Scene, k: usize) {
    let lot = Lot::dlp();
    let frame = scene.frame_by_index(k).expect("frame");
    let tok = frame.token;
    let inst = central_instance(scene, k);
    let cfg = RasterConfig::intent(); // 400 x 400, 10-step tails, stride 10, fast mode
    let fast = Renderer::new(&lot, cfg.clone()).expect("renderer");
    let compat = Renderer::new(
        &lot,
        RasterConfig {
            mode: RenderMode::Compat,
            ..cfg
        },
    )
    .expect("renderer");
    let prep = fast.prepare(scene, tok).expect("prepare");
    eprintln!(
        "{label}: frame {k}, {} agent instances, {} obstacles",
        frame.instances.len(),
        scene.obstacles().len()
    );

    let mut g = c.benchmark_group(format!("raster_{label}"));
    g.throughput(Throughput::Elements(1));
    g.bench_function("intent_crop_fast_400px_tail10", |b| {
        b.iter(|| fast.crop(scene, inst).expect("crop"));
    });
    let mut out = BevImage::default();
    g.bench_function("intent_crop_fast_into", |b| {
        b.iter(|| fast.crop_into(scene, inst, &mut out).expect("crop"));
    });
    g.bench_function("intent_crop_fast_prepared", |b| {
        b.iter(|| fast.crop_prepared(scene, &prep, inst, None).expect("crop"));
    });
    let crop = fast.crop(scene, inst).expect("crop");
    let spots: Vec<u32> = lot.spots().iter().take(10).map(|s| s.id).collect();
    g.throughput(Throughput::Elements(10));
    g.bench_function("candidate_images_10", |b| {
        b.iter(|| fast.candidate_images(&crop, &spots).expect("candidates"));
    });
    let mut bufs: Vec<BevImage> = Vec::new();
    g.bench_function("candidate_images_10_into", |b| {
        b.iter(|| {
            fast.candidate_images_into(&crop, &spots, &mut bufs)
                .expect("candidates")
        });
    });
    g.throughput(Throughput::Elements(1));
    g.bench_function("global_frame_1400x800", |b| {
        b.iter(|| fast.global_frame(scene, tok).expect("frame"));
    });
    let mut global = BevImage::default();
    g.bench_function("global_frame_into", |b| {
        b.iter(|| fast.global_frame_into(scene, tok, &mut global).expect("frame"));
    });
    g.bench_function("intent_crop_compat", |b| {
        b.iter(|| compat.crop(scene, inst).expect("crop"));
    });
    g.bench_function("intent_candidates", |b| {
        b.iter(|| fast.intent_candidates(scene, inst).expect("candidates"));
    });
    g.finish();
}

fn bench_render(c: &mut Criterion) {
    let (dlp, k) = scene_with(96, 48);
    bench_frame(c, "dlp", &dlp, k);
    let (busy, k) = scene_with(300, usize::MAX);
    bench_frame(c, "busy", &busy, k);
}

criterion_group!(benches, bench_render);
