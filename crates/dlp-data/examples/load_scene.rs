//! Loads one scene and prints its counts, for peak-memory measurements:
//! `/usr/bin/time -v cargo run --release -p dlp-data --example load_scene -- PREFIX [--cache]`.
//! With `--write-large DIR` it first writes the large benchmark scene (the criterion bench's) to `DIR/SYN_LARGE`.

use std::time::Instant;

use dlp_data::dataset::load_scene;
use dlp_data::{CachePolicy, LoadOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("--write-large") {
        let dir = std::path::PathBuf::from(args.get(1).ok_or("--write-large DIR")?);
        std::fs::create_dir_all(&dir)?;
        let scene = dlp_data::synthetic::random_walk_scene("SYN_LARGE", 3000, 340, 150, 1)?;
        let paths = scene.save_json(dir.join("SYN_LARGE"))?;
        println!("wrote {}", paths.instances.display());
        return Ok(());
    }
    let prefix = args.first().ok_or("usage: load_scene PREFIX [--cache]")?;
    let cache = if args.iter().any(|a| a == "--cache") {
        CachePolicy::Beside
    } else {
        CachePolicy::Off
    };
    let t = Instant::now();
    let (scene, outcome) = load_scene(
        prefix.as_ref(),
        &LoadOptions {
            cache,
            ..LoadOptions::default()
        },
    )?;
    println!(
        "{} frames, {} agents, {} instances in {:.3} s ({outcome:?})",
        scene.frame_count(),
        scene.agents().len(),
        scene.instances().len(),
        t.elapsed().as_secs_f64()
    );
    Ok(())
}
