//! The learned part of the EgoNav stack ("Learning Humanoid Navigation from Human Data"), on
//! candle: the VM encoder (a spatial VAE to an 8×20×8 latent), the video branch (a backbone giving
//! a 15×27 token grid — DINOv3 ViT-S/16 or a small conv net — and the axial attention adapter),
//! the conditional 1D diffusion UNet over 100 future steps × 9 channels, the linear β schedule
//! with the DDPM / DDIM / hybrid samplers, and training with checkpoints.
//!
//! Layout: one file per network (`unet1d`, `vae`, `vit`, `video`, `adapter`), the shared
//! channels-last layers and fused CPU kernels in `nn`, seeded parameter creation in `init`.
//! Sampler state (the noise stream) lives in [`sampler::SamplerState`], apart from the weights.
//!
//! Invariant: this is the only egonav crate that sees candle; it does no printing and reads no
//! environment. Every random draw comes from a seeded ChaCha stream.

// One audited call into the `gemm` crate's raw-pointer entry point (`nn::conv1d::gemm_rows`);
// nothing else.
#![deny(unsafe_code)]

pub mod adapter;
pub mod bundle;
pub mod checkpoint;
pub mod init;
pub mod measure;
pub mod model;
pub mod nn;
pub mod pedestrians;
pub mod sampler;
pub mod schedule;
pub mod toy;
pub mod train;
pub mod train_loop;
pub mod unet1d;
pub mod vae;
pub mod video;
pub mod vit;

pub use self::bundle::{
    BundleError, BundleManifest, ConditionInputs, ModelBundle, SampleOptions, SamplerDefaults,
};
pub use self::model::{Conditions, ModelConfig, TrajectoryModel};
pub use self::sampler::{HybridConfig, HybridSampler, SamplerState};

#[cfg(test)]
pub(crate) mod testing {
    /// Tests compare tensors by their largest absolute value.
    pub(crate) trait MaxAbs {
        fn max_abs(&self) -> f32;
    }

    impl MaxAbs for candle_core::Tensor {
        fn max_abs(&self) -> f32 {
            self.abs()
                .and_then(|t| t.flatten_all())
                .and_then(|t| t.max(0))
                .and_then(|t| t.to_scalar::<f32>())
                .expect("an f32 tensor")
        }
    }
}

/// Third-party crates whose types appear in this crate's API.
pub mod external {
    pub use candle_core;
    pub use candle_nn;
    pub use safetensors;
}
