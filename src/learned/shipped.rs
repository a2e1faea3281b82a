//! The model `--similarity learned` uses when no `--model` is given: the shipped run's
//! `model.bpk` and `model.json`, compiled into the binary so the default works from any
//! directory and on machines without the repository. Which run ships, and the recipe it was
//! trained with, is stated in the README ("Training configs").

use crate::error::Result;
use crate::learned::checkpoint::load_model_from_bytes;
use crate::learned::model::{MultiPatchNet, MultiPatchNetConfig};
use burn::prelude::*;
use std::path::Path;

/// The run folder of the shipped model (relative to the repository root).
pub const SHIPPED_RUN: &str = "runs/dense_rank2";

static WEIGHTS: &[u8] = include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/runs/dense_rank2/model.bpk"));
static CONFIG: &str = include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/runs/dense_rank2/model.json"));

/// Loads the shipped model onto `device`.
pub fn load_shipped(device: &Device) -> Result<(MultiPatchNet, MultiPatchNetConfig)> {
    let path = Path::new(SHIPPED_RUN).join("model.bpk");
    load_model_from_bytes(&path, CONFIG, WEIGHTS, device)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_compiled_in_model_equals_the_file_in_the_repository() {
        let device = Device::flex();
        let (shipped, cfg) = load_shipped(&device).unwrap();
        let file = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join(SHIPPED_RUN)
            .join("model.bpk");
        let (from_file, cfg2) = crate::learned::checkpoint::load_model(&file, &device).unwrap();
        assert_eq!(format!("{cfg:?}"), format!("{cfg2:?}"));
        let p = cfg.patch_size();
        let x = Tensor::<4>::random([2, 5, p, p], burn::tensor::Distribution::Normal(0.0, 1.0), &device);
        let a = crate::learned::backend::to_vec(shipped.forward(x.clone())).unwrap();
        let b = crate::learned::backend::to_vec(from_file.forward(x)).unwrap();
        assert_eq!(a, b);
    }
}
