//! A triangle surface for ICP: exact closest points through a bounding-volume
//! hierarchy, face normals oriented outwards (by the sign of the enclosed volume),
//! and deterministic area-uniform surface samples.

use nalgebra::Vector3;

/// Triangles per BVH leaf.
const LEAF: usize = 4;

#[derive(Debug, Clone, Copy)]
struct Node {
    lo: Vector3<f32>,
    hi: Vector3<f32>,
    /// Leaf: first triangle in `order`; inner: index of the left child (right = left + 1).
    first: u32,
    /// Triangles in a leaf, 0 for an inner node.
    count: u32,
}

/// A closest-point hit on the surface.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Hit {
    pub point: Vector3<f32>,
    /// Unit normal of the hit triangle (outward when the mesh is closed and oriented).
    pub normal: Vector3<f32>,
    pub dist2: f32,
    /// Index of the hit triangle in the mesh's face list.
    pub face: u32,
}

/// A surface sample with its triangle's normal.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Sample {
    pub point: Vector3<f32>,
    pub normal: Vector3<f32>,
}

pub(crate) struct Surface {
    tris: Vec<[Vector3<f32>; 3]>,
    normals: Vec<Vector3<f32>>,
    areas: Vec<f64>,
    /// Face index of each kept triangle.
    face_ids: Vec<u32>,
    order: Vec<u32>,
    nodes: Vec<Node>,
}

impl Surface {
    /// Builds the surface from a validated mesh (degenerate triangles are dropped:
    /// they have no normal and their points lie on neighbouring triangles' edges).
    pub fn new(vertices: &[[f32; 3]], faces: &[[u32; 3]]) -> Surface {
        let mut tris = Vec::with_capacity(faces.len());
        let mut normals = Vec::with_capacity(faces.len());
        let mut areas = Vec::with_capacity(faces.len());
        let mut face_ids = Vec::with_capacity(faces.len());
        let origin = mean_vertex(vertices);
        let mut volume = 0.0f64;
        for (fi, f) in faces.iter().enumerate() {
            let p = f.map(|i| Vector3::from(vertices[i as usize]));
            let n = (p[1] - p[0]).cross(&(p[2] - p[0]));
            let a = n.norm();
            // (NaN areas cannot occur: the mesh was validated finite.)
            if a <= 1e-20 {
                continue;
            }
            let p64 = p.map(|q| q.cast::<f64>() - origin);
            volume += p64[0].dot(&p64[1].cross(&p64[2]));
            tris.push(p);
            normals.push(n / a);
            areas.push(0.5 * a as f64);
            face_ids.push(fi as u32);
        }
        // A mesh wound inwards (negative enclosed volume) gets its normals flipped, so
        // normal agreement with the model means the same side of the surface. The
        // volume is taken about the mean vertex: for open surfaces (tubes, scans with
        // holes) it is then still dominated by faces looking away from the middle.
        if volume < 0.0 {
            normals.iter_mut().for_each(|n| *n = -*n);
        }
        let mut s = Surface {
            order: (0..tris.len() as u32).collect(),
            tris,
            normals,
            areas,
            face_ids,
            nodes: Vec::new(),
        };
        s.build();
        s
    }

    /// Total area.
    pub fn area(&self) -> f64 {
        self.areas.iter().sum()
    }

    /// Area-weighted centroid.
    pub fn centroid(&self) -> Vector3<f64> {
        let mut c = Vector3::zeros();
        for (t, &a) in self.tris.iter().zip(&self.areas) {
            c += (t[0] + t[1] + t[2]).cast::<f64>() * (a / 3.0);
        }
        c / self.area().max(1e-300)
    }

    fn centre(&self, t: u32) -> Vector3<f32> {
        let t = &self.tris[t as usize];
        (t[0] + t[1] + t[2]) / 3.0
    }

    fn bounds(&self, ids: &[u32]) -> (Vector3<f32>, Vector3<f32>) {
        let mut lo = Vector3::repeat(f32::MAX);
        let mut hi = Vector3::repeat(f32::MIN);
        for &t in ids {
            for p in &self.tris[t as usize] {
                lo = lo.inf(p);
                hi = hi.sup(p);
            }
        }
        (lo, hi)
    }

