//! Automatic framing of the person: a first network pass on the padded whole photo
//! locates the body from the predicted map's x, y extent; a second pass runs on a
//! square crop re-centred on that body. The network is one closure that returns a
//! prediction with its body extent, so this is testable without weights.

use image::RgbImage;

use densebody_photo::{crop_resize, CropBox};

/// Margin added on every side of the body box, as a fraction of its longer side
/// (DenseBody crops: the body fills ~80 % of the crop).
pub const DEFAULT_MARGIN: f64 = 0.12;

/// A box in the map frame (x, y in [-1, 1] over the crop, y down).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormBox {
    pub x0: f64,
    pub y0: f64,
    pub x1: f64,
    pub y1: f64,
}

/// Why framing failed.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    #[error("no person found in {path}: the predicted body covers {extent:.3} of the crop")]
    NoPerson { path: String, extent: f64 },
    #[error("the network's prediction for {path} is not usable: {reason}")]
    BadPrediction { path: String, reason: String },
    #[error(transparent)]
    Predict(Box<dyn std::error::Error + Send + Sync>),
}

/// The result of framing: the crop used for the final prediction and that prediction.
#[derive(Debug, Clone)]
pub struct Framed<M> {
    /// Crop of the final pass, photo pixels.
    pub crop: CropBox,
    /// The network input of the final pass.
    pub crop_rgb: RgbImage,
    /// The prediction of the final pass.
    pub map: M,
    /// Crop of the first (locating) pass; None when a box was given.
    pub first_pass: Option<CropBox>,
}

/// Smallest body extent (fraction of the crop side) still taken for a person.
const MIN_EXTENT: f64 = 0.03;

/// Robust x, y extent of map-frame points: the 1st to 99th percentile per axis, so a
/// few stray pixels do not blow up the box. None if fewer than 16 finite points.
pub fn xy_extent(points: impl Iterator<Item = [f32; 2]>) -> Option<NormBox> {
    let (mut xs, mut ys): (Vec<f64>, Vec<f64>) = points
        .filter(|p| p[0].is_finite() && p[1].is_finite())
        .map(|p| (f64::from(p[0]), f64::from(p[1])))
        .unzip();
    if xs.len() < 16 {
        return None;
    }
    xs.sort_by(f64::total_cmp);
    ys.sort_by(f64::total_cmp);
    let q = |v: &[f64], f: f64| v[((v.len() - 1) as f64 * f).round() as usize];
    Some(NormBox {
        x0: q(&xs, 0.01),
        y0: q(&ys, 0.01),
        x1: q(&xs, 0.99),
        y1: q(&ys, 0.99),
    })
}

/// Runs `predict` on `crop` of `img`: the crop, the map and its body extent.
fn pass<M, E>(
    img: &RgbImage,
    crop: CropBox,
    res: u32,
    name: &str,
    predict: &mut impl FnMut(&RgbImage) -> Result<(M, Option<NormBox>), E>,
) -> Result<(RgbImage, M, NormBox), FrameError>
where
    E: Into<Box<dyn std::error::Error + Send + Sync>>,
{
    let rgb = crop_resize(img, &crop, res);
    let (map, extent) = predict(&rgb).map_err(|e| FrameError::Predict(e.into()))?;
    let Some(b) = extent else {
        return Err(FrameError::BadPrediction {
            path: name.to_string(),
            reason: "no finite body points in the predicted map".into(),
        });
    };
    let size = ((b.x1 - b.x0).max(b.y1 - b.y0)) / 2.0;
    if size.is_nan() || size < MIN_EXTENT {
        return Err(FrameError::NoPerson {
            path: name.to_string(),
            extent: size.max(0.0),
        });
    }
    Ok((rgb, map, b))
}

/// Frames the person automatically (two passes, see the module doc).
pub fn auto_frame<M, E>(
    img: &RgbImage,
    res: u32,
    margin: f64,
    name: &str,
    mut predict: impl FnMut(&RgbImage) -> Result<(M, Option<NormBox>), E>,
) -> Result<Framed<M>, FrameError>
where
    E: Into<Box<dyn std::error::Error + Send + Sync>>,
{
    let (w, h) = img.dimensions();
    let first = CropBox::padded_whole(w, h);
    let (_, _, b) = pass(img, first, res, name, &mut predict)?;
    let (x0, y0) = first.norm_to_image(b.x0, b.y0);
    let (x1, y1) = first.norm_to_image(b.x1, b.y1);
    let crop = CropBox::around(x0, y0, x1 - x0, y1 - y0, margin);
    let (crop_rgb, map, _) = pass(img, crop, res, name, &mut predict)?;
    Ok(Framed {
        crop,
        crop_rgb,
        map,
        first_pass: Some(first),
    })
}

