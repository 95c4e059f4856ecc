use super::*;

/// A box-shaped "body" `height` metres tall, origin between the feet.
fn body(height: f64) -> Vec<[f32; 3]> {
    let mut v = Vec::new();
    for i in 0..=20 {
        let y = height * f64::from(i) / 20.0;
        for (x, z) in [(-0.2, -0.1), (0.2, -0.1), (-0.2, 0.1), (0.2, 0.1)] {
            v.push([x as f32, y as f32, z as f32]);
        }
    }
    v
}

fn rot_y(deg: f64) -> Matrix3<f64> {
    Rotation3::from_axis_angle(&Vector3::y_axis(), deg.to_radians()).into_inner()
}

fn rot_x(deg: f64) -> Matrix3<f64> {
    Rotation3::from_axis_angle(&Vector3::x_axis(), deg.to_radians()).into_inner()
}

/// The camera `height` m over the floor, pitched `pitch` degrees down, looking
/// along world -Z: camera-from-world rotation (rows: x right, y down, z ahead).
fn camera(pitch: f64) -> Matrix3<f64> {
    let a = pitch.to_radians();
    let z = Vector3::new(0.0, -a.sin(), -a.cos());
    let x = Vector3::x();
    let y = z.cross(&x);
    Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()])
}

struct Truth {
    /// World from model.
    rotation: Matrix3<f64>,
    feet: Vector3<f64>,
    height: f64,
}

/// The fit the pipeline would have made of `t` seen by `cam` (camera-from-world
/// `c`, at `cam_pos`): weak perspective about the body's origin, the rotation
/// as read along the body's ray.
fn fit_of(
    pin: &Pinhole,
    c: &Matrix3<f64>,
    cam_pos: &Vector3<f64>,
    t: &Truth,
) -> (CropBox, FitResult) {
    let r_cam = c * t.rotation;
    let origin = c * (t.feet - cam_pos);
    let u = pin.focal_px * origin.x / origin.z + pin.cx;
    let v = pin.focal_px * origin.y / origin.z + pin.cy;
    let px_per_m = pin.focal_px / origin.z;
    let side = 1.3 * t.height * px_per_m;
    let crop = CropBox::square(u + 0.1 * side, v - 0.4 * side, side);
    let (nx, ny) = crop.image_to_norm(u, v);
    let to_ray = Rotation3::rotation_between(&Vector3::z(), &pin.ray(u, v))
        .unwrap()
        .into_inner();
    let r_fit = to_ray.transpose() * r_cam;
    let fit = FitResult {
        scale: (px_per_m / (side / 2.0)) as f32,
        rotation: [0, 1, 2].map(|i| [0, 1, 2].map(|j| r_fit[(i, j)] as f32)),
        translation: [nx as f32, ny as f32, 0.0],
        beta: vec![],
        theta: vec![],
        rig: 0,
        vertices_model: body(t.height),
        vertices_input: vec![],
        joints_model: vec![],
        smpl24_model: vec![],
        smpl24_input: vec![],
        residual_mm: 0.0,
        residual_median_mm: 0.0,
        iterations: 0,
        converged: true,
    };
    (crop, fit)
}

fn world(p: &Placement, v: &[f32; 3]) -> Vector3<f64> {
    let r = Matrix3::from_fn(|i, j| p.rotation[i][j]);
    r * Vector3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2]))
        + Vector3::from(p.translation)
}

fn lowest_y(p: &Placement, verts: &[[f32; 3]]) -> f64 {
    verts
        .iter()
        .map(|v| world(p, v).y)
        .fold(f64::INFINITY, f64::min)
}

fn plan_of(
    pitch: f64,
    cam_height: f64,
    people: &[Truth],
    scale_error: &[f32],
) -> (ScenePlan, Vec<FitResult>) {
    let pin = Pinhole::nominal(1600, 1000);
    let c = camera(pitch);
    let cam_pos = Vector3::new(0.0, cam_height, 0.0);
    let fits: Vec<(CropBox, FitResult)> = people
        .iter()
        .zip(scale_error.iter().chain(std::iter::repeat(&1.0)))
        .map(|(t, e)| {
            let (crop, mut fit) = fit_of(&pin, &c, &cam_pos, t);
            fit.scale *= e;
            (crop, fit)
        })
        .collect();
    let fitted: Vec<FittedPerson> = fits
        .iter()
        .map(|(crop, fit)| FittedPerson { crop: *crop, fit })
        .collect();
    let plan = place_people(&pin, &fitted).unwrap();
    (plan, fits.into_iter().map(|(_, f)| f).collect())
}

