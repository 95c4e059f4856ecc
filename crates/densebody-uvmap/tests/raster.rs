//! Rasteriser coverage on known triangles, render exactness, input checks.

use densebody_body::UvLayout;
use densebody_uvmap::raster::{pixel_to_uv, uv_to_pixel, NONE_FACE};
use densebody_uvmap::{RasterTable, UvMapError};
use rand::{Rng, SeedableRng};

fn layout(coords: Vec<[f32; 2]>, face_uvs: Vec<[u32; 3]>) -> UvLayout {
    let n = face_uvs.len();
    UvLayout {
        id: "test".into(),
        coords,
        face_uvs,
        face_island: vec![0; n],
        num_islands: 1,
    }
}

/// The square [0, 0.5]^2 as two triangles.
fn square() -> (UvLayout, Vec<[u32; 3]>) {
    let l = layout(
        vec![[0.0, 0.0], [0.5, 0.0], [0.5, 0.5], [0.0, 0.5]],
        vec![[0, 1, 2], [0, 2, 3]],
    );
    (l, vec![[0, 1, 2], [0, 2, 3]])
}

#[test]
fn square_covers_its_quarter_and_ring() {
    let (l, f) = square();
    let t = RasterTable::build(&l, &f, 4, 4, 0.0).unwrap();
    // v up, row 0 = top: the square is the bottom-left 2 x 2 block.
    let covered: Vec<usize> = (0..16).filter(|&p| t.covered[p]).collect();
    assert_eq!(covered, vec![8, 9, 12, 13]);
    assert_eq!(t.support.len(), 4);
    assert!((t.coverage() - 0.25).abs() < 1e-12);
    // A 1 px ring adds the next row and column (distance 0.5 and 0.71 px), not more.
    let t = RasterTable::build(&l, &f, 4, 4, 1.0).unwrap();
    let support: Vec<u32> = t.support.clone();
    assert_eq!(support, vec![4, 5, 6, 8, 9, 10, 12, 13, 14]);
    assert_eq!(t.covered.iter().filter(|&&c| c).count(), 4);
    // Ring texels extrapolate the triangle: barycentrics reproduce the pixel centre.
    for &p in &t.support {
        let (r, c) = (p as usize / 4, p as usize % 4);
        let uv = pixel_to_uv([c as f32, r as f32], 4);
        let tri = l.face_uvs[t.face[p as usize] as usize];
        let b = t.bary[p as usize];
        for (k, want) in uv.iter().enumerate() {
            let s: f32 = (0..3).map(|j| b[j] * l.coords[tri[j] as usize][k]).sum();
            assert!((s - want).abs() < 1e-6, "pixel {p}: {s} vs {want}");
        }
    }
}

#[test]
fn pixel_uv_conversions_invert() {
    for uv in [[0.0f32, 1.0], [0.3, 0.7], [1.0, 0.0]] {
        let back = pixel_to_uv(uv_to_pixel(uv, 64), 64);
        assert!((back[0] - uv[0]).abs() < 1e-6 && (back[1] - uv[1]).abs() < 1e-6);
    }
    // The top-left pixel centre is u = 0.5 / R, v = 1 - 0.5 / R.
    assert_eq!(pixel_to_uv([0.0, 0.0], 4), [0.125, 0.875]);
}

/// Brute-force reference: is the pixel centre inside (f64), and how far from an edge?
fn inside_ref(uv: [[f64; 2]; 3], p: [f64; 2]) -> (bool, f64) {
    let cross = |a: [f64; 2], b: [f64; 2], c: [f64; 2]| {
        (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    };
    let area = cross(uv[0], uv[1], uv[2]);
    let mut inside = true;
    let mut edge = f64::INFINITY;
    for k in 0..3 {
        let (a, b) = (uv[k], uv[(k + 1) % 3]);
        let c = cross(a, b, p) / area;
        inside &= c >= 0.0;
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        edge = edge.min((cross(a, b, p) / len).abs());
    }
    (inside, edge)
}

#[test]
fn random_triangles_match_brute_force() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let r = 32usize;
    for _ in 0..200 {
        let tri: [[f32; 2]; 3] = [0, 1, 2].map(|_| [rng.random::<f32>(), rng.random::<f32>()]);
        let l = layout(tri.to_vec(), vec![[0, 1, 2]]);
        let t = RasterTable::build(&l, &[[0, 1, 2]], 3, r, 0.0).unwrap();
        let px: [[f64; 2]; 3] = tri.map(|u| {
            let p = uv_to_pixel(u, r);
            [p[0] as f64, p[1] as f64]
        });
        for y in 0..r {
            for x in 0..r {
                let (inside, edge) = inside_ref(px, [x as f64, y as f64]);
                if edge < 1e-3 {
                    continue; // on an edge: either answer is right
                }
                assert_eq!(
                    t.covered[y * r + x],
                    inside,
                    "triangle {tri:?}, pixel ({x}, {y})"
                );
            }
        }
    }
}

