//! Adam (PyTorch semantics: bias-corrected moments, `eps` outside the square root,
//! optional L2 weight decay added to the gradient).

use crate::layers::NamedParam;
use crate::NetError;
use rayon::prelude::*;

/// Adam optimiser state for one parameter list (matched by position and length).
#[derive(Clone, Debug)]
pub struct Adam {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub weight_decay: f32,
    pub t: u64,
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
}

impl Adam {
    pub fn new(lr: f32) -> Self {
        Adam {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
            t: 0,
            m: vec![],
            v: vec![],
        }
    }

    /// The first and second moments, one vector per parameter in the order of the
    /// parameter list (empty before the first step). For checkpoints.
    pub fn moments(&self) -> (&[Vec<f32>], &[Vec<f32>]) {
        (&self.m, &self.v)
    }

    /// Restores moments saved by [`Self::moments`] (with `t`, this resumes exactly).
    pub fn set_moments(&mut self, m: Vec<Vec<f32>>, v: Vec<Vec<f32>>) -> Result<(), NetError> {
        if m.len() != v.len() || m.iter().zip(&v).any(|(a, b)| a.len() != b.len()) {
            return Err(NetError::State(
                "Adam moments m and v differ in shape".into(),
            ));
        }
        self.m = m;
        self.v = v;
        Ok(())
    }

    /// One update of every parameter from its accumulated gradient.
    pub fn step(&mut self, params: &mut [NamedParam<'_>]) -> Result<(), NetError> {
        if self.m.is_empty() {
            self.m = params
                .iter()
                .map(|(_, p)| vec![0.0; p.data.len()])
                .collect();
            self.v = self.m.clone();
        }
        if self.m.len() != params.len()
            || self
                .m
                .iter()
                .zip(params.iter())
                .any(|(m, (_, p))| m.len() != p.data.len())
        {
            return Err(NetError::State(
                "Adam was created for a different parameter list".into(),
            ));
        }
        self.t += 1;
        let (b1, b2, eps, wd) = (self.beta1, self.beta2, self.eps, self.weight_decay);
        let bc1 = 1.0 - b1.powi(self.t as i32);
        let bc2 = 1.0 - b2.powi(self.t as i32);
        let step = self.lr / bc1;
        let bc2s = bc2.sqrt();
        for (((_, p), m), v) in params.iter_mut().zip(&mut self.m).zip(&mut self.v) {
            let p = &mut **p;
            p.data
                .par_chunks_mut(8192)
                .zip(p.grad.par_chunks(8192))
                .zip(m.par_chunks_mut(8192).zip(v.par_chunks_mut(8192)))
                .for_each(|((w, g), (m, v))| {
                    for i in 0..w.len() {
                        let gi = g[i] + wd * w[i];
                        m[i] = b1 * m[i] + (1.0 - b1) * gi;
                        v[i] = b2 * v[i] + (1.0 - b2) * gi * gi;
                        w[i] -= step * m[i] / (v[i].sqrt() / bc2s + eps);
                    }
                });
        }
        Ok(())
    }
}
