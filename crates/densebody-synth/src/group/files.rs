//! A set of group renders on disk (docs/dataset.md, "Group renders").
//!
//! ```text
//! DIR/index.json             set description (format densebody-groups/1)
//! DIR/images/00000000.png    one RGB PNG per render
//! DIR/owners/00000000.png    grey PNG: 0 nobody, k + 1 person k of the render
//! DIR/meta.jsonl             one GroupMeta JSON per line, in order
//! ```
//! The metadata is written to `meta.jsonl.partial` and renamed, and index.json is
//! written last (atomically): a set is complete once index.json lists it.

use super::{GroupConfig, GroupMeta, GroupSample};
use crate::config::{Split, SynthConfig};
use crate::error::SynthError;
use crate::shard::encode_png;
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

/// Format tag of a group set's index.json.
pub const GROUP_FORMAT: &str = "densebody-groups/1";

/// index.json of a group set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupIndex {
    pub format: String,
    pub model: String,
    pub seed: u64,
    pub split: Split,
    pub count: u64,
    pub group: GroupConfig,
    /// The names of each person's 24 joints.
    pub joint_names: Vec<String>,
    pub config: SynthConfig,
    /// Motion clips the split draws from (names).
    pub clips: Vec<String>,
}

fn image_name(i: u64) -> String {
    format!("{i:08}.png")
}

/// Writes group renders (in index order) into a set folder.
pub struct GroupWriter {
    dir: PathBuf,
    index: GroupIndex,
    meta: BufWriter<File>,
    written: u64,
}

impl GroupWriter {
    /// Starts a set of `index.count` renders in `dir` (created if missing).
    pub fn create(dir: &Path, mut index: GroupIndex) -> Result<Self, SynthError> {
        index.group.validate()?;
        for sub in ["images", "owners"] {
            let d = dir.join(sub);
            std::fs::create_dir_all(&d).map_err(|e| SynthError::io(&d, e))?;
        }
        index.format = GROUP_FORMAT.into();
        let path = dir.join("meta.jsonl.partial");
        let meta = BufWriter::new(File::create(&path).map_err(|e| SynthError::io(&path, e))?);
        Ok(GroupWriter {
            dir: dir.to_path_buf(),
            index,
            meta,
            written: 0,
        })
    }

    /// Appends the next render (renders must arrive in index order 0, 1, 2, ...).
    pub fn push(&mut self, s: &GroupSample) -> Result<(), SynthError> {
        let (i, m) = (self.written, &s.meta);
        if m.index != i || i >= self.index.count {
            return Err(SynthError::Config(format!(
                "group render {} pushed, expected render {i} of {}",
                m.index, self.index.count
            )));
        }
        let (w, h) = (self.index.group.width, self.index.group.height);
        if m.width != w || m.height != h || s.image.len() != w * h * 3 || s.owners.len() != w * h {
            return Err(SynthError::Config(format!(
                "group render {i} is {}x{}, the set is {w}x{h}",
                m.width, m.height
            )));
        }
        for (sub, pixels, colour) in [
            ("images", &s.image, image::ExtendedColorType::Rgb8),
            ("owners", &s.owners, image::ExtendedColorType::L8),
        ] {
            let path = self.dir.join(sub).join(image_name(i));
            let png = encode_png(pixels, w as u32, h as u32, colour)
                .map_err(|e| SynthError::invalid(&path, format!("PNG encode failed: {e}")))?;
            std::fs::write(&path, png).map_err(|e| SynthError::io(&path, e))?;
        }
        let line =
            serde_json::to_string(m).map_err(|e| SynthError::Config(format!("metadata: {e}")))?;
        writeln!(self.meta, "{line}")
            .map_err(|e| SynthError::io(self.dir.join("meta.jsonl.partial"), e))?;
        self.written += 1;
        Ok(())
    }

