//! Triangle rasteriser: z-buffer visibility pass (face id + depth per pixel) and
//! perspective-correct barycentrics for the shading pass (deferred shading keeps the
//! per-triangle loop tiny; most triangles cover a pixel or less at 256^2).

/// Marks a pixel no triangle covers.
pub const NO_FACE: u32 = u32::MAX;

/// A projected vertex: pixel coordinates and inverse camera depth.
#[derive(Debug, Clone, Copy, Default)]
pub struct ScreenVertex {
    pub x: f32,
    pub y: f32,
    /// 1 / z (z = camera depth, metres); <= 0 for points behind the camera.
    pub inv_z: f32,
}

/// Visibility buffer: per pixel the nearest face and its inverse depth.
#[derive(Debug, Clone)]
pub struct VisBuffer {
    pub width: usize,
    pub height: usize,
    pub face: Vec<u32>,
    pub inv_z: Vec<f32>,
}

#[inline]
fn edge(ax: f32, ay: f32, bx: f32, by: f32, px: f32, py: f32) -> f32 {
    (bx - ax) * (py - ay) - (by - ay) * (px - ax)
}

impl VisBuffer {
    pub fn new(width: usize, height: usize) -> Self {
        VisBuffer {
            width,
            height,
            face: vec![NO_FACE; width * height],
            inv_z: vec![0.0; width * height],
        }
    }

    /// Resets to empty, resizing if needed (no reallocation at the same size).
    pub fn reset(&mut self, width: usize, height: usize) {
        self.width = width;
        self.height = height;
        self.face.clear();
        self.face.resize(width * height, NO_FACE);
        self.inv_z.clear();
        self.inv_z.resize(width * height, 0.0);
    }

    /// Rasterises `faces` over `verts`. With `cull`, faces wound clockwise on screen
    /// (y down) are skipped: counter-clockwise-from-outside faces seen from the front
    /// have negative signed area in y-down pixel coordinates.
    pub fn draw(&mut self, verts: &[ScreenVertex], faces: &[[u32; 3]], cull: bool) {
        self.draw_numbered(verts, faces, cull, 0);
    }

    /// [`VisBuffer::draw`] with the faces numbered from `first_face` in the face
    /// buffer: several meshes share one depth test (the people of a group render)
    /// and each pixel still says whose face it shows.
    pub fn draw_numbered(
        &mut self,
        verts: &[ScreenVertex],
        faces: &[[u32; 3]],
        cull: bool,
        first_face: u32,
    ) {
        let (w, h) = (self.width as i32, self.height as i32);
        for (fi, f) in faces.iter().enumerate() {
            let (a, b, c) = (
                verts[f[0] as usize],
                verts[f[1] as usize],
                verts[f[2] as usize],
            );
            if a.inv_z <= 0.0 || b.inv_z <= 0.0 || c.inv_z <= 0.0 {
                continue;
            }
            let area = edge(a.x, a.y, b.x, b.y, c.x, c.y);
            if area == 0.0 || !area.is_finite() || (cull && area > 0.0) {
                continue;
            }
            let x0 = ((a.x.min(b.x).min(c.x) - 0.5).ceil() as i32).max(0);
            let x1 = ((a.x.max(b.x).max(c.x) - 0.5).floor() as i32).min(w - 1);
            let y0 = ((a.y.min(b.y).min(c.y) - 0.5).ceil() as i32).max(0);
            let y1 = ((a.y.max(b.y).max(c.y) - 0.5).floor() as i32).min(h - 1);
            if x0 > x1 || y0 > y1 {
                continue;
            }
            let inv_area = 1.0 / area;
            // Edge functions are affine in (x, y): step them incrementally.
            let (px0, py0) = (x0 as f32 + 0.5, y0 as f32 + 0.5);
            let mut r0 = edge(b.x, b.y, c.x, c.y, px0, py0) * inv_area;
            let mut r1 = edge(c.x, c.y, a.x, a.y, px0, py0) * inv_area;
            let mut r2 = edge(a.x, a.y, b.x, b.y, px0, py0) * inv_area;
            let (dx0, dy0) = (-(c.y - b.y) * inv_area, (c.x - b.x) * inv_area);
            let (dx1, dy1) = (-(a.y - c.y) * inv_area, (a.x - c.x) * inv_area);
            let (dx2, dy2) = (-(b.y - a.y) * inv_area, (b.x - a.x) * inv_area);
            for y in y0..=y1 {
                let (mut e0, mut e1, mut e2) = (r0, r1, r2);
                let row = y as usize * self.width;
                for x in x0..=x1 {
                    if e0 >= 0.0 && e1 >= 0.0 && e2 >= 0.0 {
                        let iz = e0 * a.inv_z + e1 * b.inv_z + e2 * c.inv_z;
                        let p = row + x as usize;
                        if iz > self.inv_z[p] {
                            self.inv_z[p] = iz;
                            self.face[p] = first_face + fi as u32;
                        }
                    }
                    e0 += dx0;
                    e1 += dx1;
                    e2 += dx2;
                }
                r0 += dy0;
                r1 += dy1;
                r2 += dy2;
            }
        }
    }

