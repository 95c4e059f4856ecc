//! Photos in: bounded decoding of JPEG/PNG, EXIF orientation, conversion to RGB8,
//! and the square network crop with its exact mapping back to photo pixels.
//!
//! Limits are checked from the header before any pixel is decoded, so a
//! decompression bomb costs a few hundred bytes of reading, not gigabytes.

#![forbid(unsafe_code)]

use std::io::Cursor;
use std::path::{Path, PathBuf};

use image::{DynamicImage, ImageDecoder, ImageFormat, ImageReader, Limits, Rgb, RgbImage};

pub use densebody_uvmap::CropBox;

/// Bounds on what a photo may cost (documented in docs/cli.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PhotoLimits {
    /// Largest accepted file, bytes.
    pub max_file_bytes: u64,
    /// Smallest accepted width or height, pixels (below it no person can be seen;
    /// the network would only enlarge noise).
    pub min_side: u32,
    /// Largest accepted width or height, pixels.
    pub max_side: u32,
    /// Largest accepted width * height, pixels.
    pub max_pixels: u64,
    /// Cap on the decoder's allocations, bytes.
    pub max_alloc: u64,
}

impl Default for PhotoLimits {
    fn default() -> Self {
        PhotoLimits {
            max_file_bytes: 64 * 1024 * 1024,
            min_side: 16,
            max_side: 12_000,
            max_pixels: 64_000_000,
            max_alloc: 1024 * 1024 * 1024,
        }
    }
}

/// Why a photo could not be used. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum PhotoError {
    #[error("cannot read photo {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("photo {path} is empty (0 bytes)")]
    Empty { path: PathBuf },
    #[error("photo {path} is {bytes} bytes, over the limit of {limit} bytes")]
    FileTooLarge {
        path: PathBuf,
        bytes: u64,
        limit: u64,
    },
    #[error("{path} is not a JPEG or PNG image (unrecognised content)")]
    NotAnImage { path: PathBuf },
    #[error("{path} is a {format} image; only JPEG and PNG are supported")]
    UnsupportedFormat { path: PathBuf, format: String },
    #[error("photo {path} is {width}x{height} pixels, over the limit of {max_side} per side and {max_pixels} pixels in all")]
    TooManyPixels {
        path: PathBuf,
        width: u32,
        height: u32,
        max_side: u32,
        max_pixels: u64,
    },
    #[error("photo {path} has zero width or height")]
    ZeroSize { path: PathBuf },
    #[error("photo {path} is {width}x{height} pixels, too small to show a person (at least {min_side} pixels per side)")]
    TooSmall {
        path: PathBuf,
        width: u32,
        height: u32,
        min_side: u32,
    },
    #[error("photo {path} is corrupt or truncated: {source}")]
    Decode {
        path: PathBuf,
        source: image::ImageError,
    },
    #[error(
        "photo {path} is corrupt or truncated: the JPEG data ends without an end-of-image marker"
    )]
    TruncatedJpeg { path: PathBuf },
}

/// A decoded photo, upright (EXIF orientation applied), RGB8.
#[derive(Debug, Clone)]
pub struct Photo {
    pub path: PathBuf,
    pub rgb: RgbImage,
    /// Whether EXIF orientation changed the stored pixel order.
    pub reoriented: bool,
}

/// Reads and decodes a photo file within `limits`.
pub fn load_photo(path: &Path, limits: &PhotoLimits) -> Result<Photo, PhotoError> {
    let io_err = |source| PhotoError::Io {
        path: path.to_path_buf(),
        source,
    };
    let meta = std::fs::metadata(path).map_err(io_err)?;
    if meta.is_dir() {
        return Err(io_err(std::io::Error::other("it is a directory")));
    }
    if meta.len() > limits.max_file_bytes {
        return Err(PhotoError::FileTooLarge {
            path: path.to_path_buf(),
            bytes: meta.len(),
            limit: limits.max_file_bytes,
        });
    }
    let bytes = std::fs::read(path).map_err(io_err)?;
    let (rgb, reoriented) = decode_photo_bytes(&bytes, path, limits)?;
    Ok(Photo {
        path: path.to_path_buf(),
        rgb,
        reoriented,
    })
}

