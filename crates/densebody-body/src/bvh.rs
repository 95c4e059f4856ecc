//! BVH motion files: parsing, writing, joint-name maps and retargeting onto rigs.
//!
//! BVH and our pose convention agree: rest joint frames are world-aligned, each joint
//! rotates in its parent's frame and the offset is the head minus the parent's head.
//! Rotation channels compose in the listed order (`Zrotation Yrotation Xrotation`
//! means `R = Rz * Ry * Rx`), angles in degrees; position channels add to the offset.
//! The file's world is taken as Y-up (as in CMU, Mixamo and most exporters).

mod names;
mod retarget;

pub use names::{smpl_index, NameConvention};
pub use retarget::{retarget, retarget_to_skeleton, Motion, Retargeted, TargetSkeleton};

use crate::error::BodyError;
use crate::lbs::Pose;
use crate::model::BodyModel;
use nalgebra::{Matrix3, Rotation3, Vector3};
use std::fmt::Write as _;
use std::path::Path;

/// One BVH channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    Xposition,
    Yposition,
    Zposition,
    Xrotation,
    Yrotation,
    Zrotation,
}

impl Channel {
    fn parse(s: &str) -> Option<Channel> {
        Some(match s.to_ascii_lowercase().as_str() {
            "xposition" => Channel::Xposition,
            "yposition" => Channel::Yposition,
            "zposition" => Channel::Zposition,
            "xrotation" => Channel::Xrotation,
            "yrotation" => Channel::Yrotation,
            "zrotation" => Channel::Zrotation,
            _ => return None,
        })
    }

    fn name(self) -> &'static str {
        match self {
            Channel::Xposition => "Xposition",
            Channel::Yposition => "Yposition",
            Channel::Zposition => "Zposition",
            Channel::Xrotation => "Xrotation",
            Channel::Yrotation => "Yrotation",
            Channel::Zrotation => "Zrotation",
        }
    }
}

/// One joint of a BVH hierarchy.
#[derive(Debug, Clone, PartialEq)]
pub struct BvhJoint {
    pub name: String,
    /// Parent joint; `None` for a root (a file may hold several roots).
    pub parent: Option<usize>,
    /// Rest offset from the parent's head (file units).
    pub offset: [f64; 3],
    pub channels: Vec<Channel>,
    /// Index of this joint's first channel within a frame.
    pub first_channel: usize,
    /// `End Site` offset, if the joint has one.
    pub end_site: Option<[f64; 3]>,
}

/// A parsed BVH file: hierarchy (parents precede children) and motion.
#[derive(Debug, Clone, PartialEq)]
pub struct Bvh {
    pub joints: Vec<BvhJoint>,
    /// Seconds per frame.
    pub frame_time: f64,
    /// Channels per frame.
    pub num_channels: usize,
    /// Frame-major channel values (`num_frames * num_channels`).
    pub motion: Vec<f64>,
}

/// A rigid transform: rotation and translation.
pub type Rigid = (Matrix3<f64>, Vector3<f64>);

struct Lexer<'a> {
    tokens: Vec<(usize, &'a str)>,
    pos: usize,
    origin: &'a str,
}

impl<'a> Lexer<'a> {
    fn new(text: &'a str, origin: &'a str) -> Self {
        let tokens = text
            .lines()
            .enumerate()
            .flat_map(|(i, l)| l.split_whitespace().map(move |t| (i + 1, t)))
            .collect();
        Lexer {
            tokens,
            pos: 0,
            origin,
        }
    }

    fn line(&self) -> usize {
        self.tokens
            .get(self.pos)
            .or_else(|| self.tokens.last())
            .map_or(1, |t| t.0)
    }

    fn err(&self, msg: impl std::fmt::Display) -> BodyError {
        BodyError::invalid(self.origin, format!("line {}: {msg}", self.line()))
    }