    /// Number of covered pixels.
    pub fn coverage(&self) -> usize {
        self.face.iter().filter(|&&f| f != NO_FACE).count()
    }
}

/// Perspective-correct barycentrics of pixel centre (px, py) in triangle (a, b, c).
#[inline]
pub fn perspective_barycentrics(
    a: ScreenVertex,
    b: ScreenVertex,
    c: ScreenVertex,
    px: f32,
    py: f32,
) -> [f32; 3] {
    let area = edge(a.x, a.y, b.x, b.y, c.x, c.y);
    let inv = if area != 0.0 { 1.0 / area } else { 0.0 };
    let s0 = edge(b.x, b.y, c.x, c.y, px, py) * inv * a.inv_z;
    let s1 = edge(c.x, c.y, a.x, a.y, px, py) * inv * b.inv_z;
    let s2 = edge(a.x, a.y, b.x, b.y, px, py) * inv * c.inv_z;
    let s = s0 + s1 + s2;
    if s.abs() < 1e-20 {
        return [1.0 / 3.0; 3];
    }
    [s0 / s, s1 / s, s2 / s]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sv(x: f32, y: f32, z: f32) -> ScreenVertex {
        ScreenVertex {
            x,
            y,
            inv_z: 1.0 / z,
        }
    }

    #[test]
    fn nearer_triangle_wins_and_culling_uses_winding() {
        let mut vb = VisBuffer::new(32, 32);
        // Front-facing (negative area in y-down) at depth 2, a second one at depth 1.
        let verts = [
            sv(2.0, 2.0, 2.0),
            sv(2.0, 30.0, 2.0),
            sv(30.0, 2.0, 2.0),
            sv(0.0, 0.0, 1.0),
            sv(0.0, 20.0, 1.0),
            sv(20.0, 0.0, 1.0),
        ];
        let faces = [[0, 1, 2], [3, 4, 5]];
        let area = edge(
            verts[0].x, verts[0].y, verts[1].x, verts[1].y, verts[2].x, verts[2].y,
        );
        assert!(area < 0.0);
        vb.draw(&verts, &faces, true);
        assert_eq!(vb.face[5 * 32 + 5], 1);
        assert_eq!(vb.face[3 * 32 + 25], 0);
        assert_eq!(vb.face[31 * 32 + 31], NO_FACE);
        let mut back = VisBuffer::new(32, 32);
        back.draw(&verts, &[[0, 2, 1]], true);
        assert_eq!(back.coverage(), 0);
        back.draw(&verts, &[[0, 2, 1]], false);
        assert!(back.coverage() > 300);
    }

    #[test]
    fn shared_edge_leaves_no_holes() {
        let mut vb = VisBuffer::new(16, 16);
        let v = [
            sv(0.0, 0.0, 1.0),
            sv(0.0, 16.0, 1.0),
            sv(16.0, 16.0, 1.0),
            sv(16.0, 0.0, 1.0),
        ];
        vb.draw(&v, &[[0, 1, 2], [0, 2, 3]], true);
        assert_eq!(vb.coverage(), 256);
    }

    #[test]
    fn barycentrics_are_perspective_correct() {
        // A segment from z=1 to z=3: the screen midpoint is at camera depth 1.5.
        let (a, b, c) = (sv(0.0, 0.0, 1.0), sv(10.0, 0.0, 3.0), sv(0.0, 10.0, 1.0));
        let w = perspective_barycentrics(a, b, c, 5.0, 0.0);
        let z = w[0] * 1.0 + w[1] * 3.0 + w[2] * 1.0;
        assert!((z - 1.5).abs() < 1e-5, "{w:?} z={z}");
        assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
    }
}