/// Decodes photo bytes (the fuzzed entry point). Returns the upright RGB8 image and
/// whether EXIF orientation was applied. `path` is only used in messages.
pub fn decode_photo_bytes(
    bytes: &[u8],
    path: &Path,
    limits: &PhotoLimits,
) -> Result<(RgbImage, bool), PhotoError> {
    let p = || path.to_path_buf();
    if bytes.is_empty() {
        return Err(PhotoError::Empty { path: p() });
    }
    if bytes.len() as u64 > limits.max_file_bytes {
        return Err(PhotoError::FileTooLarge {
            path: p(),
            bytes: bytes.len() as u64,
            limit: limits.max_file_bytes,
        });
    }
    let reader = ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|source| PhotoError::Io { path: p(), source })?;
    match reader.format() {
        Some(ImageFormat::Jpeg | ImageFormat::Png) => {}
        Some(other) => {
            return Err(PhotoError::UnsupportedFormat {
                path: p(),
                format: format!("{other:?}"),
            })
        }
        None => return Err(PhotoError::NotAnImage { path: p() }),
    }
    if reader.format() == Some(ImageFormat::Jpeg) && !jpeg_has_end(bytes) {
        // The decoder pads a cut-off scan with grey and succeeds; a half photo
        // would give a wrong avatar, so a cut-off file is an error.
        return Err(PhotoError::TruncatedJpeg { path: p() });
    }
    // Header first: the dimensions are checked before the decoder allocates anything.
    let (width, height) = ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|source| PhotoError::Io { path: p(), source })?
        .into_dimensions()
        .map_err(|source| PhotoError::Decode { path: p(), source })?;
    check_dimensions(width, height, path, limits)?;
    let mut reader = reader;
    let mut lim = Limits::default();
    lim.max_image_width = Some(limits.max_side);
    lim.max_image_height = Some(limits.max_side);
    lim.max_alloc = Some(limits.max_alloc);
    reader.limits(lim);
    let decode_err = |source: image::ImageError| PhotoError::Decode { path: p(), source };
    let mut decoder = reader.into_decoder().map_err(decode_err)?;
    // A broken EXIF block must not sink an otherwise good photo: fall back to upright.
    let orientation = decoder
        .orientation()
        .unwrap_or(image::metadata::Orientation::NoTransforms);
    let mut img = DynamicImage::from_decoder(decoder).map_err(decode_err)?;
    let reoriented = orientation != image::metadata::Orientation::NoTransforms;
    img.apply_orientation(orientation);
    Ok((to_rgb8(img), reoriented))
}

/// Whether a JPEG has an end-of-image marker after its last start-of-scan. Inside
/// scan data 0xFF is always stuffed (FF 00) or a marker, so FF D9 there is real.
fn jpeg_has_end(bytes: &[u8]) -> bool {
    let Some(sos) = bytes.windows(2).rposition(|m| m == [0xff, 0xda]) else {
        return false;
    };
    bytes[sos..].windows(2).any(|m| m == [0xff, 0xd9])
}

fn check_dimensions(
    width: u32,
    height: u32,
    path: &Path,
    limits: &PhotoLimits,
) -> Result<(), PhotoError> {
    if width == 0 || height == 0 {
        return Err(PhotoError::ZeroSize {
            path: path.to_path_buf(),
        });
    }
    if width < limits.min_side || height < limits.min_side {
        return Err(PhotoError::TooSmall {
            path: path.to_path_buf(),
            width,
            height,
            min_side: limits.min_side,
        });
    }
    if width > limits.max_side
        || height > limits.max_side
        || u64::from(width) * u64::from(height) > limits.max_pixels
    {
        return Err(PhotoError::TooManyPixels {
            path: path.to_path_buf(),
            width,
            height,
            max_side: limits.max_side,
            max_pixels: limits.max_pixels,
        });
    }
    Ok(())
}

