//! Model checkpoints as safetensors files: atomic saves, and loads that check every tensor against the model.
//!
//! A checkpoint written for one config and loaded into a model of another fails with a [`CheckpointError`] naming
//! the file, the tensor and both shapes, instead of candle's bare "shape mismatch". Saves go to a temporary file in
//! the same folder and are renamed onto the target, so an interrupted write leaves the previous checkpoint intact.
//!
//! ```
//! use candle_core::{DType, Device};
//! use candle_nn::{VarBuilder, VarMap};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let dir = std::env::temp_dir().join(format!("training-ckpt-doc-{}", std::process::id()));
//! let path = dir.join("model.safetensors");
//! let saved = VarMap::new();
//! VarBuilder::from_varmap(&saved, DType::F32, &Device::Cpu).get((4, 3), "fc.weight")?;
//! training::checkpoint::save_varmap(&saved, &path)?;
//!
//! let other = VarMap::new();
//! VarBuilder::from_varmap(&other, DType::F32, &Device::Cpu).get((5, 3), "fc.weight")?;
//! let err = training::checkpoint::load_varmap(&other, &path).expect_err("must fail");
//! assert!(err.to_string().contains("fc.weight"));
//! # std::fs::remove_dir_all(&dir)?;
//! # Ok(())
//! # }
//! ```

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;

/// Why a checkpoint could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Reading, writing or renaming the file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not a valid safetensors file (truncated, corrupt, or another format).
    #[error("{path}: not a valid safetensors checkpoint: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        message: String,
    },
    /// A tensor of the model is missing from the file.
    #[error("{path}: tensor `{name}` (shape {expected:?}) is missing from the checkpoint")]
    Missing {
        /// The file.
        path: PathBuf,
        /// The tensor's variable name.
        name: String,
        /// Its shape in the model.
        expected: Vec<usize>,
    },
    /// The file holds a tensor that the model does not have.
    #[error("{path}: tensor `{name}` (shape {found:?}) in the checkpoint is not a parameter of this model")]
    Unexpected {
        /// The file.
        path: PathBuf,
        /// The tensor's name in the file.
        name: String,
        /// Its shape in the file.
        found: Vec<usize>,
    },
    /// A tensor has a different shape in the file than in the model (a checkpoint of another config).
    #[error("{path}: tensor `{name}` has shape {found:?} in the checkpoint but {expected:?} in the model")]
    ShapeMismatch {
        /// The file.
        path: PathBuf,
        /// The tensor's name.
        name: String,
        /// Its shape in the model.
        expected: Vec<usize>,
        /// Its shape in the file.
        found: Vec<usize>,
    },
    /// A tensor holds NaN or infinite values.
    #[error("{path}: tensor `{name}` holds non-finite values")]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// The tensor's name.
        name: String,
    },
    /// The file records the model config it was trained with, and it differs from the config it is loaded
    /// under (an edited or swapped `config.json`: same tensor shapes, different meaning).
    #[error("{path}: the weights were trained with another config: {differences}")]
    ConfigMismatch {
        /// The file.
        path: PathBuf,
        /// The differing fields, `field: <in the weights> (weights) vs <given> (config)`.
        differences: String,
    },
    /// A candle operation failed (dtype conversion, device copy).
    #[error("{path}: {source}")]
    Candle {
        /// The file.
        path: PathBuf,
        /// The candle error.
        source: candle_core::Error,
    },
}

fn candle_err(path: &Path) -> impl Fn(candle_core::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Candle {
        path: path.to_path_buf(),
        source,
    }
}

/// The safetensors metadata key under which a weight file records the model config it was trained with (JSON).
pub const CONFIG_METADATA_KEY: &str = "model_config";

/// Writes named tensors to `path` as safetensors, atomically (temporary file, then rename), creating the folder.
/// Names are written in sorted order, so equal tensors give byte-identical files.
pub fn save_tensors(tensors: &[(String, Tensor)], path: &Path) -> Result<(), CheckpointError> {
    save_tensors_with_metadata(tensors, None, path)
}

/// [`save_varmap`], recording `config` (as JSON, under [`CONFIG_METADATA_KEY`]) in the file's metadata, so that
/// [`check_config`] can later tell the weights from those of another config with the same shapes.
pub fn save_varmap_with_config<C: serde::Serialize>(
    varmap: &VarMap,
    config: &C,
    path: &Path,
) -> Result<(), CheckpointError> {
    let json = serde_json::to_string(config).map_err(|e| CheckpointError::Format {
        path: path.to_path_buf(),
        message: format!("cannot record the config: {e}"),
    })?;
    let meta = HashMap::from([(CONFIG_METADATA_KEY.to_string(), json)]);
    save_tensors_with_metadata(&varmap_tensors(varmap), Some(meta), path)
}

