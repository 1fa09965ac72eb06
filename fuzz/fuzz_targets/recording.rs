//! The recording reader (egonav-recording): the input as `manifest.json` (`Manifest::parse` and
//! the info it yields), as `poses.csv` and `frames.csv` (`parse_pose_table`, `parse_frame_table`,
//! what `RecordingReader::open` reads, finished and unfinished), and, when it starts with the PNG
//! signature, as each of a frame's three images (`decode_frame`, what `RecordingReader::frame`
//! decodes) beside two valid ones, for a 16 × 12 camera.
#![no_main]

use std::io::Cursor;
use std::path::Path;
use std::sync::OnceLock;

use egonav_core::PinholeIntrinsics;
use egonav_recording::{Manifest, decode_frame, parse_frame_table, parse_pose_table};
use libfuzzer_sys::fuzz_target;

const PNG_SIGNATURE: &[u8] = b"\x89PNG\r\n\x1a\n";
const W: u32 = 16;
const H: u32 = 12;

fn png(img: image::DynamicImage) -> Vec<u8> {
    let mut out = Vec::new();
    img.write_to(&mut Cursor::new(&mut out), image::ImageFormat::Png).expect("encode png");
    out
}

/// Valid RGB, depth and semantic images of the camera.
fn good() -> &'static [Vec<u8>; 3] {
    static GOOD: OnceLock<[Vec<u8>; 3]> = OnceLock::new();
    GOOD.get_or_init(|| {
        let rgb = image::RgbImage::from_fn(W, H, |x, y| image::Rgb([x as u8 * 9, y as u8 * 20, 100]));
        let depth = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(W, H, |x, y| {
            image::Luma([(x * 100 + y * 7) as u16])
        });
        let semantic = image::GrayImage::from_fn(W, H, |x, y| image::Luma([((x + y) % 8) as u8]));
        [
            png(image::DynamicImage::ImageRgb8(rgb)),
            png(image::DynamicImage::ImageLuma16(depth)),
            png(image::DynamicImage::ImageLuma8(semantic)),
        ]
    })
}

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let path = Path::new("walk/manifest.json");
        if let Ok(m) = Manifest::parse(text, path) {
            let _ = m.info(path);
        }
    }
    for unfinished in [false, true] {
        let _ = parse_pose_table(data, Path::new("walk/poses.csv"), unfinished);
        let _ = parse_frame_table(data, Path::new("walk/frames.csv"), unfinished);
    }
    if data.starts_with(PNG_SIGNATURE) {
        let k = PinholeIntrinsics::d455(W, H);
        let g = good();
        let names = [
            Path::new("walk/rgb/000000.png"),
            Path::new("walk/depth/000000.png"),
            Path::new("walk/semantic/000000.png"),
        ];
        for slot in 0..3 {
            let mut images: [(&[u8], &Path); 3] = [(&g[0], names[0]), (&g[1], names[1]), (&g[2], names[2])];
            images[slot].0 = data;
            let _ = decode_frame(0.0, &k, images);
        }
    }
});
