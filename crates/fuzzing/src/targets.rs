//! The fuzz targets: each turns an input into a call of one of the toolkit's readers. A reader's `Err` is the
//! correct answer to a bad input; only a panic or a hang is a failure.

use std::path::Path;

use candle_core::Device;

/// What a target reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Target {
    /// The five DLP files of a scene (`Scene::load_json`); an input's first byte picks the file it replaces.
    Scene,
    /// A lot file (`Lot::from_yaml_str`).
    Lot,
    /// A run's `config.json`, intent or trajectory by the first byte (parse, then `validate`).
    RunConfig,
    /// A `--split` manifest (parse, then split the fixture folder's scenes).
    Manifest,
    /// A safetensors checkpoint (`training::checkpoint::load_tensors`).
    Checkpoint,
    /// A base-map PNG (`raster::BaseMap::from_png`, then sampled over canvases of several sizes), mutated by
    /// chunk ([`crate::png`]).
    BaseMap,
    /// The binary scene cache beside a scene: a mutated cache file resealed as valid
    /// (`dlp_data::cache::reseal`), so the payload reader itself sees it, then a cached load.
    Cache,
    /// The simulator's sidecar `<PREFIX>_synth.json` (`SynthSidecar::load`, then phase lookups).
    Sidecar,
}

/// Every target, by name.
pub const TARGETS: [(&str, Target); 8] = [
    ("scene", Target::Scene),
    ("lot", Target::Lot),
    ("run-config", Target::RunConfig),
    ("manifest", Target::Manifest),
    ("checkpoint", Target::Checkpoint),
    ("base-map", Target::BaseMap),
    ("cache", Target::Cache),
    ("sidecar", Target::Sidecar),
];

macro_rules! fixture {
    ($path:literal) => {
        include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/", $path)).as_slice()
    };
}

/// The fixture scene's five files, in the order of `dlp_data::paths::SUFFIXES`.
const SCENE: [&[u8]; 5] = [
    fixture!("scenes/FIX_0002_scene.json"),
    fixture!("scenes/FIX_0002_frames.json"),
    fixture!("scenes/FIX_0002_agents.json"),
    fixture!("scenes/FIX_0002_instances.json"),
    fixture!("scenes/FIX_0002_obstacles.json"),
];

impl Target {
    /// The target's name.
    pub fn name(self) -> &'static str {
        TARGETS.iter().find(|(_, t)| *t == self).map_or("?", |(n, _)| n)
    }

    /// The target named `name`.
    pub fn from_name(name: &str) -> Option<Target> {
        TARGETS.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
    }

    /// The valid inputs mutations start from.
    pub fn corpus(self) -> Vec<Vec<u8>> {
        let tagged = |tag: u8, bytes: &[u8]| [&[tag], bytes].concat();
        match self {
            Target::Scene => SCENE.iter().enumerate().map(|(i, f)| tagged(i as u8, f)).collect(),
            Target::Lot => vec![fixture!("maps/dlp.yml").to_vec()],
            Target::RunConfig => vec![
                tagged(0, fixture!("models/intent-table-i/config.json")),
                tagged(1, fixture!("models/trajectory-full/config.json")),
                tagged(2, fixture!("models/intent/config.json")),
            ],
            Target::Manifest => vec![br#"{"train": ["FIX_0001"], "val": ["FIX_0002"], "test": []}"#.to_vec()],
            Target::Checkpoint => vec![fixture!("models/trajectory-full/model.safetensors").to_vec()],
            Target::BaseMap => base_map_corpus(),
            Target::Cache => cache_corpus().into_iter().collect(),
            Target::Sidecar => vec![SIDECAR.as_bytes().to_vec()],
        }
    }

    /// How the target's inputs are mutated: PNGs by chunk, everything else as bytes.
    pub fn mutator(self) -> crate::Mutator {
        match self {
            Target::BaseMap => crate::png::mutate_png,
            _ => crate::mutate::mutate,
        }
    }

    /// Runs the reader on `input`, in the scratch folder `dir` where it needs files.
    pub fn exec(self, input: &[u8], dir: &Path) {
        let (tag, body) = input.split_first().map_or((0, input), |(t, b)| (*t, b));
        match self {
            Target::Scene => {
                let prefix = dir.join("FUZZ");
                let which = usize::from(tag) % 5;
                for (i, suffix) in dlp_data::paths::SUFFIXES.iter().enumerate() {
                    let bytes = if i == which { body } else { SCENE[i] };
                    if std::fs::write(dir.join(format!("FUZZ{suffix}")), bytes).is_err() {
                        return;
                    }
                }
                let _ = dlp_data::Scene::load_json(&prefix);
            }
            Target::Lot => {
                let _ = dlp_data::Lot::from_yaml_str(&String::from_utf8_lossy(input), Path::new("fuzz.yml"));
            }
            Target::RunConfig => match tag % 3 {
                0 => {
                    if let Ok(c) = serde_json::from_slice::<intent::train::IntentRunConfig>(body) {
                        let _ = c.validate();
                    }
                }
                1 => {
                    if let Ok(c) = serde_json::from_slice::<trajectory::train::TrajectoryRunConfig>(body) {
                        let _ = c.validate();
                    }
                }
                _ => {
                    if let Ok(c) = serde_json::from_slice::<intent::train::DenseRunConfig>(body) {
                        let _ = c.validate();
                    }
                }
            },
            Target::Manifest => {
                if let Ok(m) = serde_json::from_slice::<dlp_data::split_manifest::SplitManifest>(input) {
                    let names = ["FIX_0001".to_string(), "FIX_0002".to_string()];
                    let _ = m.to_split(Path::new("fuzz.json"), &names, dir);
                }
            }
            Target::Checkpoint => {
                let path = dir.join("fuzz.safetensors");
                if std::fs::write(&path, input).is_ok() {
                    let _ = training::checkpoint::load_tensors(&path, &Device::Cpu);
                }
            }
            Target::Cache => {
                let prefix = dir.join("CACHE");
                if write_scene(&prefix).is_err() {
                    return;
                }
                let policy = dlp_data::CachePolicy::Dir(dir.join("cache"));
                let paths = dlp_data::ScenePaths::from_prefix(&prefix);
                let (Some(path), Ok(sealed)) = (policy.cache_path(&prefix), dlp_data::cache::reseal(input, &paths))
                else {
                    return;
                };
                if std::fs::create_dir_all(dir.join("cache")).is_ok() && std::fs::write(&path, sealed).is_ok() {
                    let options = dlp_data::LoadOptions {
                        cache: policy,
                        ..dlp_data::LoadOptions::default()
                    };
                    let _ = dlp_data::dataset::load_scene(&prefix, &options);
                }
            }
            Target::Sidecar => {
                let prefix = dir.join("SIDE");
                let path = dlp_data::sidecar::SynthSidecar::path_of(&prefix);
                if std::fs::write(path, input).is_ok() {
                    if let Ok(Some(sidecar)) = dlp_data::sidecar::SynthSidecar::load(&prefix) {
                        let phases = sidecar.phases();
                        for p in &sidecar.parkings {
                            for frame in [0, p.committed_frame, p.maneuver_frame, usize::MAX] {
                                let _ = phases.phase(p.agent_token, frame);
                            }
                        }
                    }
                }
            }
            Target::BaseMap => {
                if let Ok(map) = raster::BaseMap::from_png(input) {
                    let (w, h) = map.dimensions();
                    let own = (
                        i32::try_from(w).unwrap_or(i32::MAX),
                        i32::try_from(h).unwrap_or(i32::MAX),
                    );
                    for (cw, ch) in [own, (140, 80), (1400, 800), (1, 1)] {
                        for k in 0..=32 {
                            let (col, row) = (cw / 32 * k - 1, ch / 32 * k - 1);
                            let _ = map.sample(col, row, cw, ch);
                            let _ = map.sample(cw - 1 - col, row, cw, ch);
                        }
                    }
                }
            }
        }
    }
}

