//! Checks on the embedded Anny body model: re-sampling error, flip, masks, speed.

use densebody_body::BodyModel;
use densebody_uvmap::experiment::{measure, mirror_body, sample_bodies};
use densebody_uvmap::{
    layout_for, Layout, MaskOptions, UvMapper, DEFAULT_LAYOUT, DEFAULT_RESOLUTION,
};

fn model() -> BodyModel {
    densebody_body::default_model().expect("embedded body model loads")
}

fn dist(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn ground_truth_map_resamples_within_measured_error() {
    let m = model();
    let layout = layout_for(&m, DEFAULT_LAYOUT).unwrap();
    let bodies = sample_bodies(&m, 4, 11, 0.3).unwrap();
    let row = measure(&m, &layout, DEFAULT_RESOLUTION, &bodies).unwrap();
    eprintln!("{row:?}");
    // docs/uvmap.md: the chosen layout and resolution measure <= 1 mm mean.
    assert!(row.mean_mm <= 1.0, "mean {} mm", row.mean_mm);
    assert!(row.max_mm <= 25.0, "max {} mm", row.max_mm);
}

#[test]
fn flip_of_a_body_resamples_to_the_mirrored_body() {
    let m = model();
    let mapper = UvMapper::for_model(&m, DEFAULT_RESOLUTION).unwrap();
    let flip = mapper.flip.as_ref().expect("Anny has a mirror table");
    let share = flip.mirrored_faces as f64 / mapper.raster.support.len() as f64;
    eprintln!(
        "mirror faces found for {:.2} % of support texels",
        share * 100.0
    );
    let verts = &sample_bodies(&m, 1, 3, 0.3).unwrap()[0];
    let mirror = m.mirror.as_ref().unwrap();
    let mirrored = mirror_body(verts, mirror);
    let map = mapper.render(verts).unwrap();
    let flipped = mapper.flip_map(&map).unwrap();
    let back = mapper.resample(&flipped).unwrap();
    let errs: Vec<f32> = back
        .iter()
        .zip(&mirrored)
        .map(|(a, b)| dist(*a, *b) * 1e3)
        .collect();
    let mean = errs.iter().sum::<f32>() / errs.len() as f32;
    let max = errs.iter().copied().fold(0.0, f32::max);
    eprintln!("flipped map vs mirrored body: mean {mean:.3} mm, max {max:.2} mm");
    assert!(mean < 2.0 && max < 40.0, "mean {mean} max {max}");
    // Flipping twice is the identity on valid texels (up to re-sampling blur).
    let twice = mapper.flip_map(&flipped).unwrap();
    let mut e2 = Vec::new();
    for p in 0..mapper.raster.num_pixels() {
        if mapper.raster.covered[p] {
            e2.push(
                dist(
                    [map[3 * p], map[3 * p + 1], map[3 * p + 2]],
                    [twice[3 * p], twice[3 * p + 1], twice[3 * p + 2]],
                ) * 1e3,
            );
        }
    }
    let mean2 = e2.iter().sum::<f32>() / e2.len() as f32;
    eprintln!(
        "flip twice: mean {mean2:.3} mm, max {:.2} mm",
        e2.iter().copied().fold(0.0, f32::max)
    );
    assert!(mean2 < 1.0, "flip twice mean {mean2} mm");
}

#[test]
fn masks_cover_the_finer_parts() {
    let m = model();
    let mapper = UvMapper::for_model(&m, DEFAULT_RESOLUTION).unwrap();
    let masks = mapper.loss_masks(&m, MaskOptions::default()).unwrap();
    for (k, name) in masks.part_names.iter().enumerate() {
        eprintln!("{name:12} {:6} px", masks.part_pixels[k]);
        assert!(
            masks.part_pixels[k] > 50,
            "part {name} has {} pixels",
            masks.part_pixels[k]
        );
    }
    let w: Vec<f32> = mapper
        .raster
        .support
        .iter()
        .map(|&p| masks.weight[p as usize])
        .collect();
    let mean = w.iter().sum::<f32>() / w.len() as f32;
    assert!((mean - 1.0).abs() < 1e-3);
    eprintln!(
        "weight range {:.3} .. {:.3}",
        w.iter().copied().fold(f32::MAX, f32::min),
        w.iter().copied().fold(0.0, f32::max)
    );
}

#[test]
fn default_layout_wins_the_measurement() {
    // docs/uvmap.md: the default layout is the one with the lower mean error.
    let m = model();
    let bodies = sample_bodies(&m, 3, 21, 0.3).unwrap();
    let native = layout_for(&m, Layout::Native).unwrap();
    let packed = layout_for(&m, Layout::Repacked { resolution: 256 }).unwrap();
    assert_eq!(packed.id, format!("{}-repack256", native.id));
    let a = measure(&m, &native, 256, &bodies).unwrap();
    let b = measure(&m, &packed, 256, &bodies).unwrap();
    eprintln!(
        "native {:.3} mm (body {:.3}), repacked {:.3} mm (body {:.3})",
        a.mean_mm, a.body_mean_mm, b.mean_mm, b.body_mean_mm
    );
    let (win, lose) = if DEFAULT_LAYOUT == Layout::Native {
        (&a, &b)
    } else {
        (&b, &a)
    };
    assert!(win.mean_mm <= lose.mean_mm, "{win:?} vs {lose:?}");
    // The repack does give the body (torso, arms, legs) more texels.
    assert!(b.body_mean_mm < a.body_mean_mm);
    assert!(b.coverage > 0.5, "repack coverage {}", b.coverage);
}