    fn next(&mut self, what: &str) -> Result<&'a str, BodyError> {
        let t = self
            .tokens
            .get(self.pos)
            .ok_or_else(|| self.err(format!("unexpected end of file, expected {what}")))?;
        self.pos += 1;
        Ok(t.1)
    }

    fn peek(&self) -> Option<&'a str> {
        self.tokens.get(self.pos).map(|t| t.1)
    }

    fn expect(&mut self, word: &str) -> Result<(), BodyError> {
        let t = self.next(&format!("'{word}'"))?;
        if !t.eq_ignore_ascii_case(word) {
            self.pos -= 1;
            return Err(self.err(format!("expected '{word}', found '{t}'")));
        }
        Ok(())
    }

    fn number(&mut self, what: &str) -> Result<f64, BodyError> {
        let t = self.next(what)?;
        match t.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => {
                self.pos -= 1;
                Err(self.err(format!("expected a number for {what}, found '{t}'")))
            }
        }
    }

    fn vec3(&mut self, what: &str) -> Result<[f64; 3], BodyError> {
        Ok([self.number(what)?, self.number(what)?, self.number(what)?])
    }
}

/// Parses BVH text; `origin` (usually the path) names the source in errors.
pub fn parse(text: &str, origin: &str) -> Result<Bvh, BodyError> {
    let mut lx = Lexer::new(text, origin);
    lx.expect("HIERARCHY")?;
    let mut joints: Vec<BvhJoint> = Vec::new();
    let mut num_channels = 0usize;
    while lx.peek().is_some_and(|t| t.eq_ignore_ascii_case("ROOT")) {
        lx.pos += 1;
        parse_joint(&mut lx, &mut joints, None, &mut num_channels)?;
    }
    if joints.is_empty() {
        return Err(lx.err("no ROOT joint in HIERARCHY"));
    }
    lx.expect("MOTION")?;
    lx.expect("Frames:")?;
    let nf = lx.number("the frame count")?;
    if nf < 0.0 || nf.fract() != 0.0 || nf > 1e8 {
        lx.pos -= 1;
        return Err(lx.err(format!("bad frame count {nf}")));
    }
    let nf = nf as usize;
    lx.expect("Frame")?;
    lx.expect("Time:")?;
    let frame_time = lx.number("the frame time")?;
    if frame_time <= 0.0 {
        lx.pos -= 1;
        return Err(lx.err(format!("frame time must be positive, found {frame_time}")));
    }
    let mut motion = Vec::with_capacity(nf * num_channels);
    for f in 0..nf {
        for _ in 0..num_channels {
            if lx.peek().is_none() {
                return Err(lx.err(format!(
                    "file ends in frame {} of {nf} ({num_channels} channels per frame)",
                    f + 1
                )));
            }
            motion.push(lx.number("a channel value")?);
        }
    }
    if let Some(t) = lx.peek() {
        return Err(lx.err(format!("unexpected '{t}' after the last of {nf} frames")));
    }
    Ok(Bvh {
        joints,
        frame_time,
        num_channels,
        motion,
    })
}

fn parse_joint(
    lx: &mut Lexer<'_>,
    joints: &mut Vec<BvhJoint>,
    parent: Option<usize>,
    nch: &mut usize,
) -> Result<(), BodyError> {
    let name = lx.next("a joint name")?.to_string();
    if name == "{" {
        lx.pos -= 1;
        return Err(lx.err("joint has no name"));
    }
    if joints.iter().any(|j| j.name == name) {
        lx.pos -= 1;
        return Err(lx.err(format!("joint name '{name}' appears twice")));
    }
    lx.expect("{")?;
    lx.expect("OFFSET")?;
    let offset = lx.vec3("OFFSET")?;
    let mut channels = Vec::new();
    if lx
        .peek()
        .is_some_and(|t| t.eq_ignore_ascii_case("CHANNELS"))
    {
        lx.pos += 1;
        let n = lx.number("the channel count")?;
        if !(0.0..=6.0).contains(&n) || n.fract() != 0.0 {
            lx.pos -= 1;
            return Err(lx.err(format!("channel count must be 0..6, found {n}")));
        }
        for _ in 0..n as usize {
            let t = lx.next("a channel name")?;
            let c = Channel::parse(t).ok_or_else(|| {
                lx.pos -= 1;
                lx.err(format!("unknown channel '{t}'"))
            })?;
            if channels.contains(&c) {
                return Err(lx.err(format!("channel {t} listed twice")));
            }
            channels.push(c);
        }
    }
    let index = joints.len();
    let first_channel = *nch;
    *nch += channels.len();
    joints.push(BvhJoint {
        name,
        parent,
        offset,
        channels,
        first_channel,
        end_site: None,
    });
    loop {
        let t = lx.next("JOINT, End Site or '}'")?;
        if t.eq_ignore_ascii_case("JOINT") {
            parse_joint(lx, joints, Some(index), nch)?;
        } else if t.eq_ignore_ascii_case("End") {
            lx.expect("Site")?;
            lx.expect("{")?;
            lx.expect("OFFSET")?;
            joints[index].end_site = Some(lx.vec3("End Site OFFSET")?);
            lx.expect("}")?;
        } else if t == "}" {
            return Ok(());
        } else {
            lx.pos -= 1;
            return Err(lx.err(format!("expected JOINT, End Site or '}}', found '{t}'")));
        }
    }
}