#[test]
fn shared_edges_leave_no_holes_or_overlaps() {
    // A fan of 12 triangles around (0.5, 0.5): every pixel inside the polygon is
    // covered exactly once (first face wins), none outside.
    let n = 12;
    let mut coords = vec![[0.5f32, 0.5]];
    for k in 0..n {
        let a = k as f32 / n as f32 * std::f32::consts::TAU;
        coords.push([0.5 + 0.4 * a.cos(), 0.5 + 0.4 * a.sin()]);
    }
    let faces: Vec<[u32; 3]> = (0..n as u32)
        .map(|k| [0, 1 + k, 1 + (k + 1) % n as u32])
        .collect();
    let l = layout(coords.clone(), faces.clone());
    let t = RasterTable::build(&l, &faces, 13, 64, 0.0).unwrap();
    let mut expected = 0;
    for y in 0..64 {
        for x in 0..64 {
            let p = [x as f64, y as f64];
            let hit = faces.iter().any(|f| {
                let px = f.map(|c| {
                    let q = uv_to_pixel(coords[c as usize], 64);
                    [q[0] as f64, q[1] as f64]
                });
                inside_ref(px, p).0
            });
            if hit {
                expected += 1;
                assert!(t.covered[y * 64 + x], "hole at ({x}, {y})");
            }
        }
    }
    assert_eq!(t.covered.iter().filter(|&&c| c).count(), expected);
}

#[test]
fn render_is_barycentric_interpolation() {
    let (l, f) = square();
    let t = RasterTable::build(&l, &f, 4, 16, 2.0).unwrap();
    // Values linear in uv are reproduced exactly, ring pixels included.
    let vals: Vec<[f32; 3]> = l
        .coords
        .iter()
        .map(|c| [2.0 * c[0] - c[1], 3.0 * c[1] + 1.0, c[0] + c[1]])
        .collect();
    let map = t.render(&vals).unwrap();
    for p in 0..256 {
        let o = &map[p * 3..p * 3 + 3];
        if t.face[p] == NONE_FACE {
            assert_eq!(o, &[0.0, 0.0, 0.0]);
            continue;
        }
        let uv = pixel_to_uv([(p % 16) as f32, (p / 16) as f32], 16);
        let want = [2.0 * uv[0] - uv[1], 3.0 * uv[1] + 1.0, uv[0] + uv[1]];
        for k in 0..3 {
            assert!((o[k] - want[k]).abs() < 1e-5, "pixel {p}");
        }
    }
}

#[test]
fn bad_inputs_are_rejected() {
    let (l, f) = square();
    assert!(matches!(
        RasterTable::build(&l, &f, 4, 1, 0.0),
        Err(UvMapError::Param(_))
    ));
    assert!(matches!(
        RasterTable::build(&l, &f, 4, 16, -1.0),
        Err(UvMapError::Param(_))
    ));
    // A face indexing a vertex that does not exist.
    assert!(matches!(
        RasterTable::build(&l, &f, 3, 16, 0.0),
        Err(UvMapError::LayoutMismatch { .. })
    ));
    // Face and UV-triple counts disagree.
    assert!(RasterTable::build(&l, &f[..1], 4, 16, 0.0).is_err());
    let mut bad = l.clone();
    bad.face_uvs[0][1] = 99;
    assert!(RasterTable::build(&bad, &f, 4, 16, 0.0).is_err());
    let mut bad = l.clone();
    bad.face_island[0] = 5;
    assert!(RasterTable::build(&bad, &f, 4, 16, 0.0).is_err());
    let t = RasterTable::build(&l, &f, 4, 16, 0.0).unwrap();
    assert!(matches!(
        t.render(&[[0.0; 3]; 3]),
        Err(UvMapError::Size { .. })
    ));
    let mut out = vec![0.0; 10];
    assert!(t.render_into(&[[0.0; 3]; 4], &mut out).is_err());
}
