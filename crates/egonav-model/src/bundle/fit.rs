//! Whether frozen encoders fit a diffusion model: the VAE's latent grid and the backbone's token
//! width against the adapters.

use crate::model::ModelConfig;
use crate::vae::VaeConfig;

/// Checks the VAE's latent grid against the VM adapter. `Err` says what differs.
pub(super) fn check_vae(cfg: &ModelConfig, vae: Option<&VaeConfig>) -> Result<(), String> {
    match (&cfg.vm_adapter, vae) {
        (Some(a), Some(v)) => {
            let (c, h, w) = v.latent_shape();
            if (a.rows, a.cols, a.in_dim) != (h, w, c) {
                return Err(format!(
                    "the VAE's latent grid is {h}×{w}×{c}, the VM adapter expects {}×{}×{}",
                    a.rows, a.cols, a.in_dim
                ));
            }
            Ok(())
        }
        (Some(_), None) => Err("the model has a VM adapter but no VAE is given".into()),
        (None, _) => Ok(()),
    }
}

/// Checks a backbone's token width against the video adapter. `Err` says what differs.
pub(super) fn check_video(cfg: &ModelConfig, token_dim: Option<usize>) -> Result<(), String> {
    match (&cfg.video_adapter, token_dim) {
        (Some(a), Some(d)) if a.in_dim != d => {
            Err(format!("the video backbone's tokens are {d}-d, the video adapter expects {}", a.in_dim))
        }
        (Some(_), None) => Err("the model has a video adapter but no video backbone is given".into()),
        _ => Ok(()),
    }
}

/// Checks that frozen encoders fit a diffusion configuration: the VAE's latent grid against the
/// VM adapter, the backbone's token width (`video_tokens`: 384 for DINOv3 ViT-S/16, `out_dim`
/// for the conv backbone) against the video adapter's `in_dim`. `Err` says what differs.
pub fn check_encoders(
    cfg: &ModelConfig,
    vae: Option<&VaeConfig>,
    video_tokens: Option<usize>,
) -> Result<(), String> {
    check_vae(cfg, vae)?;
    check_video(cfg, video_tokens)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::video::ConvBackboneConfig;
    use crate::vit::DinoConfig;

    #[test]
    fn encoders_must_fit_the_adapters() {
        let cfg = ModelConfig::bench();
        let conv = ConvBackboneConfig::bench().out_dim;
        // The bench preset's video adapter takes the bench conv backbone's tokens.
        check_encoders(&cfg, Some(&VaeConfig::bench()), Some(conv)).unwrap();
        assert!(check_encoders(&cfg, Some(&VaeConfig::bench()), Some(32)).unwrap_err().contains("32"));
        let tall = VaeConfig { crop_rows: 180, ..VaeConfig::bench() };
        assert!(check_encoders(&cfg, Some(&tall), Some(conv)).is_err());
        assert!(check_encoders(&cfg.clone().trajectory_only(), None, None).is_ok());
        // The paper preset's takes DINOv3 ViT-S/16's, and not the conv backbone's.
        let dino = DinoConfig::vit_small_patch16().hidden_size;
        check_encoders(&ModelConfig::paper(), Some(&VaeConfig::bench()), Some(dino)).unwrap();
        let e = check_encoders(&ModelConfig::paper(), Some(&VaeConfig::bench()), Some(conv)).unwrap_err();
        assert!(e.contains("64-d") && e.contains("384"), "{e}");
    }
}
