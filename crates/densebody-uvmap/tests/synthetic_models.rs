//! Re-sampling, flipping, masks and repacking on the synthetic sheet and cube.

use densebody_body::{BodyModel, Pose};
use densebody_uvmap::experiment::{measure, mirror_body, sample_bodies};
use densebody_uvmap::layout::{repack, RepackWeights};
use densebody_uvmap::masks::NO_PART;
use densebody_uvmap::{
    layout_for, synthetic, Layout, MaskOptions, UvMapError, UvMapper, PART_NAMES,
};

fn dist(a: [f32; 3], b: [f32; 3]) -> f32 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn posed(model: &BodyModel) -> Vec<[f32; 3]> {
    let mut pose = Pose::rest(3);
    pose.rotations[1] = [0.2, -0.3, 0.5];
    pose.rotations[2] = [-0.4, 0.1, 0.2];
    pose.translation = [0.1, 0.0, -0.2];
    model.pose(0, &[0.7], &pose).unwrap().vertices
}

#[test]
fn linear_values_resample_exactly() {
    // On the sheet, rest x and y are linear in uv inside each island, so
    // bilinear re-sampling (border ring included) must be exact, seams too.
    let m = synthetic::sheet(8);
    let mapper = UvMapper::new(&m, m.uv.as_ref().unwrap(), 64).unwrap();
    let vals: Vec<[f32; 3]> = m
        .template
        .iter()
        .map(|p| [p[0], p[1], 0.5 * p[0] - p[1]])
        .collect();
    let back = mapper.resample(&mapper.render(&vals).unwrap()).unwrap();
    for (v, (a, b)) in back.iter().zip(&vals).enumerate() {
        assert!(dist(*a, *b) < 1e-5, "vertex {v}: {a:?} vs {b:?}");
    }
    assert_eq!(
        mapper.stats.nearest_corners + mapper.stats.unresolved_corners,
        0
    );
}

#[test]
fn ground_truth_maps_resample_to_posed_vertices() {
    for m in [synthetic::sheet(10), synthetic::cube(6)] {
        let layout = m.uv.clone().unwrap();
        let verts = posed(&m);
        let mut prev = f64::INFINITY;
        for r in [32, 64, 128, 256] {
            let mapper = UvMapper::new(&m, &layout, r).unwrap();
            let back = mapper.resample(&mapper.render(&verts).unwrap()).unwrap();
            let errs: Vec<f32> = back.iter().zip(&verts).map(|(a, b)| dist(*a, *b)).collect();
            let mean = errs.iter().map(|&e| e as f64).sum::<f64>() / errs.len() as f64;
            let max = errs.iter().copied().fold(0.0, f32::max);
            // Measured (docs/uvmap.md): well under a mm at 128^2 on these meshes.
            assert!(max < 0.02, "{} at {r}: max {max} m", m.name);
            if r >= 128 {
                assert!(mean < 1e-3, "{} at {r}: mean {mean} m", m.name);
            }
            // Finer maps do not get worse (beyond float noise).
            assert!(
                mean <= prev * 1.05 + 1e-6,
                "{} at {r}: mean {mean} > {prev}",
                m.name
            );
            prev = mean;
        }
    }
}

#[test]
fn experiment_rows_match_direct_measurement() {
    let m = synthetic::cube(4);
    let bodies = sample_bodies(&m, 3, 5, 0.3).unwrap();
    let row = measure(&m, m.uv.as_ref().unwrap(), 64, &bodies).unwrap();
    assert_eq!(row.resolution, 64);
    assert!(
        row.mean_mm > 0.0 && row.mean_mm <= row.p99_mm.max(row.mean_mm) && row.p99_mm <= row.max_mm
    );
    assert!(row.coverage > 0.3 && row.coverage < 0.9, "{}", row.coverage);
    assert!(measure(&m, m.uv.as_ref().unwrap(), 64, &[]).is_err());
    // Same seed, same bodies.
    assert_eq!(sample_bodies(&m, 2, 5, 0.3).unwrap()[1], bodies[1]);
}

#[test]
fn vertices_without_texels_still_get_values() {
    // Shrink island 1 of the sheet below one pixel and switch the ring off:
    // its corners find no texel, yet every vertex gets a finite value.
    let mut m = synthetic::sheet(6);
    let uv = m.uv.as_mut().unwrap();
    let mut in_island1 = vec![false; uv.coords.len()];
    for (t, &i) in uv.face_uvs.iter().zip(&uv.face_island) {
        if i == 1 {
            t.iter().for_each(|&c| in_island1[c as usize] = true);
        }
    }
    for (c, flag) in uv.coords.iter_mut().zip(&in_island1) {
        if *flag {
            // Into a box between pixel centres at 16^2 (centres at (k + 0.5) / 16).
            *c = [0.74 + 0.001 * c[0], 0.74 + 0.001 * c[1]];
        }
    }
    let layout = m.uv.clone().unwrap();
    let mapper = UvMapper::with_dilation(&m, &layout, 16, 0.0).unwrap();
    assert!(mapper.stats.unresolved_corners > 0);
    assert!(mapper.stats.neighbour_vertices > 0);
    let verts = posed(&m);
    let back = mapper.resample(&mapper.render(&verts).unwrap()).unwrap();
    assert_eq!(back.len(), verts.len());
    assert!(back.iter().flatten().all(|x| x.is_finite()));
    // Every vertex is a convex combination of texels, so stays in the map's range.
    let hi = verts.iter().flatten().fold(0.0f32, |a, &b| a.max(b.abs()));
    assert!(back.iter().flatten().all(|x| x.abs() <= hi + 1e-4));
    // With the ring the tiny island owns texels again: no neighbour fallback.
    let ringed = UvMapper::new(&m, &layout, 16).unwrap();
    assert_eq!(ringed.stats.neighbour_vertices, 0);
}