/// Frames the person from a user-given box (one pass).
pub fn frame_with_box<M, E>(
    img: &RgbImage,
    bbox: crate::PersonBox,
    res: u32,
    margin: f64,
    name: &str,
    mut predict: impl FnMut(&RgbImage) -> Result<(M, Option<NormBox>), E>,
) -> Result<Framed<M>, FrameError>
where
    E: Into<Box<dyn std::error::Error + Send + Sync>>,
{
    let crop = bbox.crop(margin);
    let (crop_rgb, map, _) = pass(img, crop, res, name, &mut predict)?;
    Ok(Framed {
        crop,
        crop_rgb,
        map,
        first_pass: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;

    /// A fake network: finds the bright pixels of the crop and returns their map-frame
    /// positions, like a perfect net would return the body's x, y.
    fn bright_points(crop: &RgbImage) -> Result<Pred, std::io::Error> {
        Ok(with_extent(bright(crop)))
    }

    type Pred = (Vec<[f32; 2]>, Option<NormBox>);

    fn with_extent(points: Vec<[f32; 2]>) -> Pred {
        let e = extent_of(&points);
        (points, e)
    }

    fn bright(crop: &RgbImage) -> Vec<[f32; 2]> {
        let res = f64::from(crop.width());
        crop.enumerate_pixels()
            .filter(|(_, _, p)| p.0[0] > 200)
            .map(|(x, y, _)| {
                [
                    ((f64::from(x) + 0.5) / res * 2.0 - 1.0) as f32,
                    ((f64::from(y) + 0.5) / res * 2.0 - 1.0) as f32,
                ]
            })
            .collect()
    }

    fn extent_of(points: &[[f32; 2]]) -> Option<NormBox> {
        xy_extent(points.iter().copied())
    }

    fn photo_with_person(w: u32, h: u32, bx: u32, by: u32, bw: u32, bh: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            if x >= bx && x < bx + bw && y >= by && y < by + bh {
                Rgb([255, 255, 255])
            } else {
                Rgb([20, 20, 20])
            }
        })
    }

    #[test]
    fn second_pass_is_centred_on_the_person() {
        // A small person off-centre in a wide photo.
        let img = photo_with_person(1600, 900, 1100, 200, 120, 400);
        let f = auto_frame(&img, 128, DEFAULT_MARGIN, "p.jpg", bright_points).unwrap();
        let (cx, cy) = (f.crop.x + f.crop.w / 2.0, f.crop.y + f.crop.h / 2.0);
        assert!((cx - 1160.0).abs() < 8.0, "centre x {cx}");
        assert!((cy - 400.0).abs() < 8.0, "centre y {cy}");
        // The body (400 px tall) fills the crop but for the margin.
        let expect = 400.0 * (1.0 + 2.0 * DEFAULT_MARGIN);
        assert!((f.crop.w - expect).abs() < 16.0, "side {}", f.crop.w);
        assert_eq!(f.first_pass, Some(CropBox::padded_whole(1600, 900)));
        // The final prediction sees the person over ~1/(1+2m) of the crop height.
        let b = extent_of(&f.map).unwrap();
        assert!((b.y1 - b.y0 - 2.0 / (1.0 + 2.0 * DEFAULT_MARGIN)).abs() < 0.05);
    }

    #[test]
    fn empty_photo_is_no_person() {
        let img = RgbImage::from_pixel(300, 200, Rgb([20, 20, 20]));
        let tiny = |_: &RgbImage| Ok::<_, std::io::Error>(with_extent(vec![[0.1f32, 0.1]; 20]));
        let e = auto_frame(&img, 64, DEFAULT_MARGIN, "empty.png", tiny).unwrap_err();
        assert!(matches!(e, FrameError::NoPerson { .. }), "{e}");
        assert!(e.to_string().contains("empty.png"));
        let e = auto_frame(&img, 64, DEFAULT_MARGIN, "empty.png", bright_points).unwrap_err();
        assert!(matches!(e, FrameError::BadPrediction { .. }), "{e}");
    }

    #[test]
    fn nan_points_are_ignored_and_all_nan_is_an_error() {
        let nan = |_: &RgbImage| Ok::<_, std::io::Error>(with_extent(vec![[f32::NAN, 0.0]; 100]));
        let img = RgbImage::new(10, 10);
        let e = auto_frame(&img, 16, DEFAULT_MARGIN, "n.png", nan).unwrap_err();
        assert!(e.to_string().contains("no finite body points"), "{e}");
    }

    #[test]
    fn user_box_skips_the_first_pass() {
        let img = photo_with_person(800, 600, 100, 100, 50, 200);
        let mut calls = 0;
        let f = frame_with_box(
            &img,
            crate::PersonBox::new(100.0, 100.0, 50.0, 200.0),
            64,
            0.0,
            "b.png",
            |c: &RgbImage| {
                calls += 1;
                bright_points(c)
            },
        )
        .unwrap();
        assert_eq!(calls, 1);
        assert_eq!(
            f.crop,
            CropBox {
                x: 25.0,
                y: 100.0,
                w: 200.0,
                h: 200.0
            }
        );
        assert!(f.first_pass.is_none());
    }

    #[test]
    fn predict_errors_pass_through() {
        let img = RgbImage::new(10, 10);
        let fail = |_: &RgbImage| Err::<Pred, _>(std::io::Error::other("weights broken"));
        let e = auto_frame(&img, 16, DEFAULT_MARGIN, "x", fail).unwrap_err();
        assert_eq!(e.to_string(), "weights broken");
    }
}
