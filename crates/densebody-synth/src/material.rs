//! Surface materials: colours, procedural patterns on rest-pose coordinates, and
//! the specular response used by the shading pass.

use crate::vec3::dot;

/// Surface pattern of a material.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pattern {
    Solid,
    Stripes {
        axis: [f32; 3],
        freq: f32,
        duty: f32,
    },
    Checks {
        a: [f32; 3],
        b: [f32; 3],
        freq: f32,
    },
    Plasma {
        k: [[f32; 3]; 3],
        phase: [f32; 3],
    },
    Dots {
        freq: f32,
        radius: f32,
    },
    Strands {
        freq: f32,
    },
}

/// One material: colours, pattern and specular response.
#[derive(Debug, Clone, Copy)]
pub struct Material {
    pub base: [f32; 3],
    pub alt: [f32; 3],
    pub pattern: Pattern,
    pub specular: f32,
    /// Blinn-Phong exponent as a power of two (3 => 8, 6 => 64).
    pub shininess_log2: u32,
}

#[inline]
fn fract(x: f32) -> f32 {
    x - x.floor()
}

impl Material {
    /// Albedo at template position `p` (metres).
    #[inline]
    pub fn albedo(&self, p: [f32; 3]) -> [f32; 3] {
        let mix = |a: [f32; 3], b: [f32; 3], w: f32| {
            [
                a[0] + (b[0] - a[0]) * w,
                a[1] + (b[1] - a[1]) * w,
                a[2] + (b[2] - a[2]) * w,
            ]
        };
        match self.pattern {
            Pattern::Solid => self.base,
            Pattern::Stripes { axis, freq, duty } => {
                if fract(dot(p, axis) * freq) < duty {
                    self.alt
                } else {
                    self.base
                }
            }
            Pattern::Checks { a, b, freq } => {
                let i = (dot(p, a) * freq).floor() as i64 + (dot(p, b) * freq).floor() as i64;
                if i & 1 == 0 {
                    self.base
                } else {
                    self.alt
                }
            }
            Pattern::Plasma { k, phase } => {
                let s = (dot(p, k[0]) + phase[0]).sin()
                    + (dot(p, k[1]) + phase[1]).sin()
                    + (dot(p, k[2]) + phase[2]).sin();
                mix(self.base, self.alt, (s * 0.25 + 0.5).clamp(0.0, 1.0))
            }
            Pattern::Dots { freq, radius } => {
                let (u, v) = (fract(p[0] * freq) - 0.5, fract(p[1] * freq) - 0.5);
                if u * u + v * v < radius * radius {
                    self.alt
                } else {
                    self.base
                }
            }
            Pattern::Strands { freq } => {
                let s = ((p[0] * 0.7 + p[2]) * freq).sin() * 0.5 + 0.5;
                mix(self.base, self.alt, s * s)
            }
        }
    }
}