/// Base maps of each colour type the rasterizer must convert (RGB, RGBA, 16-bit grey, grey with alpha), with
/// drivable-grey bands like the official file's, small enough for quick executions.
fn base_map_corpus() -> Vec<Vec<u8>> {
    use image::{DynamicImage, ImageFormat, Rgb, RgbImage};
    let rgb = RgbImage::from_fn(140, 80, |x, y| {
        if (y / 10) % 2 == 0 || x % 35 < 6 {
            Rgb([193, 193, 193])
        } else {
            Rgb([255, 255, 255])
        }
    });
    let base = DynamicImage::ImageRgb8(rgb);
    [
        base.clone(),
        DynamicImage::ImageRgba8(base.to_rgba8()),
        DynamicImage::ImageLuma16(base.to_luma16()),
        DynamicImage::ImageLumaA8(base.to_luma_alpha8()),
    ]
    .iter()
    .filter_map(|img| {
        let mut out = std::io::Cursor::new(Vec::new());
        img.write_to(&mut out, ImageFormat::Png).ok().map(|()| out.into_inner())
    })
    .collect()
}

/// A valid sidecar: two parked vehicles.
const SIDECAR: &str = r#"{
  "format": 1,
  "parkings": [
    {"agent_token": "9b1778d96e3db86af41585a94daab1b297a5920b", "spot_id": 78, "committed_frame": 3, "maneuver_frame": 40},
    {"agent_token": "0123456789abcdef0123456789abcdef01234567", "spot_id": 364, "committed_frame": 0, "maneuver_frame": 0}
  ]
}"#;

/// Writes the fixture scene FIX_0002's five files at `prefix` (once: later calls find them there).
fn write_scene(prefix: &Path) -> std::io::Result<()> {
    let name = prefix
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    for (bytes, suffix) in SCENE.iter().zip(dlp_data::paths::SUFFIXES) {
        let file = prefix.with_file_name(format!("{name}{suffix}"));
        if !file.exists() {
            std::fs::write(file, bytes)?;
        }
    }
    Ok(())
}

/// The cache file of the fixture scene FIX_0002 (built in a temporary folder), or none if that fails.
fn cache_corpus() -> Option<Vec<u8>> {
    let dir = std::env::temp_dir().join(format!("fuzz-cache-corpus-{}", std::process::id()));
    let prefix = dir.join("CACHE");
    std::fs::create_dir_all(&dir).ok()?;
    write_scene(&prefix).ok()?;
    let policy = dlp_data::CachePolicy::Dir(dir.clone());
    let options = dlp_data::LoadOptions {
        cache: policy.clone(),
        ..dlp_data::LoadOptions::default()
    };
    dlp_data::dataset::load_scene(&prefix, &options).ok()?;
    let bytes = std::fs::read(policy.cache_path(&prefix)?).ok();
    let _ = std::fs::remove_dir_all(&dir);
    bytes
}
