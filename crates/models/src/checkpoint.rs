//! A checkpoint with its model as burn modules, for training and batch scoring: the file is
//! `beckon_intent::checkpoint`'s (its format, header and checks live there, with the live path),
//! its weights burn's record of a [`TemporalModel`].

use std::path::Path;

use beckon_intent::checkpoint::{invalid_at, CheckpointParts, MAGIC};
pub use beckon_intent::checkpoint::{
    CheckpointHeader, FirstProbability, Stepping, CHECKPOINT_VERSION, FEATURE_LAYOUT, FEATURE_LAYOUT_V1, FIRST_VERSION, RATE_HZ,
};
use beckon_intent::LiveCheckpoint;
use burn::module::Module;
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device};

use crate::temporal::{TemporalInit, TemporalModel};
use crate::ModelError;

/// A checkpoint loaded for training or batch scoring.
#[derive(Debug)]
pub struct Checkpoint {
    /// Its header.
    pub header: CheckpointHeader,
    /// The model, as burn modules.
    pub model: TemporalModel,
}

/// Gives the parameters of a module the ids 0, 1, 2, ... in the order burn visits them.
struct NumberedIds(u64);

impl NumberedIds {
    fn next<T: burn::module::ParameterValue>(&mut self, mut param: burn::module::Param<T>) -> burn::module::Param<T> {
        param.id = burn::module::ParamId::from(self.0);
        self.0 += 1;
        param
    }
}

impl burn::module::ModuleMapper for NumberedIds {
    fn map_float<const D: usize>(
        &mut self,
        param: burn::module::Param<burn::tensor::Tensor<D>>,
    ) -> burn::module::Param<burn::tensor::Tensor<D>> {
        self.next(param)
    }

    fn map_int<const D: usize>(
        &mut self,
        param: burn::module::Param<burn::tensor::Tensor<D, burn::tensor::Int>>,
    ) -> burn::module::Param<burn::tensor::Tensor<D, burn::tensor::Int>> {
        self.next(param)
    }

    fn map_bool<const D: usize>(
        &mut self,
        param: burn::module::Param<burn::tensor::Tensor<D, burn::tensor::Bool>>,
    ) -> burn::module::Param<burn::tensor::Tensor<D, burn::tensor::Bool>> {
        self.next(param)
    }
}

/// A module's weights as burnpack bytes, its parameters numbered in module order.
pub(crate) fn weights_bytes(module: impl Module) -> Result<Vec<u8>, String> {
    // burn draws every parameter's id at random; numbered in module order instead, identical
    // training writes identical files.
    let module = module.map(&mut NumberedIds(0));
    module.into_record().into_bytes().map(|b| b.to_vec()).map_err(|e| format!("{e:?}"))
}

/// Writes a container — `magic`, version, JSON header, burnpack weights — to `path`, atomically.
pub(crate) fn write_container(
    path: &Path,
    magic: &[u8],
    version: u32,
    header: &impl serde::Serialize,
    module: impl Module,
) -> Result<(), ModelError> {
    let weights = weights_bytes(module).map_err(|e| ModelError::Checkpoint(path.display().to_string(), e))?;
    Ok(beckon_intent::checkpoint::write_container(path, magic, version, header, &weights)?)
}

/// burn's record from the weight bytes of a container.
pub(crate) fn weights_record(path: &Path, weights: Vec<u8>) -> Result<ModuleRecord, ModelError> {
    ModuleRecord::from_bytes(Bytes::from_bytes_vec(weights)).map_err(|e| {
        ModelError::Checkpoint(path.display().to_string(), format!("weights are truncated or damaged ({})", plain(&format!("{e:?}"))))
    })
}

/// burn's error text without its Rust wrapping (`Io("Validation error: x")` -> `Validation error: x`).
fn plain(debug: &str) -> String {
    let mut s = debug.trim();
    while let Some(open) = s.find("(\"").filter(|&i| s[..i].chars().all(char::is_alphanumeric)) {
        s = s[open + 2..].trim_end_matches(')').trim_end_matches('"');
    }
    s.replace("\\\"", "\"")
}

/// Writes `model` with `header` to `path`, atomically.
pub fn save(path: &Path, header: &CheckpointHeader, model: &TemporalModel) -> Result<(), ModelError> {
    write_container(path, MAGIC, CHECKPOINT_VERSION, header, model.clone())
}

/// Reads a checkpoint and rebuilds its model as burn modules on the CPU.
pub fn load(path: &Path) -> Result<Checkpoint, ModelError> {
    let bytes = beckon_intent::checkpoint::read_checked(path, MAGIC, "Beckon checkpoint")?;
    load_bytes(path, &bytes)
}

/// As [`load`], from the bytes of a checkpoint file (`path` only names it in errors); the
/// entry point of the `bkn` fuzz target. Every check is the live loader's: what loads here
/// loads for a robot, and the other way round.
pub fn load_bytes(path: &Path, bytes: &[u8]) -> Result<Checkpoint, ModelError> {
    let CheckpointParts { version, weights, live } = beckon_intent::checkpoint::load_parts(path, bytes)?;
    let fail = invalid_at(path);
    let header = live.header;
    let record = weights_record(path, weights)?;
    let device = Device::flex();
    let model = if version == FIRST_VERSION {
        let v1 = crate::temporal::init_v1(&header.model, &device).try_load_record(record).map_err(|e| fail(format!("weights: {e:?}")))?;
        v1.into_current().ok_or_else(|| fail("weights: a version-1 model needs exactly one backbone".into()))?
    } else {
        header.model.init(&device).try_load_record(record).map_err(|e| fail(format!("weights: {e:?}")))?
    };
    Ok(Checkpoint { header, model })
}

/// The checkpoint as the live path runs it: its model's weights through the bytes a file of it
/// would hold, so evaluation streams exactly what `run` loads.
pub fn live(checkpoint: &Checkpoint) -> Result<LiveCheckpoint, ModelError> {
    let model = live_model(&checkpoint.model, &checkpoint.header.model)?;
    Ok(LiveCheckpoint { header: checkpoint.header.clone(), model })
}

/// `model` (of config `cfg`) as the live step runs it, read back from the bytes a checkpoint of
/// it holds.
pub fn live_model(model: &TemporalModel, cfg: &beckon_intent::TemporalConfig) -> Result<beckon_intent::LiveModel, ModelError> {
    let fail = |e: String| ModelError::Checkpoint("(trained model)".into(), e);
    let weights = weights_bytes(model.clone()).map_err(fail)?;
    let tensors = beckon_intent::burnpack::read(&weights).map_err(fail)?;
    beckon_intent::LiveModel::from_tensors(cfg, CHECKPOINT_VERSION, tensors).map_err(fail)
}