#[test]
fn two_people_keep_their_heights_and_distance_on_one_floor() {
    let people = [
        Truth {
            rotation: rot_y(10.0),
            feet: Vector3::new(-0.8, 0.0, -3.0),
            height: 1.8,
        },
        Truth {
            rotation: rot_y(-25.0),
            feet: Vector3::new(1.2, 0.0, -6.5),
            height: 1.6,
        },
    ];
    let (plan, fits) = plan_of(12.0, 1.5, &people, &[]);
    assert_eq!(plan.floor_from, FloorFrom::BodyUp);
    // The fit holds f32: agreement to 1 mm and 0.001 degrees.
    assert!((plan.camera_height_m - 1.5).abs() < 1e-3, "{plan:?}");
    assert!((plan.camera_pitch_deg - 12.0).abs() < 1e-3, "{plan:?}");
    assert!(plan.camera_roll_deg.abs() < 1e-3);
    assert!(plan.floor_spread_m < 1e-3);
    for (i, (p, f)) in plan.people.iter().zip(&fits).enumerate() {
        assert!(
            lowest_y(&p.placement, &f.vertices_model).abs() < 1e-6,
            "person {i}"
        );
        assert!(
            (p.height_m - people[i].height).abs() < 1e-4,
            "person {i}: {p:?}"
        );
        assert!(p.floor_shift_m < 1e-3);
    }
    let a = Vector3::from(plan.people[0].placement.translation);
    let b = Vector3::from(plan.people[1].placement.translation);
    let truth = (people[0].feet - people[1].feet).norm();
    assert!(
        ((a - b).norm() - truth).abs() < 1e-3,
        "{} vs {truth}",
        (a - b).norm()
    );
    // The world faces the camera: person 0 is left of and nearer than person 1.
    assert!(a.x < b.x && a.z > b.z, "{a} {b}");
    // The camera stands 1.5 m over the floor, in front of the group.
    let cam = Vector3::from(plan.camera.placement.translation);
    assert!((cam.y - 1.5).abs() < 1e-3 && cam.z > a.z, "{cam}");
}

#[test]
fn sizes_that_disagree_are_snapped_onto_the_floor() {
    let people = [
        Truth {
            rotation: rot_y(0.0),
            feet: Vector3::new(-1.0, 0.0, -4.0),
            height: 1.75,
        },
        Truth {
            rotation: rot_y(0.0),
            feet: Vector3::new(1.0, 0.0, -4.5),
            height: 1.7,
        },
    ];
    // Person 1's fit 10 % larger in the photo than the truth: nearer, so their
    // feet float under the floor until the snap.
    let (plan, fits) = plan_of(5.0, 1.6, &people, &[1.0, 1.1]);
    assert!(plan.floor_spread_m > 0.01, "{plan:?}");
    for (p, f) in plan.people.iter().zip(&fits) {
        assert!(
            lowest_y(&p.placement, &f.vertices_model).abs() < 1e-9,
            "{p:?}"
        );
    }
    assert!(
        plan.people
            .iter()
            .any(|p| p.floor_shift_m > 0.01 && p.along_ray),
        "{plan:?}"
    );
}

#[test]
fn three_people_give_the_floor_plane_even_when_they_lean() {
    let people = [
        Truth {
            rotation: rot_x(6.0),
            feet: Vector3::new(-1.5, 0.0, -3.0),
            height: 1.8,
        },
        Truth {
            rotation: rot_x(-4.0) * rot_y(30.0),
            feet: Vector3::new(1.5, 0.0, -3.5),
            height: 1.65,
        },
        Truth {
            rotation: rot_x(7.0),
            feet: Vector3::new(0.0, 0.0, -7.0),
            height: 1.7,
        },
    ];
    let (plan, fits) = plan_of(8.0, 1.4, &people, &[]);
    assert_eq!(plan.floor_from, FloorFrom::Feet, "{plan:?}");
    // The floor's tilt under the camera is recovered from the feet, not the bodies.
    assert!((plan.camera_pitch_deg - 8.0).abs() < 0.5, "{plan:?}");
    assert!((plan.camera_height_m - 1.4).abs() < 0.05, "{plan:?}");
    for (p, f) in plan.people.iter().zip(&fits) {
        assert!(lowest_y(&p.placement, &f.vertices_model).abs() < 1e-9);
    }
}

#[test]
fn unplaceable_fits_are_refused() {
    let pin = Pinhole::nominal(640, 480);
    assert!(place_people(&pin, &[]).is_err());
    let people = [Truth {
        rotation: rot_y(0.0),
        feet: Vector3::new(0.0, 0.0, -3.0),
        height: 1.7,
    }];
    let (crop, mut fit) = fit_of(&pin, &camera(0.0), &Vector3::new(0.0, 1.5, 0.0), &people[0]);
    fit.scale = 0.0;
    let e = place_people(&pin, &[FittedPerson { crop, fit: &fit }])
        .unwrap_err()
        .to_string();
    assert!(e.contains("cannot be placed"), "{e}");
}