    fn build(&mut self) {
        if self.tris.is_empty() {
            return;
        }
        let (lo, hi) = self.bounds(&self.order);
        self.nodes.push(Node {
            lo,
            hi,
            first: 0,
            count: self.order.len() as u32,
        });
        // Median splits on the widest axis of the triangle centres, breadth-first.
        let mut stack = vec![(0usize, 0usize, self.order.len())];
        while let Some((node, start, end)) = stack.pop() {
            if end - start <= LEAF {
                continue;
            }
            let mut clo = Vector3::repeat(f32::MAX);
            let mut chi = Vector3::repeat(f32::MIN);
            for &t in &self.order[start..end] {
                let c = self.centre(t);
                clo = clo.inf(&c);
                chi = chi.sup(&c);
            }
            let ext = chi - clo;
            let axis = if ext.x >= ext.y && ext.x >= ext.z {
                0
            } else if ext.y >= ext.z {
                1
            } else {
                2
            };
            let mid = (end - start) / 2;
            let mut ids = std::mem::take(&mut self.order);
            ids[start..end].select_nth_unstable_by(mid, |&a, &b| {
                self.centre(a)[axis].total_cmp(&self.centre(b)[axis])
            });
            self.order = ids;
            let left = self.nodes.len();
            for (s, e) in [(start, start + mid), (start + mid, end)] {
                let (lo, hi) = self.bounds(&self.order[s..e]);
                self.nodes.push(Node {
                    lo,
                    hi,
                    first: s as u32,
                    count: (e - s) as u32,
                });
                stack.push((self.nodes.len() - 1, s, e));
            }
            self.nodes[node].first = left as u32;
            self.nodes[node].count = 0;
        }
    }

    /// The closest point of the surface to `p` (None for a surface without triangles).
    pub fn closest(&self, p: &Vector3<f32>) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let mut best_d2 = f32::INFINITY;
        let mut stack: Vec<u32> = Vec::with_capacity(64);
        if !self.nodes.is_empty() {
            stack.push(0);
        }
        while let Some(n) = stack.pop() {
            let node = &self.nodes[n as usize];
            if box_dist2(node, p) >= best_d2 {
                continue;
            }
            if node.count > 0 {
                let s = node.first as usize;
                for &t in &self.order[s..s + node.count as usize] {
                    let q = closest_on_triangle(p, &self.tris[t as usize]);
                    let d2 = (q - p).norm_squared();
                    if d2 < best_d2 {
                        best_d2 = d2;
                        best = Some(Hit {
                            point: q,
                            normal: self.normals[t as usize],
                            dist2: d2,
                            face: self.face_ids[t as usize],
                        });
                    }
                }
            } else {
                // Nearer child last, so it is popped first.
                let (l, r) = (node.first, node.first + 1);
                let (dl, dr) = (
                    box_dist2(&self.nodes[l as usize], p),
                    box_dist2(&self.nodes[r as usize], p),
                );
                if dl < dr {
                    stack.extend([r, l]);
                } else {
                    stack.extend([l, r]);
                }
            }
        }
        best
    }

    /// About `n` area-uniform samples (stratified over the cumulative area, with a
    /// deterministic hash for the position inside each triangle).
    pub fn samples(&self, n: usize) -> Vec<Sample> {
        let total = self.area();
        if self.tris.is_empty() || n == 0 || total <= 0.0 {
            return Vec::new();
        }
        let mut out = Vec::with_capacity(n + self.tris.len() / 8);
        let step = total / n as f64;
        // Running area; a sample falls wherever a multiple of `step` (offset by half a step) lands.
        let mut acc = 0.0f64;
        let mut next = 0.5 * step;
        for (t, (tri, &a)) in self.tris.iter().zip(&self.areas).enumerate() {
            acc += a;
            let mut k = 0u64;
            while next < acc {
                let (mut u, mut v) = (hash01((t as u64) << 8 | k), hash01(!((t as u64) << 8 | k)));
                if u + v > 1.0 {
                    (u, v) = (1.0 - u, 1.0 - v);
                }
                let point = tri[0] + (tri[1] - tri[0]) * u + (tri[2] - tri[0]) * v;
                out.push(Sample {
                    point,
                    normal: self.normals[t],
                });
                next += step;
                k += 1;
            }
        }
        out
    }
}