    /// Finishes the set; fails if fewer renders than announced were pushed.
    pub fn finish(mut self) -> Result<GroupIndex, SynthError> {
        if self.written != self.index.count {
            return Err(SynthError::Config(format!(
                "group set announced {} renders, {} were written",
                self.index.count, self.written
            )));
        }
        let partial = self.dir.join("meta.jsonl.partial");
        self.meta.flush().map_err(|e| SynthError::io(&partial, e))?;
        let done = self.dir.join("meta.jsonl");
        std::fs::rename(&partial, &done).map_err(|e| SynthError::io(&done, e))?;
        let json = serde_json::to_vec_pretty(&self.index)
            .map_err(|e| SynthError::Config(format!("index: {e}")))?;
        let path = self.dir.join("index.json");
        densebody_body::fsutil::write_atomic(&path, &json).map_err(|e| SynthError::io(&path, e))?;
        Ok(self.index)
    }
}

/// Reads a set written by [`GroupWriter`].
pub struct GroupReader {
    dir: PathBuf,
    index: GroupIndex,
    meta: Vec<GroupMeta>,
}

impl GroupReader {
    /// Opens `dir/index.json` (checking its format) and reads the metadata.
    pub fn open(dir: &Path) -> Result<Self, SynthError> {
        let path = dir.join("index.json");
        let text = std::fs::read_to_string(&path).map_err(|e| SynthError::io(&path, e))?;
        let index: GroupIndex = serde_json::from_str(&text)
            .map_err(|e| SynthError::invalid(&path, format!("not a group set index: {e}")))?;
        if index.format != GROUP_FORMAT {
            return Err(SynthError::invalid(
                &path,
                format!("format '{}', expected '{GROUP_FORMAT}'", index.format),
            ));
        }
        let path = dir.join("meta.jsonl");
        let f = File::open(&path).map_err(|e| SynthError::io(&path, e))?;
        let mut meta = Vec::new();
        for (n, line) in BufReader::new(f).lines().enumerate() {
            let line = line.map_err(|e| SynthError::io(&path, e))?;
            let m: GroupMeta = serde_json::from_str(&line)
                .map_err(|e| SynthError::invalid(&path, format!("line {}: {e}", n + 1)))?;
            if m.index != n as u64 {
                return Err(SynthError::invalid(
                    &path,
                    format!("line {} holds render {}", n + 1, m.index),
                ));
            }
            meta.push(m);
        }
        if meta.len() as u64 != index.count {
            return Err(SynthError::invalid(
                &path,
                format!("{} lines, index.json announces {}", meta.len(), index.count),
            ));
        }
        Ok(GroupReader {
            dir: dir.to_path_buf(),
            index,
            meta,
        })
    }

    pub fn index(&self) -> &GroupIndex {
        &self.index
    }

    pub fn len(&self) -> u64 {
        self.meta.len() as u64
    }

    pub fn is_empty(&self) -> bool {
        self.meta.is_empty()
    }

    /// The path of render `i`'s photo.
    pub fn image_path(&self, i: u64) -> PathBuf {
        self.dir.join("images").join(image_name(i))
    }

    /// Reads render `i` (photo, owner map and metadata).
    pub fn get(&self, i: u64) -> Result<GroupSample, SynthError> {
        let meta = self.meta.get(i as usize).cloned().ok_or_else(|| {
            SynthError::Config(format!(
                "render {i} is not in the set ({} renders)",
                self.len()
            ))
        })?;
        let (w, h) = (meta.width as u32, meta.height as u32);
        let read = |path: PathBuf| {
            let img = image::open(&path)
                .map_err(|e| SynthError::invalid(&path, format!("cannot read image: {e}")))?;
            if img.width() != w || img.height() != h {
                return Err(SynthError::invalid(
                    &path,
                    format!(
                        "image is {}x{}, expected {w}x{h}",
                        img.width(),
                        img.height()
                    ),
                ));
            }
            Ok(img)
        };
        let image = read(self.image_path(i))?.into_rgb8().into_raw();
        let owners = read(self.dir.join("owners").join(image_name(i)))?
            .into_luma8()
            .into_raw();
        if let Some(bad) = owners.iter().find(|&&o| o as usize > meta.people.len()) {
            return Err(SynthError::invalid(
                self.dir.join("owners").join(image_name(i)),
                format!(
                    "owner {bad}, but render {i} has {} people",
                    meta.people.len()
                ),
            ));
        }
        Ok(GroupSample {
            image,
            owners,
            meta,
        })
    }
}
