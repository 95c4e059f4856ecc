//! Photo-like degradations: colour jitter, blur, sensor noise, JPEG re-encoding.

use crate::error::SynthError;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// What was applied to one sample (recorded in its metadata).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Degradations {
    pub brightness: f32,
    pub contrast: f32,
    pub saturation: f32,
    pub blur_passes: u32,
    pub noise_sigma: f32,
    /// JPEG quality of the re-encode, 0 if none.
    pub jpeg_quality: u8,
}

impl Degradations {
    pub fn sample(rng: &mut impl Rng) -> Self {
        Degradations {
            brightness: rng.random_range(-0.12f32..0.12),
            contrast: rng.random_range(0.75f32..1.25),
            saturation: rng.random_range(0.6f32..1.3),
            blur_passes: if rng.random::<f32>() < 0.3 {
                rng.random_range(1..3)
            } else {
                0
            },
            noise_sigma: if rng.random::<f32>() < 0.5 {
                rng.random_range(0.005f32..0.03)
            } else {
                0.0
            },
            jpeg_quality: if rng.random::<f32>() < 0.25 {
                rng.random_range(30..92)
            } else {
                0
            },
        }
    }

    /// No change at all.
    pub fn none() -> Self {
        Degradations {
            contrast: 1.0,
            saturation: 1.0,
            ..Default::default()
        }
    }
}

/// Separable [1 2 1] / 4 blur, clamped borders.
fn blur121(rgb: &mut [f32], w: usize, h: usize, tmp: &mut Vec<f32>) {
    if w < 2 || h < 2 {
        return;
    }
    tmp.clear();
    tmp.resize(rgb.len(), 0.0);
    let row = w * 3;
    for (src, dst) in rgb.chunks_exact(row).zip(tmp.chunks_exact_mut(row)) {
        for k in 0..3 {
            dst[k] = 0.75 * src[k] + 0.25 * src[3 + k];
            dst[row - 3 + k] = 0.75 * src[row - 3 + k] + 0.25 * src[row - 6 + k];
        }
        for i in 3..row - 3 {
            dst[i] = 0.25 * (src[i - 3] + src[i + 3]) + 0.5 * src[i];
        }
    }
    for y in 0..h {
        let (u, d) = (y.saturating_sub(1), (y + 1).min(h - 1));
        let (ru, rc, rd) = (
            &tmp[u * row..(u + 1) * row],
            &tmp[y * row..(y + 1) * row],
            &tmp[d * row..(d + 1) * row],
        );
        for (i, o) in rgb[y * row..(y + 1) * row].iter_mut().enumerate() {
            *o = 0.25 * (ru[i] + rd[i]) + 0.5 * rc[i];
        }
    }
}

/// Applies jitter, blur and noise to a float image and quantises it into `out`.
pub fn apply_float(
    rgb: &mut [f32],
    w: usize,
    h: usize,
    d: &Degradations,
    noise_seed: u64,
    tmp: &mut Vec<f32>,
    out: &mut Vec<u8>,
) {
    for _ in 0..d.blur_passes {
        blur121(rgb, w, h, tmp);
    }
    // xorshift64* for noise: cheap, deterministic per sample.
    let mut s = noise_seed | 1;
    let mut next = move || {
        s ^= s >> 12;
        s ^= s << 25;
        s ^= s >> 27;
        ((s.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 40) as f32) * (1.0 / 16_777_216.0)
    };
    out.clear();
    out.resize(rgb.len(), 0);
    // v = ((luma + (c - luma) * sat) - 0.5) * contrast + 0.5 + brightness, in 0..255.
    let (sat, con) = (d.saturation, d.contrast * 255.0);
    let offset = (0.5 + d.brightness - 0.5 * d.contrast) * 255.0 + 0.5;
    let noisy = d.noise_sigma > 0.0;
    let amp = d.noise_sigma * 2.45 * 255.0;
    for (px, o) in rgb.chunks_exact(3).zip(out.chunks_exact_mut(3)) {
        let luma = 0.299 * px[0] + 0.587 * px[1] + 0.114 * px[2];
        // A triangular-distributed sample (sum of two uniforms) approximates Gaussian noise.
        let noise = if noisy {
            (next() + next() - 1.0) * amp
        } else {
            0.0
        };
        for k in 0..3 {
            let v = (luma + (px[k] - luma) * sat) * con + offset + noise;
            o[k] = v.clamp(0.0, 255.0) as u8;
        }
    }
}

/// Re-encodes an RGB image as JPEG at `quality` and decodes it back (block artefacts).
pub fn jpeg_roundtrip(rgb: &mut [u8], w: usize, h: usize, quality: u8) -> Result<(), SynthError> {
    let mut buf = Vec::with_capacity(rgb.len() / 4);
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, quality)
        .encode(rgb, w as u32, h as u32, image::ExtendedColorType::Rgb8)
        .map_err(|e| SynthError::Config(format!("JPEG encode failed: {e}")))?;
    let img = image::load_from_memory_with_format(&buf, image::ImageFormat::Jpeg)
        .map_err(|e| SynthError::Config(format!("JPEG decode failed: {e}")))?
        .into_rgb8();
    if img.as_raw().len() != rgb.len() {
        return Err(SynthError::Config(
            "JPEG round trip changed the image size".into(),
        ));
    }
    rgb.copy_from_slice(img.as_raw());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identity_when_nothing_applied_and_jpeg_changes_pixels() {
        let (w, h) = (16, 16);
        let mut rgb: Vec<f32> = (0..w * h * 3)
            .map(|i| ((i * 37) % 255) as f32 / 255.0)
            .collect();
        let orig: Vec<u8> = rgb.iter().map(|v| (v * 255.0 + 0.5) as u8).collect();
        let (mut tmp, mut out) = (Vec::new(), Vec::new());
        apply_float(&mut rgb, w, h, &Degradations::none(), 1, &mut tmp, &mut out);
        assert_eq!(out, orig);
        let mut j = out.clone();
        jpeg_roundtrip(&mut j, w, h, 30).unwrap();
        assert_ne!(j, out);
        let d = Degradations {
            blur_passes: 1,
            ..Degradations::none()
        };
        apply_float(&mut rgb, w, h, &d, 1, &mut tmp, &mut out);
        assert_ne!(out, orig);
    }
}
