//! Frames as images for looking at: RGB as is, depth colour-mapped, semantics in the class colours (`SemanticClass::color`).

use egonav_core::{RgbdFrame, SemanticClass};
use image::RgbImage;

/// The RGB image.
pub fn rgb_image(frame: &RgbdFrame) -> RgbImage {
    let k = frame.intrinsics();
    RgbImage::from_fn(k.width, k.height, |u, v| image::Rgb(frame.rgb()[(v * k.width + u) as usize]))
}

/// Depth colour-mapped from near (yellow) to `max_range` (dark blue); no return is black.
pub fn depth_image(frame: &RgbdFrame, max_range: f32) -> RgbImage {
    let k = frame.intrinsics();
    RgbImage::from_fn(k.width, k.height, |u, v| {
        let d = frame.depth()[(v * k.width + u) as usize];
        if d <= 0.0 {
            return image::Rgb([0, 0, 0]);
        }
        let t = (d / max_range).clamp(0.0, 1.0);
        // A short viridis-like ramp.
        let stops: [[f32; 3]; 5] = [
            [253.0, 231.0, 37.0],
            [94.0, 201.0, 98.0],
            [33.0, 145.0, 140.0],
            [59.0, 82.0, 139.0],
            [68.0, 1.0, 84.0],
        ];
        let x = t * 4.0;
        let i = (x.floor() as usize).min(3);
        let f = x - i as f32;
        let c = [0, 1, 2].map(|k| (stops[i][k] * (1.0 - f) + stops[i + 1][k] * f) as u8);
        image::Rgb(c)
    })
}

/// Semantic classes in their colours (`SemanticClass::color`).
pub fn semantic_image(frame: &RgbdFrame) -> RgbImage {
    let k = frame.intrinsics();
    RgbImage::from_fn(k.width, k.height, |u, v| {
        let c = frame.semantic()[(v * k.width + u) as usize];
        image::Rgb(SemanticClass::from_index(c).unwrap_or(SemanticClass::Unlabeled).color())
    })
}

/// RGB, depth and semantic side by side, with a 4-pixel white gap.
pub fn triple_image(frame: &RgbdFrame, max_range: f32) -> RgbImage {
    let parts = [rgb_image(frame), depth_image(frame, max_range), semantic_image(frame)];
    let (w, h) = (frame.intrinsics().width, frame.intrinsics().height);
    let mut out = RgbImage::from_pixel(3 * w + 8, h, image::Rgb([255, 255, 255]));
    for (k, img) in parts.iter().enumerate() {
        for (u, v, p) in img.enumerate_pixels() {
            out.put_pixel(k as u32 * (w + 4) + u, v, *p);
        }
    }
    out
}