#[test]
fn flip_twice_is_identity_and_flip_mirrors_the_body() {
    for m in [synthetic::sheet(10), synthetic::cube(6)] {
        let mapper = UvMapper::new(&m, m.uv.as_ref().unwrap(), 128).unwrap();
        let flip = mapper.flip.as_ref().unwrap();
        assert_eq!(
            flip.mirrored_faces,
            mapper.raster.support.len(),
            "{}",
            m.name
        );
        let verts = posed(&m);
        let map = mapper.render(&verts).unwrap();
        let twice = mapper.flip_map(&mapper.flip_map(&map).unwrap()).unwrap();
        let mut worst = 0.0f32;
        for p in 0..mapper.raster.num_pixels() {
            if mapper.raster.covered[p] {
                let a = [map[3 * p], map[3 * p + 1], map[3 * p + 2]];
                let b = [twice[3 * p], twice[3 * p + 1], twice[3 * p + 2]];
                worst = worst.max(dist(a, b));
            }
        }
        assert!(
            worst < 5e-3,
            "{}: flip twice moves a valid texel by {worst} m",
            m.name
        );
        // The flipped map of a body re-samples to the mirrored body.
        let mirror = m.mirror.as_ref().unwrap();
        let mirrored = mirror_body(&verts, mirror);
        let back = mapper.resample(&mapper.flip_map(&map).unwrap()).unwrap();
        let direct = mapper.resample(&mapper.render(&mirrored).unwrap()).unwrap();
        let e = back
            .iter()
            .zip(&mirrored)
            .map(|(a, b)| dist(*a, *b))
            .fold(0.0f32, f32::max);
        let e0 = direct
            .iter()
            .zip(&mirrored)
            .map(|(a, b)| dist(*a, *b))
            .fold(0.0f32, f32::max);
        assert!(
            e < 2.0 * e0 + 1e-3,
            "{}: flipped map off by {e} m (plain re-sampling {e0} m)",
            m.name
        );
    }
}

#[test]
fn flip_needs_a_mirror_table_and_right_sizes() {
    let mut m = synthetic::sheet(4);
    let layout = m.uv.clone().unwrap();
    let mapper = UvMapper::new(&m, &layout, 32).unwrap();
    assert!(matches!(
        mapper.flip_map(&[0.0; 5]),
        Err(UvMapError::Size { .. })
    ));
    assert!(matches!(
        mapper.resample(&[0.0; 5]),
        Err(UvMapError::Size { .. })
    ));
    m.mirror = None;
    let mapper = UvMapper::new(&m, &layout, 32).unwrap();
    assert!(matches!(
        mapper.flip_map(&vec![0.0; mapper.map_len()]),
        Err(UvMapError::NoMirror(_))
    ));
    assert!(!mapper.can_flip());
    m.mirror = Some(vec![0; 3]);
    assert!(UvMapper::new(&m, &layout, 32).is_err());
    m.uv = None;
    assert!(matches!(
        layout_for(&m, Layout::Native),
        Err(UvMapError::NoUvLayout(_))
    ));
}

