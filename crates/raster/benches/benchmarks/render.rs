//! Crops, candidate images and global frames in a busy synthetic frame.

use criterion::{criterion_group, Criterion, Throughput};
use dlp_data::synthetic::random_walk_scene;
use dlp_data::{Lot, Scene};
use raster::{RasterConfig, RenderMode, Renderer};

/// A 200-frame scene with 300 random-walk cars and 40 parked ones; returns it with its busiest frame index.
fn busy_scene() -> (Scene, usize) {
    let scene = random_walk_scene("BENCH", 200, 300, 40, 7).expect("synthetic scene");
    let (k, _) = scene
        .frames()
        .enumerate()
        .map(|(k, f)| (k, f.instances.len()))
        .max_by_key(|&(k, n)| (n, std::cmp::Reverse(k)))
        .expect("frames");
    (scene, k)
}

fn bench_render(c: &mut Criterion) {
    let lot = Lot::dlp();
    let (scene, k) = busy_scene();
    let frame = scene.frame_by_index(k).expect("frame");
    let tok = frame.token;
    // The target: the agent instance nearest the lot centre (the busiest window).
    let inst = *frame
        .instances
        .iter()
        .min_by(|a, b| {
            let d = |t: &dlp_data::token::InstanceToken| {
                scene
                    .instance(*t)
                    .map_or(f64::INFINITY, |i| i.coords_m.distance(glam::DVec2::new(70.0, 40.0)))
            };
            d(a).total_cmp(&d(b))
        })
        .expect("instances");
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
    let prep = fast.prepare(&scene, tok).expect("prepare");
    eprintln!(
        "busy frame {k}: {} agents in the frame, frame token {}",
        frame.instances.len(),
        prep.frame()
    );

    let mut g = c.benchmark_group("raster");
    g.throughput(Throughput::Elements(1));
    g.bench_function("intent_crop_fast_400px_tail10", |b| {
        b.iter(|| fast.crop(&scene, inst).expect("crop"));
    });
    g.bench_function("intent_crop_fast_prepared", |b| {
        b.iter(|| fast.crop_prepared(&scene, &prep, inst, None).expect("crop"));
    });
    let crop = fast.crop(&scene, inst).expect("crop");
    let spots: Vec<u32> = lot.spots().iter().take(10).map(|s| s.id).collect();
    g.throughput(Throughput::Elements(10));
    g.bench_function("candidate_images_10", |b| {
        b.iter(|| fast.candidate_images(&crop, &spots).expect("candidates"));
    });
    let mut bufs: Vec<raster::BevImage> = vec![crop.clone(); spots.len()];
    g.bench_function("candidate_images_10_reused_buffers", |b| {
        b.iter(|| {
            for (id, out) in spots.iter().zip(bufs.iter_mut()) {
                fast.paint_spot_into(&crop, *id, out).expect("paint");
            }
        });
    });
    g.throughput(Throughput::Elements(1));
    g.bench_function("global_frame_1400x800", |b| {
        b.iter(|| fast.global_frame(&scene, tok).expect("frame"));
    });
    g.bench_function("intent_crop_compat", |b| {
        b.iter(|| compat.crop(&scene, inst).expect("crop"));
    });
    g.bench_function("intent_candidates", |b| {
        b.iter(|| fast.intent_candidates(&scene, inst).expect("candidates"));
    });
    g.finish();
}

criterion_group!(benches, bench_render);
