//! Model files (egonav-model): the input as a model directory's `model.json`
//! (`ModelBundle::parse_manifest`, what `read_manifest` and `load` call); as a checkpoint
//! manifest (`checkpoint::parse_manifest`) with the part configurations the loaders read from it
//! (`bundle::part_config` for `diffusion` / `model`, `vae` / `vae`, `video` / `backbone`); and as a
//! safetensors tensor file (`checkpoint::parse_tensors`, which candle's `load_buffer` reads),
//! checked against a manifest that states its true size and checksum so the header and tensor
//! parsing is reached, and against one that does not.
#![no_main]

use std::path::Path;

use egonav_model::ModelConfig;
use egonav_model::bundle::{ModelBundle, part_config};
use egonav_model::checkpoint::{self, Manifest};
use egonav_model::external::candle_core::Device;
use egonav_model::vae::VaeConfig;
use egonav_model::video::ConvBackboneConfig;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = ModelBundle::parse_manifest(data, Path::new("models/fuzz/model.json"));
    let mpath = Path::new("models/fuzz/diffusion/diffusion-00000001.json");
    if let Ok(m) = checkpoint::parse_manifest(data, mpath) {
        let _ = part_config::<ModelConfig>(&m, mpath, "diffusion", "model");
        let _ = part_config::<VaeConfig>(&m, mpath, "vae", "vae");
        let _ = part_config::<ConvBackboneConfig>(&m, mpath, "video", "backbone");
    }
    let tpath = Path::new("models/fuzz/diffusion/diffusion-00000001.safetensors");
    let mut manifest = Manifest {
        version: 1,
        kind: "diffusion".into(),
        step: 1,
        tensor_bytes: data.len() as u64,
        tensor_fnv1a: format!("{:016x}", egonav_core::hash::fnv1a(data)),
        config: serde_json::Value::Null,
    };
    if let Ok(tensors) = checkpoint::parse_tensors(&manifest, data, tpath, &Device::Cpu) {
        for t in tensors.values() {
            let _ = t.elem_count();
        }
    }
    manifest.tensor_fnv1a = "0000000000000000".into();
    let _ = checkpoint::parse_tensors(&manifest, data, tpath, &Device::Cpu);
});