/// Any colour type to RGB8. Transparent parts are composited over white (photos with
/// cut-out backgrounds then look like studio shots, which is what the net saw most).
fn to_rgb8(img: DynamicImage) -> RgbImage {
    if !img.color().has_alpha() {
        return img.to_rgb8();
    }
    let rgba = img.to_rgba8();
    let (w, h) = rgba.dimensions();
    RgbImage::from_fn(w, h, |x, y| {
        let [r, g, b, a] = rgba.get_pixel(x, y).0;
        let a = u32::from(a);
        let mix = |c: u8| ((u32::from(c) * a + 255 * (255 - a) + 127) / 255) as u8;
        Rgb([mix(r), mix(g), mix(b)])
    })
}

/// Padding colour outside the photo: mid grey, neutral for the normalised input.
pub const PAD: Rgb<u8> = Rgb([128, 128, 128]);

/// Cuts `bx` out of `img` (padding outside it) and resizes it to `res` x `res`.
/// Down-scaling uses an anti-aliasing triangle filter, up-scaling is bilinear.
pub fn crop_resize(img: &RgbImage, bx: &CropBox, res: u32) -> RgbImage {
    let (w, h) = img.dimensions();
    let side = bx.w.round().max(1.0) as i64;
    let (x0, y0) = (bx.x.round() as i64, bx.y.round() as i64);
    // Only the part of the box that overlaps the photo is copied; a huge box around a
    // small photo is first reduced so memory stays bounded by the photo size.
    let scale = if side > 4 * i64::from(w.max(h)).max(i64::from(res)) {
        (side as f64 / f64::from(res)).floor().max(1.0) as i64
    } else {
        1
    };
    let cs = (side / scale).max(1) as u32;
    let mut cut = RgbImage::from_pixel(cs, cs, PAD);
    for cy in 0..cs {
        let iy = y0 + i64::from(cy) * scale + scale / 2;
        if iy < 0 || iy >= i64::from(h) {
            continue;
        }
        for cx in 0..cs {
            let ix = x0 + i64::from(cx) * scale + scale / 2;
            if ix >= 0 && ix < i64::from(w) {
                cut.put_pixel(cx, cy, *img.get_pixel(ix as u32, iy as u32));
            }
        }
    }
    if cs == res {
        return cut;
    }
    image::imageops::resize(&cut, res, res, image::imageops::FilterType::Triangle)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crop_resize_maps_pixels_where_crop_box_says() {
        // A photo with one bright pixel; after crop + resize it appears where to_crop puts it.
        let mut img = RgbImage::from_pixel(64, 48, Rgb([0, 0, 0]));
        img.put_pixel(40, 10, Rgb([255, 255, 255]));
        let b = CropBox::square(40.0, 20.0, 32.0); // x 24..56, y 4..36
        let out = crop_resize(&img, &b, 32);
        let (cx, cy) = b.to_crop(32, 40.5, 10.5);
        assert_eq!(
            out.get_pixel(cx.floor() as u32, cy.floor() as u32).0,
            [255, 255, 255]
        );
        // Outside the photo is padding.
        let b = CropBox::square(0.0, 0.0, 32.0);
        let out = crop_resize(&img, &b, 32);
        assert_eq!(*out.get_pixel(0, 0), PAD);
        assert_eq!(out.get_pixel(20, 20).0, [0, 0, 0]);
    }

    #[test]
    fn crop_resize_downscales_with_bounded_memory() {
        let img = RgbImage::from_pixel(10, 10, Rgb([200, 10, 10]));
        let b = CropBox::square(5.0, 5.0, 1.0e6);
        let out = crop_resize(&img, &b, 16);
        assert_eq!(out.dimensions(), (16, 16));
        assert_eq!(*out.get_pixel(0, 0), PAD);
    }

    #[test]
    fn alpha_composites_over_white() {
        let img = DynamicImage::ImageRgba8(image::RgbaImage::from_pixel(
            1,
            1,
            image::Rgba([0, 0, 0, 0]),
        ));
        assert_eq!(to_rgb8(img).get_pixel(0, 0).0, [255, 255, 255]);
        let img = DynamicImage::ImageRgba8(image::RgbaImage::from_pixel(
            1,
            1,
            image::Rgba([10, 20, 30, 255]),
        ));
        assert_eq!(to_rgb8(img).get_pixel(0, 0).0, [10, 20, 30]);
    }
}

#[cfg(test)]
mod decode_tests;