/// Reads and parses a BVH file.
pub fn load(path: &Path) -> Result<Bvh, BodyError> {
    let origin = path.display().to_string();
    let bytes = crate::asset::read_limited(path)?;
    let text = String::from_utf8_lossy(&bytes);
    parse(&text, &origin)
}

fn axis_rotation(c: Channel, deg: f64) -> Matrix3<f64> {
    let a = deg.to_radians();
    let axis = match c {
        Channel::Xrotation => Vector3::x_axis(),
        Channel::Yrotation => Vector3::y_axis(),
        _ => Vector3::z_axis(),
    };
    *Rotation3::from_axis_angle(&axis, a).matrix()
}

impl Bvh {
    /// Number of frames.
    pub fn num_frames(&self) -> usize {
        self.motion
            .len()
            .checked_div(self.num_channels)
            .unwrap_or(0)
    }

    /// Frames per second.
    pub fn fps(&self) -> f64 {
        1.0 / self.frame_time
    }

    /// Index of the joint called `name`.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Local transform of joint `j` at `frame` (`None`: the rest pose, all channels 0).
    pub fn local(&self, frame: Option<usize>, j: usize) -> Rigid {
        let jt = &self.joints[j];
        let mut rot = Matrix3::identity();
        let mut tr = Vector3::from(jt.offset);
        if let Some(f) = frame {
            let vals =
                &self.motion[f * self.num_channels + jt.first_channel..][..jt.channels.len()];
            for (&c, &v) in jt.channels.iter().zip(vals) {
                match c {
                    Channel::Xposition => tr.x += v,
                    Channel::Yposition => tr.y += v,
                    Channel::Zposition => tr.z += v,
                    _ => rot *= axis_rotation(c, v),
                }
            }
        }
        (rot, tr)
    }

    /// World transforms (rotation, head position) of every joint at `frame` (`None`: rest).
    pub fn world(&self, frame: Option<usize>) -> Vec<Rigid> {
        let mut out: Vec<Rigid> = Vec::with_capacity(self.joints.len());
        for (j, jt) in self.joints.iter().enumerate() {
            let (r, t) = self.local(frame, j);
            out.push(match jt.parent {
                Some(p) => (out[p].0 * r, out[p].1 + out[p].0 * t),
                None => (r, t),
            });
        }
        out
    }

