//! Prints the statistics of one default scene:
//! `cargo run --release -p dlp-synth --example scene_stats -- [minutes] [seed] [arrivals_per_min]`.

use dlp_data::Lot;
use dlp_synth::{generate_scene, SynthConfig, MOVING_THRESHOLD_MPS};

fn main() {
    let mut args = std::env::args().skip(1);
    let minutes: f64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(10.0);
    let seed: u64 = args
        .next()
        .and_then(|a| a.parse().ok())
        .unwrap_or(SynthConfig::default().seed);
    let base = SynthConfig::with_seed(seed);
    let arrivals_per_min: f64 = args
        .next()
        .and_then(|a| a.parse().ok())
        .unwrap_or(base.arrivals_per_min);
    let cfg = SynthConfig {
        duration_s: minutes * 60.0,
        arrivals_per_min,
        ..base
    };
    let t0 = std::time::Instant::now();
    let out = generate_scene(&cfg, &Lot::dlp(), 1).expect("scene generates");
    let scene = &out.scene;
    // Vehicles moving in the last frame.
    let moving = scene.frames().last().map_or(0, |f| {
        f.instances
            .iter()
            .filter(|&&t| scene.instance(t).is_ok_and(|i| i.speed_mps > MOVING_THRESHOLD_MPS))
            .count()
    });
    println!("{:?}", out.stats);
    println!("moving at end: {moving}, took {:.1} s", t0.elapsed().as_secs_f64());
}