/// Mean of the vertices (f64).
pub(crate) fn mean_vertex(v: &[[f32; 3]]) -> Vector3<f64> {
    v.iter()
        .map(|p| Vector3::from(*p).cast::<f64>())
        .sum::<Vector3<f64>>()
        / v.len().max(1) as f64
}

fn box_dist2(n: &Node, p: &Vector3<f32>) -> f32 {
    let mut d = 0.0;
    for a in 0..3 {
        let e = (n.lo[a] - p[a]).max(p[a] - n.hi[a]).max(0.0);
        d += e * e;
    }
    d
}

/// splitmix64 to [0, 1).
fn hash01(x: u64) -> f32 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 40) as f32 / (1u64 << 24) as f32
}

/// Closest point of a (non-degenerate) triangle to `p`: classify `p` against the
/// Voronoi regions of the vertices, edges and face, by barycentric sign tests.
pub(crate) fn closest_on_triangle(p: &Vector3<f32>, t: &[Vector3<f32>; 3]) -> Vector3<f32> {
    let (a, b, c) = (t[0], t[1], t[2]);
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(s: &Surface, p: &Vector3<f32>) -> f32 {
        s.tris
            .iter()
            .map(|t| (closest_on_triangle(p, t) - p).norm_squared())
            .fold(f32::INFINITY, f32::min)
    }

    /// The BVH query agrees with brute force; closest points of a triangle are right
    /// in every Voronoi region.
    #[test]
    fn closest_points_match_brute_force() {
        let t = [
            Vector3::new(0.0f32, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
        ];
        let cases = [
            ([0.2, 0.2, 1.0], [0.2, 0.2, 0.0]),
            ([-1.0, -1.0, 0.5], [0.0, 0.0, 0.0]),
            ([2.0, -0.5, 0.0], [1.0, 0.0, 0.0]),
            ([0.5, -1.0, 0.0], [0.5, 0.0, 0.0]),
            ([-1.0, 0.5, 0.0], [0.0, 0.5, 0.0]),
            ([1.0, 1.0, 0.0], [0.5, 0.5, 0.0]),
            ([-0.5, 3.0, 0.0], [0.0, 1.0, 0.0]),
        ];
        for (p, q) in cases {
            let c = closest_on_triangle(&Vector3::from(p), &t);
            assert!((c - Vector3::from(q)).norm() < 1e-6, "{p:?}: {c:?}");
        }
        // A grid of triangles, wavy, and random-ish query points.
        let n = 20usize;
        let mut v = Vec::new();
        for i in 0..=n {
            for j in 0..=n {
                let (x, y) = (i as f32 / n as f32, j as f32 / n as f32);
                v.push([x, y, 0.1 * (6.0 * x).sin() * (4.0 * y).cos()]);
            }
        }
        let mut f = Vec::new();
        for i in 0..n as u32 {
            for j in 0..n as u32 {
                let a = i * (n as u32 + 1) + j;
                f.push([a, a + 1, a + n as u32 + 2]);
                f.push([a, a + n as u32 + 2, a + n as u32 + 1]);
            }
        }
        let s = Surface::new(&v, &f);
        for k in 0..200u64 {
            let p = Vector3::new(
                hash01(3 * k) * 1.4 - 0.2,
                hash01(3 * k + 1) * 1.4 - 0.2,
                hash01(3 * k + 2) - 0.5,
            );
            let h = s.closest(&p).unwrap();
            assert!((h.dist2 - brute(&s, &p)).abs() < 1e-6, "{p:?}");
        }
        let smp = s.samples(500);
        assert!((450..=550).contains(&smp.len()), "{}", smp.len());
        for q in &smp {
            assert!(s.closest(&q.point).unwrap().dist2 < 1e-10);
        }
    }
}