/// Checks the config recorded in the weight file at `path` (if any) against `config`. `Ok(true)`: recorded and
/// equal; `Ok(false)`: the file records none (written before configs were recorded, or by another tool);
/// [`CheckpointError::ConfigMismatch`] naming each differing field otherwise. The recorded JSON is read into `C`
/// first, so fields added to `C` since the file was written take their serde defaults on both sides.
pub fn check_config<C>(path: &Path, config: &C) -> Result<bool, CheckpointError>
where
    C: serde::Serialize + serde::de::DeserializeOwned + PartialEq,
{
    recorded_config_matches(&read_file(path)?, path, config)
}

/// [`check_config`] on the bytes of the file at `path`.
fn recorded_config_matches<C>(bytes: &[u8], path: &Path, config: &C) -> Result<bool, CheckpointError>
where
    C: serde::Serialize + serde::de::DeserializeOwned + PartialEq,
{
    let format = |message: String| CheckpointError::Format {
        path: path.to_path_buf(),
        message,
    };
    let (_, meta) = safetensors::SafeTensors::read_metadata(bytes).map_err(|e| format(e.to_string()))?;
    let Some(json) = meta.metadata().as_ref().and_then(|m| m.get(CONFIG_METADATA_KEY)) else {
        return Ok(false);
    };
    let recorded: serde_json::Value =
        serde_json::from_str(json).map_err(|e| format(format!("recorded config is not JSON: {e}")))?;
    let given = serde_json::to_value(config).map_err(|e| format(format!("cannot compare the config: {e}")))?;
    // Read as `C` when it still parses (defaults fill fields added since); as plain JSON when `C` has changed.
    let recorded = match serde_json::from_value::<C>(recorded.clone()) {
        Ok(trained) if trained == *config => return Ok(true),
        Ok(trained) => serde_json::to_value(&trained).unwrap_or(recorded),
        Err(_) => recorded,
    };
    let mut differences = Vec::new();
    json_differences("", &recorded, &given, &mut differences);
    if differences.is_empty() {
        return Ok(true);
    }
    Err(CheckpointError::ConfigMismatch {
        path: path.to_path_buf(),
        differences: differences.join("; "),
    })
}

/// Appends `field: a (weights) vs b (config)` for every leaf where `a` and `b` differ.
fn json_differences(prefix: &str, a: &serde_json::Value, b: &serde_json::Value, out: &mut Vec<String>) {
    use serde_json::Value;
    let join = |k: &str| {
        if prefix.is_empty() {
            k.to_string()
        } else {
            format!("{prefix}.{k}")
        }
    };
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            for k in keys {
                let null = Value::Null;
                json_differences(&join(k), x.get(k).unwrap_or(&null), y.get(k).unwrap_or(&null), out);
            }
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
            for (i, (u, v)) in x.iter().zip(y).enumerate() {
                json_differences(&join(&i.to_string()), u, v, out);
            }
        }
        _ if a != b => out.push(format!(
            "{}: {a} (weights) vs {b} (config)",
            if prefix.is_empty() { "config" } else { prefix }
        )),
        _ => {}
    }
}

