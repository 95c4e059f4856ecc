use super::*;
use densebody_body::Pose;

fn model() -> BodyModel {
    densebody_body::default_model().unwrap()
}

/// Orthographic camera on +Z looking at the body: 200 px per metre.
fn project(verts: &[[f32; 3]]) -> Vec<[f32; 3]> {
    verts
        .iter()
        .map(|v| [(v[0] + 1.5) * 200.0, (2.2 - v[1]) * 200.0, -v[2]])
        .collect()
}

fn photo() -> RgbImage {
    RgbImage::from_fn(600, 600, |x, y| {
        Rgb([(x * 255 / 599) as u8, (y * 255 / 599) as u8, 90])
    })
}

fn texel_of(m: &BodyModel, v: usize, size: u32) -> (u32, u32) {
    let uv = m.uv.as_ref().unwrap();
    let (f, k) = m
        .faces
        .iter()
        .enumerate()
        .find_map(|(f, t)| t.iter().position(|&x| x as usize == v).map(|k| (f, k)))
        .unwrap();
    let p = uv.coords[uv.face_uvs[f][k] as usize];
    (
        ((p[0] * size as f32) as u32).min(size - 1),
        (((1.0 - p[1]) * size as f32) as u32).min(size - 1),
    )
}

fn normals(m: &BodyModel, verts: &[[f32; 3]]) -> Vec<[f32; 3]> {
    let mut n = vec![[0f32; 3]; verts.len()];
    for f in &m.faces {
        let [a, b, c] = f.map(|i| verts[i as usize]);
        let e1 = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let e2 = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let x = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        for &i in f {
            for k in 0..3 {
                n[i as usize][k] += x[k];
            }
        }
    }
    n.iter()
        .map(|v| {
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-20);
            v.map(|x| x / l)
        })
        .collect()
}

#[test]
fn front_texels_take_the_photo_colour() {
    let m = model();
    let verts = m.shaped_vertices(&[]).unwrap();
    let img = project(&verts);
    let ph = photo();
    let (tex, stats) = bake_texture_stats(
        &m,
        &TextureSource {
            photo: &ph,
            vertex_image: &img,
        },
        512,
    )
    .unwrap();
    assert!(stats.from_photo > 10_000, "{stats:?}");
    let nrm = normals(&m, &verts);
    let mut checked = 0;
    for v in (0..m.num_vertices()).step_by(7) {
        // Clearly front-facing torso/leg vertices (not hands/head: small UV islands).
        if nrm[v][2] < 0.9 || m.vertex_part[v] != 0 {
            continue;
        }
        let (tx, ty) = texel_of(&m, v, 512);
        let got = tex.get_pixel(tx, ty).0;
        let want = ph.get_pixel(img[v][0] as u32, img[v][1] as u32).0;
        let d = (0..2)
            .map(|k| (got[k] as i32 - want[k] as i32).abs())
            .max()
            .unwrap();
        assert!(d <= 12, "vertex {v}: texel {got:?} photo {want:?}");
        checked += 1;
    }
    assert!(checked > 50, "{checked}");
}

#[test]
fn hidden_side_is_filled_from_its_mirror() {
    let m = model();
    let rig = m.fit_rig;
    let mut pose = Pose::rest(m.rigs[rig].joint_names.len());
    // Turned 90 degrees: the subject's left side faces the camera.
    pose.rotations[0] = [0.0, -std::f32::consts::FRAC_PI_2, 0.0];
    let verts = m.pose(rig, &[], &pose).unwrap().vertices;
    let img = project(&verts);
    let ph = photo();
    let (tex, stats) = bake_texture_stats(
        &m,
        &TextureSource {
            photo: &ph,
            vertex_image: &img,
        },
        512,
    )
    .unwrap();
    assert!(stats.from_mirror > 5_000, "{stats:?}");
    // A vertex on the hidden (right) outer thigh gets its mirror vertex's photo colour.
    let mir = m.mirror.as_ref().unwrap();
    let nrm = normals(&m, &verts);
    let mut checked = 0;
    for v in 0..m.num_vertices() {
        let w = mir[v] as usize;
        if nrm[w][2] < 0.95 || m.vertex_part[v] != 0 || nrm[v][2] > -0.5 {
            continue;
        }
        // Skip mirror points hidden behind the arm.
        let occluded = img.iter().any(|q| {
            (q[0] - img[w][0]).abs() < 4.0
                && (q[1] - img[w][1]).abs() < 4.0
                && q[2] < img[w][2] - 0.02
        });
        if occluded {
            continue;
        }
        let (tx, ty) = texel_of(&m, v, 512);
        let got = tex.get_pixel(tx, ty).0;
        let want = ph.get_pixel(img[w][0] as u32, img[w][1] as u32).0;
        let d = (0..2)
            .map(|k| (got[k] as i32 - want[k] as i32).abs())
            .max()
            .unwrap();
        assert!(
            d <= 16,
            "vertex {v} (mirror {w}): texel {got:?} photo {want:?}"
        );
        checked += 1;
    }
    assert!(checked > 20, "{checked}");
}

#[test]
fn bad_inputs_are_errors() {
    let m = model();
    let ph = photo();
    let short = vec![[0.0f32; 3]; 10];
    assert!(bake_texture(
        &m,
        &TextureSource {
            photo: &ph,
            vertex_image: &short
        },
        256
    )
    .is_err());
    let far = vec![[-5000.0f32, -5000.0, 1.0]; m.num_vertices()];
    let e = bake_texture(
        &m,
        &TextureSource {
            photo: &ph,
            vertex_image: &far,
        },
        256,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("visible"), "{e}");
    let verts = project(&m.template);
    assert!(bake_texture(
        &m,
        &TextureSource {
            photo: &ph,
            vertex_image: &verts
        },
        8
    )
    .is_err());
    let mut no_uv = m.clone();
    no_uv.uv = None;
    assert!(bake_texture(
        &no_uv,
        &TextureSource {
            photo: &ph,
            vertex_image: &verts
        },
        256
    )
    .is_err());
}

#[test]
fn push_pull_fills_everything_smoothly() {
    let n = 8;
    let mut col = vec![[0f32; 3]; n * n];
    let mut wt = vec![0f32; n * n];
    col[0] = [100.0; 3];
    wt[0] = 1.0;
    col[n * n - 1] = [200.0; 3];
    wt[n * n - 1] = 1.0;
    push_pull(&mut col, &mut wt, n);
    assert_eq!(col[0], [100.0; 3]);
    assert_eq!(col[n * n - 1], [200.0; 3]);
    assert!(col.iter().all(|c| (100.0..=200.0).contains(&c[0])));
}
