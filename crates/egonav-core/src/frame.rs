//! One aligned RGB + depth + semantic image, as the stack consumes it.

use crate::camera::PinholeIntrinsics;
use crate::semantic::SemanticClass;
use crate::{CoreError, Result};

/// Height of the image the video branch sees: the latest frame resized to
/// `VIDEO_FRAME_HEIGHT × VIDEO_FRAME_WIDTH` (240 × 432). Declared once here.
pub const VIDEO_FRAME_HEIGHT: usize = 240;
/// Width of the image the video branch sees (see [`VIDEO_FRAME_HEIGHT`]).
pub const VIDEO_FRAME_WIDTH: usize = 432;

/// An aligned RGB, depth and semantic frame from one camera at one instant.
///
/// All three images share the intrinsics and are stored row-major (`v * width + u`). Depth is the
/// optical z in metres, `0.0` where the sensor has no return. Semantic values are class indices
/// (< 8). The constructor checks sizes and values once, so consumers may index freely.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbdFrame {
    stamp: f64,
    intrinsics: PinholeIntrinsics,
    rgb: Vec<[u8; 3]>,
    depth: Vec<f32>,
    semantic: Vec<u8>,
}

impl RgbdFrame {
    /// Builds a frame, checking that every buffer has `width * height` entries, that depths are
    /// finite and non-negative and that semantic values are class indices.
    pub fn new(
        stamp: f64,
        intrinsics: PinholeIntrinsics,
        rgb: Vec<[u8; 3]>,
        depth: Vec<f32>,
        semantic: Vec<u8>,
    ) -> Result<Self> {
        intrinsics.validate()?;
        if !stamp.is_finite() {
            return Err(CoreError::InvalidValue { what: "frame time stamp", value: stamp.to_string() });
        }
        let n = intrinsics.pixel_count();
        for (what, actual) in [("rgb", rgb.len()), ("depth", depth.len()), ("semantic", semantic.len())] {
            if actual != n {
                return Err(CoreError::BufferSize {
                    what,
                    width: intrinsics.width,
                    height: intrinsics.height,
                    expected: n,
                    actual,
                });
            }
        }
        if let Some((i, d)) = depth.iter().enumerate().find(|(_, d)| !(d.is_finite() && **d >= 0.0)) {
            return Err(CoreError::InvalidValue { what: "depth", value: format!("{d} at pixel {i}") });
        }
        if let Some((i, c)) =
            semantic.iter().enumerate().find(|(_, c)| usize::from(**c) >= SemanticClass::COUNT)
        {
            return Err(CoreError::InvalidValue {
                what: "semantic class index",
                value: format!("{c} at pixel {i}"),
            });
        }
        Ok(Self { stamp, intrinsics, rgb, depth, semantic })
    }

    /// Capture time, seconds.
    pub fn stamp(&self) -> f64 {
        self.stamp
    }

    /// The camera model shared by the three images.
    pub fn intrinsics(&self) -> &PinholeIntrinsics {
        &self.intrinsics
    }

    /// Colour, row-major.
    pub fn rgb(&self) -> &[[u8; 3]] {
        &self.rgb
    }

    /// Optical z-depth in metres, `0.0` = no return; row-major.
    pub fn depth(&self) -> &[f32] {
        &self.depth
    }

    /// Semantic class indices, row-major.
    pub fn semantic(&self) -> &[u8] {
        &self.semantic
    }

    /// Replaces the depth image (same size, same validity rules), for example after cleaning.
    pub fn with_depth(mut self, depth: Vec<f32>) -> Result<Self> {
        let Self { stamp, intrinsics, rgb, semantic, .. } = self;
        self = Self::new(stamp, intrinsics, rgb, depth, semantic)?;
        Ok(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checks_sizes_and_values() {
        let k = PinholeIntrinsics::from_hfov(4, 2, 1.5).unwrap();
        let ok = RgbdFrame::new(0.0, k, vec![[0; 3]; 8], vec![1.0; 8], vec![3; 8]);
        assert!(ok.is_ok());
        let short = RgbdFrame::new(0.0, k, vec![[0; 3]; 7], vec![1.0; 8], vec![3; 8]);
        assert!(matches!(short, Err(CoreError::BufferSize { what: "rgb", actual: 7, .. })));
        let bad_class = RgbdFrame::new(0.0, k, vec![[0; 3]; 8], vec![1.0; 8], vec![9; 8]);
        assert!(bad_class.unwrap_err().to_string().contains("9 at pixel 0"));
        let nan = RgbdFrame::new(0.0, k, vec![[0; 3]; 8], vec![f32::NAN; 8], vec![0; 8]);
        assert!(nan.is_err());
    }
}