/// [`save_tensors`] with string `metadata` in the file's header (e.g. a config, a training loop's state).
pub fn save_tensors_with_metadata(
    tensors: &[(String, Tensor)],
    metadata: Option<HashMap<String, String>>,
    path: &Path,
) -> Result<(), CheckpointError> {
    let mut sorted: Vec<(&str, &Tensor)> = tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
    sorted.sort_by(|a, b| a.0.cmp(b.0));
    // `View::data` on a non-contiguous or GPU tensor copies; make each contiguous on the CPU first so the copy
    // cannot fail inside the serializer.
    let mut owned = Vec::with_capacity(sorted.len());
    for (name, t) in sorted {
        let t = t
            .to_device(&Device::Cpu)
            .and_then(|t| t.contiguous())
            .map_err(candle_err(path))?;
        owned.push((name.to_string(), t));
    }
    let bytes = safetensors::serialize(owned.iter().map(|(n, t)| (n.as_str(), t)), metadata).map_err(|e| {
        CheckpointError::Format {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    })?;
    write_atomic(path, &bytes)
}

/// The whole file at `path`.
fn read_file(path: &Path) -> Result<Vec<u8>, CheckpointError> {
    std::fs::read(path).map_err(|source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Reads every tensor of a safetensors file onto `device`.
pub fn load_tensors(path: &Path, device: &Device) -> Result<HashMap<String, Tensor>, CheckpointError> {
    tensors_of(&read_file(path)?, path, device)
}

/// A safetensors file's tensors by name and its string metadata.
pub type TensorsAndMetadata = (HashMap<String, Tensor>, HashMap<String, String>);

/// Every tensor of a safetensors file onto `device`, with the file's string metadata (empty if it has none).
pub fn load_tensors_with_metadata(path: &Path, device: &Device) -> Result<TensorsAndMetadata, CheckpointError> {
    let bytes = read_file(path)?;
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| CheckpointError::Format {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let meta = meta.metadata().clone().unwrap_or_default();
    Ok((tensors_of(&bytes, path, device)?, meta))
}

/// [`load_tensors`] after [`check_config`], from one read of the file.
pub fn load_tensors_checked<C>(
    path: &Path,
    device: &Device,
    config: &C,
) -> Result<HashMap<String, Tensor>, CheckpointError>
where
    C: serde::Serialize + serde::de::DeserializeOwned + PartialEq,
{
    let bytes = read_file(path)?;
    recorded_config_matches(&bytes, path, config)?;
    tensors_of(&bytes, path, device)
}

/// Every tensor of the safetensors bytes of the file at `path`, on `device`.
fn tensors_of(bytes: &[u8], path: &Path, device: &Device) -> Result<HashMap<String, Tensor>, CheckpointError> {
    let st = safetensors::SafeTensors::deserialize(bytes).map_err(|e| CheckpointError::Format {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let mut out = HashMap::with_capacity(st.len());
    for (name, view) in st.tensors() {
        let t = candle_core::safetensors::Load::load(&view, device).map_err(candle_err(path))?;
        out.insert(name, t);
    }
    Ok(out)
}

/// Saves every variable of `varmap` to `path` (see [`save_tensors`]).
pub fn save_varmap(varmap: &VarMap, path: &Path) -> Result<(), CheckpointError> {
    save_tensors(&varmap_tensors(varmap), path)
}

/// The variables of `varmap` as named tensors, sorted by name.
pub fn varmap_tensors(varmap: &VarMap) -> Vec<(String, Tensor)> {
    let data = varmap.data().lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let mut v: Vec<(String, Tensor)> = data
        .iter()
        .map(|(n, var)| (n.clone(), var.as_tensor().clone()))
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// Loads `path` into the variables of `varmap`, checking the whole file before changing anything: every variable
/// must be present with the same shape, the file may hold no other tensor, and all values must be finite.
/// Tensors are converted to each variable's dtype and device.
pub fn load_varmap(varmap: &VarMap, path: &Path) -> Result<(), CheckpointError> {
    set_varmap(varmap, path, load_tensors(path, &varmap_device(varmap))?)
}

/// [`load_varmap`] after [`check_config`], from one read of the file.
pub fn load_varmap_checked<C>(varmap: &VarMap, path: &Path, config: &C) -> Result<(), CheckpointError>
where
    C: serde::Serialize + serde::de::DeserializeOwned + PartialEq,
{
    set_varmap(
        varmap,
        path,
        load_tensors_checked(path, &varmap_device(varmap), config)?,
    )
}

/// The device of the variables of `varmap` (the CPU for an empty map).
fn varmap_device(varmap: &VarMap) -> Device {
    let data = varmap.data().lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    data.values().next().map(|v| v.device().clone()).unwrap_or(Device::Cpu)
}

/// Sets the variables of `varmap` from `file`, the tensors read from `path`, with the checks of [`load_varmap`]
/// (every variable present with its shape, nothing else, all finite; nothing changes unless all pass).
pub fn set_varmap(varmap: &VarMap, path: &Path, mut file: HashMap<String, Tensor>) -> Result<(), CheckpointError> {
    let data = varmap.data().lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    let mut staged = Vec::with_capacity(names.len());
    for name in names {
        let var = &data[name];
        let expected = var.dims().to_vec();
        let Some(t) = file.remove(name.as_str()) else {
            return Err(CheckpointError::Missing {
                path: path.to_path_buf(),
                name: name.clone(),
                expected,
            });
        };
        if t.dims() != expected.as_slice() {
            return Err(CheckpointError::ShapeMismatch {
                path: path.to_path_buf(),
                name: name.clone(),
                expected,
                found: t.dims().to_vec(),
            });
        }
        let finite = t
            .to_dtype(DType::F64)
            .and_then(|x| x.flatten_all())
            .and_then(|x| x.to_vec1::<f64>())
            .map_err(candle_err(path))?
            .iter()
            .all(|x| x.is_finite());
        if !finite {
            return Err(CheckpointError::NonFinite {
                path: path.to_path_buf(),
                name: name.clone(),
            });
        }
        let t = t.to_dtype(var.dtype()).map_err(candle_err(path))?;
        staged.push((var, t));
    }
    let mut extra: Vec<(String, Tensor)> = file.into_iter().collect();
    extra.sort_by(|a, b| a.0.cmp(&b.0));
    if let Some((name, t)) = extra.into_iter().next() {
        return Err(CheckpointError::Unexpected {
            path: path.to_path_buf(),
            name,
            found: t.dims().to_vec(),
        });
    }
    for (var, t) in staged {
        var.set(&t).map_err(candle_err(path))?;
    }
    Ok(())
}

/// Writes `bytes` to `path` atomically ([`fsio::write_atomic`]).
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    fsio::write_atomic(path, bytes).map_err(|(path, source)| CheckpointError::Io { path, source })
}

/// Warm start: sets every variable of `model` that the weights file at `path` holds under the same name to the
/// file's tensor, and returns the names taken, sorted. The file's other tensors are ignored (another model's
/// parts); a shared name with another shape is a [`CheckpointError::ShapeMismatch`], and a file sharing no name
/// with the model a [`CheckpointError::Format`] (it cannot be what was meant).
pub fn warm_start(model: &VarMap, path: &Path) -> Result<Vec<String>, CheckpointError> {
    let data = model.data().lock().unwrap_or_else(|p| p.into_inner());
    let device = match data.values().next() {
        Some(v) => v.device().clone(),
        None => return Ok(Vec::new()),
    };
    let file = load_tensors(path, &device)?;
    let mut taken = Vec::new();
    for (name, var) in data.iter() {
        let Some(t) = file.get(name) else { continue };
        if t.dims() != var.dims() {
            return Err(CheckpointError::ShapeMismatch {
                path: path.to_path_buf(),
                name: name.clone(),
                found: t.dims().to_vec(),
                expected: var.dims().to_vec(),
            });
        }
        t.to_dtype(var.dtype())
            .and_then(|t| var.set(&t))
            .map_err(|e| CheckpointError::Format {
                path: path.to_path_buf(),
                message: format!("setting `{name}`: {e}"),
            })?;
        taken.push(name.clone());
    }
    if taken.is_empty() {
        return Err(CheckpointError::Format {
            path: path.to_path_buf(),
            message: "shares no variable name with the model to warm-start".into(),
        });
    }
    taken.sort();
    Ok(taken)
}

/// [`warm_start`] from the best weights (`model.safetensors`) of the run folder `run_dir`, saying on stderr how
/// many variables it took and which: the trainers' `init_from` setting.
pub fn warm_start_from_run(model: &VarMap, run_dir: &Path) -> Result<Vec<String>, CheckpointError> {
    let path = crate::run_dir::RunDir::new(run_dir).best_weights_path();
    let taken = warm_start(model, &path)?;
    eprintln!(
        "warm start from {}: {} variables ({})",
        path.display(),
        taken.len(),
        taken.join(", ")
    );
    Ok(taken)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_nn::VarBuilder;

    fn model(dir: &Path, rows: usize) -> (VarMap, PathBuf) {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
        vb.get((rows, 3), "a.weight").expect("var");
        vb.get(7, "b.bias").expect("var");
        (vm, dir.join("m.safetensors"))
    }

    fn tmpdir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("training-ckpt-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[derive(Debug, PartialEq, serde::Serialize, serde::Deserialize)]
    struct Cfg {
        steps: u32,
        scale: Vec<f64>,
        #[serde(default)]
        added_later: Option<u32>,
    }

    #[test]
    fn a_recorded_config_is_checked_and_its_differences_named() -> Result<(), Box<dyn std::error::Error>> {
        let dir = tmpdir("cfg");
        let (a, path) = model(&dir, 4);
        let cfg = Cfg {
            steps: 10,
            scale: vec![1.0, 0.5],
            added_later: None,
        };
        save_varmap_with_config(&a, &cfg, &path)?;
        // The weights still load as ever, and the same config passes.
        let (b, _) = model(&dir, 4);
        load_varmap(&b, &path)?;
        assert!(check_config(&path, &cfg)?);
        // Same shapes, another config: refused, each differing leaf named.
        let other = Cfg {
            steps: 30,
            scale: vec![1.0, 0.25],
            added_later: None,
        };
        match check_config(&path, &other) {
            Err(CheckpointError::ConfigMismatch { differences, .. }) => {
                assert!(
                    differences.contains("steps: 10 (weights) vs 30 (config)"),
                    "{differences}"
                );
                assert!(
                    differences.contains("scale.1: 0.5 (weights) vs 0.25 (config)"),
                    "{differences}"
                );
                assert!(!differences.contains("scale.0"), "{differences}");
            }
            other => panic!("{other:?}"),
        }
        // The loaders that check from the same read refuse it too, and accept the right config.
        assert!(matches!(
            load_varmap_checked(&b, &path, &other),
            Err(CheckpointError::ConfigMismatch { .. })
        ));
        assert!(matches!(
            load_tensors_checked(&path, &Device::Cpu, &other),
            Err(CheckpointError::ConfigMismatch { .. })
        ));
        load_varmap_checked(&b, &path, &cfg)?;
        assert_eq!(load_tensors_checked(&path, &Device::Cpu, &cfg)?.len(), 2);
        // A file without a recorded config (older, or another tool's) is not refused.
        save_varmap(&a, &path)?;
        assert!(!check_config(&path, &other)?);
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }

    #[test]
    fn round_trip_restores_values() -> Result<(), Box<dyn std::error::Error>> {
        let dir = tmpdir("rt");
        let (a, path) = model(&dir, 4);
        save_varmap(&a, &path)?;
        let (b, _) = model(&dir, 4);
        load_varmap(&b, &path)?;
        for ((na, ta), (nb, tb)) in varmap_tensors(&a).iter().zip(varmap_tensors(&b).iter()) {
            assert_eq!(na, nb);
            let d = (ta - tb)?.abs()?.flatten_all()?.max(0)?.to_scalar::<f32>()?;
            assert_eq!(d, 0.0, "{na}");
        }
        // Byte-identical re-save.
        let first = std::fs::read(&path)?;
        save_varmap(&b, &path)?;
        assert_eq!(first, std::fs::read(&path)?);
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }

    #[test]
    fn other_config_names_tensor_and_both_shapes() -> Result<(), Box<dyn std::error::Error>> {
        let dir = tmpdir("shape");
        let (a, path) = model(&dir, 4);
        save_varmap(&a, &path)?;
        let (b, _) = model(&dir, 5);
        let before = varmap_tensors(&b);
        match load_varmap(&b, &path) {
            Err(CheckpointError::ShapeMismatch {
                name, expected, found, ..
            }) => {
                assert_eq!(name, "a.weight");
                assert_eq!(expected, vec![5, 3]);
                assert_eq!(found, vec![4, 3]);
            }
            other => panic!("expected a shape mismatch, got {other:?}"),
        }
        // Nothing was changed by the failed load.
        let after = varmap_tensors(&b);
        for ((_, x), (_, y)) in before.iter().zip(after.iter()) {
            assert_eq!(x.flatten_all()?.to_vec1::<f32>()?, y.flatten_all()?.to_vec1::<f32>()?);
        }
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }

    #[test]
    fn missing_extra_truncated_and_nan_are_typed_errors() -> Result<(), Box<dyn std::error::Error>> {
        let dir = tmpdir("bad");
        let (a, path) = model(&dir, 4);
        // Missing tensor: the file lacks b.bias.
        let only_a: Vec<_> = varmap_tensors(&a)
            .into_iter()
            .filter(|(n, _)| n == "a.weight")
            .collect();
        save_tensors(&only_a, &path)?;
        assert!(matches!(load_varmap(&a, &path), Err(CheckpointError::Missing { name, .. }) if name == "b.bias"));
        // Extra tensor.
        let mut more = varmap_tensors(&a);
        more.push(("c.extra".into(), Tensor::zeros(2, DType::F32, &Device::Cpu)?));
        save_tensors(&more, &path)?;
        assert!(matches!(load_varmap(&a, &path), Err(CheckpointError::Unexpected { name, .. }) if name == "c.extra"));
        // NaN.
        let mut nan = varmap_tensors(&a);
        nan[1].1 = Tensor::new(&[f32::NAN; 7], &Device::Cpu)?;
        save_tensors(&nan, &path)?;
        assert!(matches!(load_varmap(&a, &path), Err(CheckpointError::NonFinite { name, .. }) if name == "b.bias"));
        // Truncated file.
        save_varmap(&a, &path)?;
        let bytes = std::fs::read(&path)?;
        std::fs::write(&path, &bytes[..bytes.len() / 2])?;
        let err = load_varmap(&a, &path).expect_err("must fail");
        assert!(matches!(err, CheckpointError::Format { .. }), "{err:?}");
        assert!(err.to_string().contains("m.safetensors"));
        // Missing file.
        assert!(matches!(
            load_varmap(&a, &dir.join("none.safetensors")),
            Err(CheckpointError::Io { .. })
        ));
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }
}