    /// Builds a BVH of `rig` of `model` with shape `beta`, one frame per pose. Offsets
    /// are metres; the root offset is its rest head, its position channels the pose
    /// translation; leaf joints get an End Site at their bone tail.
    pub fn from_rig(
        model: &BodyModel,
        rig: usize,
        beta: &[f32],
        poses: &[Pose],
        fps: f64,
    ) -> Result<Bvh, BodyError> {
        let r = model.rig_checked(rig)?;
        if !(fps.is_finite() && fps > 0.0) {
            return Err(BodyError::Param(format!("fps must be positive, got {fps}")));
        }
        let heads = model.rest_joints(rig, beta)?;
        let tails = model.rest_tails(rig, beta)?;
        let nj = r.joint_names.len();
        let mut joints = Vec::with_capacity(nj);
        let mut nch = 0;
        let mut has_child = vec![false; nj];
        for p in r.parents.iter().flatten() {
            has_child[*p] = true;
        }
        for c in 0..nj {
            let h = heads[c];
            let offset = match r.parents[c] {
                Some(p) => [0, 1, 2].map(|a| (h[a] - heads[p][a]) as f64),
                None => h.map(f64::from),
            };
            let channels = if r.parents[c].is_none() {
                vec![
                    Channel::Xposition,
                    Channel::Yposition,
                    Channel::Zposition,
                    Channel::Zrotation,
                    Channel::Yrotation,
                    Channel::Xrotation,
                ]
            } else {
                vec![Channel::Zrotation, Channel::Yrotation, Channel::Xrotation]
            };
            joints.push(BvhJoint {
                name: r.joint_names[c].clone(),
                parent: r.parents[c],
                offset,
                first_channel: nch,
                end_site: (!has_child[c]).then(|| [0, 1, 2].map(|a| (tails[c][a] - h[a]) as f64)),
                channels,
            });
            nch += joints[c].channels.len();
        }
        let mut motion = Vec::with_capacity(poses.len() * nch);
        for (i, pose) in poses.iter().enumerate() {
            if pose.rotations.len() != nj {
                return Err(BodyError::Param(format!(
                    "pose {i} has {} rotations, rig '{}' has {nj} joints",
                    pose.rotations.len(),
                    r.name
                )));
            }
            for c in 0..nj {
                if r.parents[c].is_none() {
                    motion.extend(pose.translation.map(f64::from));
                }
                let m = crate::rotation::axis_angle_to_matrix(pose.rotations[c]).cast::<f64>();
                let (roll, pitch, yaw) = Rotation3::from_matrix_unchecked(m).euler_angles();
                motion.extend([yaw.to_degrees(), pitch.to_degrees(), roll.to_degrees()]);
            }
        }
        Ok(Bvh {
            joints,
            frame_time: 1.0 / fps,
            num_channels: nch,
            motion,
        })
    }

    /// The file text.
    pub fn to_text(&self) -> String {
        let mut s = String::from("HIERARCHY\n");
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); self.joints.len()];
        for (j, jt) in self.joints.iter().enumerate() {
            if let Some(p) = jt.parent {
                children[p].push(j);
            }
        }
        for (j, jt) in self.joints.iter().enumerate() {
            if jt.parent.is_none() {
                self.write_joint(&mut s, &children, j, 0);
            }
        }
        let _ = writeln!(
            s,
            "MOTION\nFrames: {}\nFrame Time: {:.8}",
            self.num_frames(),
            self.frame_time
        );
        for f in 0..self.num_frames() {
            let row: Vec<String> = self.motion[f * self.num_channels..][..self.num_channels]
                .iter()
                .map(|v| format!("{v:.6}"))
                .collect();
            let _ = writeln!(s, "{}", row.join(" "));
        }
        s
    }

    fn write_joint(&self, s: &mut String, children: &[Vec<usize>], j: usize, depth: usize) {
        let ind = "  ".repeat(depth);
        let jt = &self.joints[j];
        let kw = if jt.parent.is_none() { "ROOT" } else { "JOINT" };
        let o = jt.offset;
        let _ = writeln!(
            s,
            "{ind}{kw} {}\n{ind}{{\n{ind}  OFFSET {:.6} {:.6} {:.6}",
            jt.name, o[0], o[1], o[2]
        );
        if !jt.channels.is_empty() {
            let names: Vec<&str> = jt.channels.iter().map(|c| c.name()).collect();
            let _ = writeln!(s, "{ind}  CHANNELS {} {}", names.len(), names.join(" "));
        }
        for &c in &children[j] {
            self.write_joint(s, children, c, depth + 1);
        }
        if let Some(e) = jt.end_site {
            let _ = writeln!(
                s,
                "{ind}  End Site\n{ind}  {{\n{ind}    OFFSET {:.6} {:.6} {:.6}\n{ind}  }}",
                e[0], e[1], e[2]
            );
        }
        let _ = writeln!(s, "{ind}}}");
    }
}

#[cfg(test)]
mod tests;