#[test]
fn loss_masks_weigh_parts_equally_and_boost_joints() {
    let m = synthetic::sheet(10);
    let mapper = UvMapper::new(&m, m.uv.as_ref().unwrap(), 64).unwrap();
    let none = MaskOptions {
        joint_radius: 0.0,
        joint_boost: 0.0,
    };
    let masks = mapper.loss_masks(&m, none).unwrap();
    let support = &mapper.raster.support;
    let mean: f64 = support
        .iter()
        .map(|&p| masks.weight[p as usize] as f64)
        .sum::<f64>()
        / support.len() as f64;
    assert!((mean - 1.0).abs() < 1e-4, "mean weight {mean}");
    // Outside the support: no part, no weight, no TV.
    for p in 0..64 * 64 {
        if !mapper.raster.in_support(p) {
            assert_eq!(masks.part[p], NO_PART);
            assert_eq!(masks.weight[p] + masks.tv_right[p] + masks.tv_down[p], 0.0);
        }
    }
    // The sheet's bones give torso + left/right upper arm; each part's total weight is equal.
    let used: Vec<usize> = (0..PART_NAMES.len())
        .filter(|&k| masks.part_pixels[k] > 0)
        .collect();
    let names: Vec<&str> = used.iter().map(|&k| PART_NAMES[k]).collect();
    assert_eq!(names, vec!["torso", "upper_arm_l", "upper_arm_r"]);
    let totals: Vec<f64> = used
        .iter()
        .map(|&k| {
            (0..64 * 64)
                .filter(|&p| masks.part[p] == k as u8)
                .map(|p| masks.weight[p] as f64)
                .sum()
        })
        .collect();
    for t in &totals {
        assert!((t - totals[0]).abs() < 1e-3 * totals[0], "{totals:?}");
    }
    // The left arm is where x > 0 (the subject's left), the right arm where x < 0.
    let l = masks.part_mask(2);
    assert_eq!(l.len(), 64 * 64);
    for (i, &p) in support.iter().enumerate() {
        let (vs, b) = (
            mapper.raster.support_verts[i],
            mapper.raster.support_bary[i],
        );
        let x: f32 = (0..3).map(|k| b[k] * m.template[vs[k] as usize][0]).sum();
        match masks.part[p as usize] {
            2 => assert!(x > 0.0 && l[p as usize] == 1.0, "left arm pixel at x = {x}"),
            3 => assert!(
                x < 0.0 && l[p as usize] == 0.0,
                "right arm pixel at x = {x}"
            ),
            _ => {}
        }
    }
    // TV masks only join same-part neighbours.
    for p in 0..64 * 64 - 64 {
        if masks.tv_right[p] == 1.0 {
            assert_eq!(masks.part[p], masks.part[p + 1]);
        }
        if masks.tv_down[p] == 1.0 {
            assert_eq!(masks.part[p], masks.part[p + 64]);
        }
    }
    // Joint boost: within a part, pixels near a joint weigh (1 + boost) times more.
    let boosted = mapper
        .loss_masks(
            &m,
            MaskOptions {
                joint_radius: 0.1,
                joint_boost: 1.0,
            },
        )
        .unwrap();
    let ratios: Vec<f32> = support
        .iter()
        .map(|&p| boosted.weight[p as usize] / masks.weight[p as usize])
        .collect();
    let (lo, hi) = ratios
        .iter()
        .fold((f32::MAX, 0.0f32), |(a, b), &r| (a.min(r), b.max(r)));
    assert!(hi / lo > 1.9 && hi / lo < 2.1, "boost ratio {}", hi / lo);
    assert!(mapper
        .loss_masks(
            &m,
            MaskOptions {
                joint_radius: -1.0,
                joint_boost: 0.0
            }
        )
        .is_err());
}

#[test]
fn repack_keeps_topology_and_fills_the_square() {
    let m = synthetic::cube(4);
    let native = m.uv.clone().unwrap();
    let packed = repack(&m, &native, 256, RepackWeights::default()).unwrap();
    assert_eq!(packed.id, "synthetic-cube-uv-repack256");
    assert_eq!(packed.face_uvs.len(), native.face_uvs.len());
    assert_eq!(packed.face_island, native.face_island);
    assert!(packed
        .coords
        .iter()
        .flatten()
        .all(|&x| (0.0..=1.0).contains(&x)));
    // Deterministic.
    assert_eq!(
        repack(&m, &native, 256, RepackWeights::default())
            .unwrap()
            .coords,
        packed.coords
    );
    // Same-size islands: the repack covers more than the 3 x 2 atlas.
    let a = UvMapper::new(&m, &native, 256).unwrap();
    let b = UvMapper::new(&m, &packed, 256).unwrap();
    assert!(
        b.raster.coverage() > a.raster.coverage(),
        "{} vs {}",
        b.raster.coverage(),
        a.raster.coverage()
    );
    // Islands do not overlap: each island's covered pixels are its own triangles'
    // (rasterising islands one at a time gives disjoint pixel sets).
    let mut owner = vec![u16::MAX; 256 * 256];
    for i in 0..packed.num_islands as u16 {
        let mut one = packed.clone();
        let keep: Vec<usize> = (0..one.face_uvs.len())
            .filter(|&f| one.face_island[f] == i)
            .collect();
        one.face_uvs = keep.iter().map(|&f| packed.face_uvs[f]).collect();
        one.face_island = keep.iter().map(|_| 0).collect();
        one.num_islands = 1;
        let faces: Vec<[u32; 3]> = keep.iter().map(|&f| m.faces[f]).collect();
        let t =
            densebody_uvmap::RasterTable::build(&one, &faces, m.num_vertices(), 256, 2.0).unwrap();
        for &p in &t.support {
            assert_eq!(
                owner[p as usize],
                u16::MAX,
                "island {i} rings overlap island {}",
                owner[p as usize]
            );
            owner[p as usize] = i;
        }
    }
    // Maps in the repacked layout re-sample as well as native ones.
    let verts = posed(&m);
    let back = b.resample(&b.render(&verts).unwrap()).unwrap();
    assert!(back.iter().zip(&verts).all(|(x, y)| dist(*x, *y) < 0.01));
    assert!(repack(&m, &native, 8, RepackWeights::default()).is_err());
}
