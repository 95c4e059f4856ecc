//! Dataset shards on disk (docs/dataset.md).
//!
//! ```text
//! DIR/index.json                     dataset description + shard list
//! DIR/shard-00000/images/00000000.png  one RGB PNG per sample (global index)
//! DIR/shard-00000/maps.safetensors   tensor "maps": F16 [N, M, M, 3]
//! DIR/shard-00000/meta.jsonl         one SampleMeta JSON per line, in order
//! ```
//! Writing streams: the maps file's header is written first (the shard's sample
//! count is known up front), then each map is appended, so memory stays bounded
//! for any count. A shard is built in `shard-NNNNN.partial/` and renamed when done.

use crate::config::{Split, SynthConfig};
use crate::error::SynthError;
use crate::sample::{Sample, SampleMeta};
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// Format tag of index.json.
pub const FORMAT: &str = "densebody-synth/1";

/// One shard in the index.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardEntry {
    pub name: String,
    /// Global index of its first sample.
    pub first: u64,
    pub count: u64,
}

/// index.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetIndex {
    pub format: String,
    pub model: String,
    pub uv_layout: String,
    pub seed: u64,
    pub split: Split,
    pub count: u64,
    pub resolution: usize,
    pub map_resolution: usize,
    pub joint_names: Vec<String>,
    pub config: SynthConfig,
    /// Motion clips the split draws from (names).
    pub clips: Vec<String>,
    pub shards: Vec<ShardEntry>,
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), SynthError> {
    densebody_body::fsutil::write_atomic(path, bytes).map_err(|e| SynthError::io(path, e))
}

/// The safetensors header of a maps file holding `n` maps of side `m`.
fn maps_header(n: u64, m: usize, first: u64) -> Vec<u8> {
    let bytes = n * (m * m * 3) as u64 * 2;
    let json = serde_json::json!({
        "maps": {"dtype": "F16", "shape": [n, m, m, 3], "data_offsets": [0, bytes]},
        "__metadata__": {"format": FORMAT, "first_index": first.to_string()},
    })
    .to_string();
    let mut h = json.into_bytes();
    // Pad so the data starts 8-byte aligned (as the safetensors crate does).
    while !(h.len() + 8).is_multiple_of(8) {
        h.push(b' ');
    }
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend(h);
    out
}

/// Streams samples into shards under a dataset directory.
pub struct ShardWriter {
    dir: PathBuf,
    shard_size: u64,
    index: DatasetIndex,
    current: Option<OpenShard>,
}

struct OpenShard {
    name: String,
    partial: PathBuf,
    first: u64,
    expected: u64,
    written: u64,
    maps: BufWriter<File>,
    meta: BufWriter<File>,
}

impl ShardWriter {
    /// Starts a dataset of `index.count` samples in `dir` (created if missing), with at
    /// most `shard_size` samples per shard. `index.shards` is filled as shards finish.
    pub fn create(
        dir: &Path,
        shard_size: u64,
        mut index: DatasetIndex,
    ) -> Result<Self, SynthError> {
        if shard_size == 0 {
            return Err(SynthError::Config("shard size must be at least 1".into()));
        }
        std::fs::create_dir_all(dir).map_err(|e| SynthError::io(dir, e))?;
        index.format = FORMAT.into();
        index.shards.clear();
        Ok(ShardWriter {
            dir: dir.to_path_buf(),
            shard_size,
            index,
            current: None,
        })
    }

    fn open_shard(&mut self, first: u64) -> Result<(), SynthError> {
        let k = first / self.shard_size;
        let name = format!("shard-{k:05}");
        let partial = self.dir.join(format!("{name}.partial"));
        if partial.exists() {
            std::fs::remove_dir_all(&partial).map_err(|e| SynthError::io(&partial, e))?;
        }
        let images = partial.join("images");
        std::fs::create_dir_all(&images).map_err(|e| SynthError::io(&images, e))?;
        let expected = self.shard_size.min(self.index.count - first);
        let mp = partial.join("maps.safetensors");
        let mut maps = BufWriter::new(File::create(&mp).map_err(|e| SynthError::io(&mp, e))?);
        maps.write_all(&maps_header(expected, self.index.map_resolution, first))
            .map_err(|e| SynthError::io(&mp, e))?;
        let jp = partial.join("meta.jsonl");
        let meta = BufWriter::new(File::create(&jp).map_err(|e| SynthError::io(&jp, e))?);
        self.current = Some(OpenShard {
            name,
            partial,
            first,
            expected,
            written: 0,
            maps,
            meta,
        });
        Ok(())
    }

    /// Appends the next sample (samples must arrive in index order 0, 1, 2, ...).
    pub fn push(&mut self, sample: &Sample) -> Result<(), SynthError> {
        let next = self.index.shards.iter().map(|s| s.count).sum::<u64>()
            + self.current.as_ref().map_or(0, |c| c.written);
        if sample.meta.index != next || next >= self.index.count {
            return Err(SynthError::Config(format!(
                "sample {} pushed, expected sample {next} of {}",
                sample.meta.index, self.index.count
            )));
        }
        if sample.map_resolution != self.index.map_resolution
            || sample.resolution != self.index.resolution
        {
            return Err(SynthError::Config(
                "sample resolution does not match the dataset".into(),
            ));
        }
        if self.current.is_none() {
            self.open_shard(next)?;
        }
        let sh = self.current.as_mut().expect("shard opened above");
        let img_path = sh.partial.join("images").join(format!("{next:08}.png"));
        let side = sample.resolution as u32;
        let png = encode_png(&sample.image, side, side, image::ExtendedColorType::Rgb8)
            .map_err(|e| SynthError::invalid(&img_path, format!("PNG encode failed: {e}")))?;
        std::fs::write(&img_path, &png).map_err(|e| SynthError::io(&img_path, e))?;
        let mut buf = Vec::with_capacity(sample.map.len() * 2);
        for &v in &sample.map {
            buf.extend_from_slice(&half::f16::from_f32(v).to_le_bytes());
        }
        let mp = sh.partial.join("maps.safetensors");
        sh.maps
            .write_all(&buf)
            .map_err(|e| SynthError::io(&mp, e))?;
        let line = serde_json::to_string(&sample.meta)
            .map_err(|e| SynthError::Config(format!("metadata: {e}")))?;
        let jp = sh.partial.join("meta.jsonl");
        writeln!(sh.meta, "{line}").map_err(|e| SynthError::io(&jp, e))?;
        sh.written += 1;
        if sh.written == sh.expected {
            self.close_shard()?;
        }
        Ok(())
    }

    fn close_shard(&mut self) -> Result<(), SynthError> {
        let Some(mut sh) = self.current.take() else {
            return Ok(());
        };
        sh.maps
            .flush()
            .map_err(|e| SynthError::io(sh.partial.join("maps.safetensors"), e))?;
        sh.meta
            .flush()
            .map_err(|e| SynthError::io(sh.partial.join("meta.jsonl"), e))?;
        drop(sh.maps);
        drop(sh.meta);
        let done = self.dir.join(&sh.name);
        if done.exists() {
            std::fs::remove_dir_all(&done).map_err(|e| SynthError::io(&done, e))?;
        }
        std::fs::rename(&sh.partial, &done).map_err(|e| SynthError::io(&done, e))?;
        self.index.shards.push(ShardEntry {
            name: sh.name,
            first: sh.first,
            count: sh.written,
        });
        // Keep index.json current so a long run's finished shards are usable.
        self.write_index()
    }

    fn write_index(&self) -> Result<(), SynthError> {
        let json = serde_json::to_vec_pretty(&self.index)
            .map_err(|e| SynthError::Config(format!("index: {e}")))?;
        write_atomic(&self.dir.join("index.json"), &json)
    }

    /// Finishes the dataset; fails if fewer samples than announced were pushed.
    pub fn finish(mut self) -> Result<DatasetIndex, SynthError> {
        let pushed = self.index.shards.iter().map(|s| s.count).sum::<u64>()
            + self.current.as_ref().map_or(0, |c| c.written);
        if pushed != self.index.count {
            return Err(SynthError::Config(format!(
                "dataset announced {} samples, {pushed} were written",
                self.index.count
            )));
        }
        self.close_shard()?;
        self.write_index()?;
        Ok(self.index)
    }
}

/// A PNG of 8-bit `pixels` (`colour`: RGB or grey), fast compression: the
/// dataset's image files.
pub(crate) fn encode_png(
    pixels: &[u8],
    width: u32,
    height: u32,
    colour: image::ExtendedColorType,
) -> image::ImageResult<Vec<u8>> {
    use image::ImageEncoder;
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new_with_quality(
        &mut png,
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::Sub,
    )
    .write_image(pixels, width, height, colour)?;
    Ok(png)
}

/// Reads a dataset written by [`ShardWriter`], one sample at a time.
pub struct ShardReader {
    dir: PathBuf,
    index: DatasetIndex,
    /// Cached metadata lines of the last shard read.
    cached: Option<(usize, Vec<SampleMeta>)>,
}

impl ShardReader {
    /// Opens `dir/index.json` and checks its format.
    pub fn open(dir: &Path) -> Result<Self, SynthError> {
        let path = dir.join("index.json");
        let text = std::fs::read_to_string(&path).map_err(|e| SynthError::io(&path, e))?;
        let index: DatasetIndex = serde_json::from_str(&text)
            .map_err(|e| SynthError::invalid(&path, format!("not a dataset index: {e}")))?;
        if index.format != FORMAT {
            return Err(SynthError::invalid(
                &path,
                format!("format '{}', expected '{FORMAT}'", index.format),
            ));
        }
        Ok(ShardReader {
            dir: dir.to_path_buf(),
            index,
            cached: None,
        })
    }

    pub fn index(&self) -> &DatasetIndex {
        &self.index
    }

    /// Number of samples in finished shards.
    pub fn len(&self) -> u64 {
        self.index.shards.iter().map(|s| s.count).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Reads sample `i` (image, map and metadata).
    pub fn get(&mut self, i: u64) -> Result<Sample, SynthError> {
        let (si, sh) = self
            .index
            .shards
            .iter()
            .enumerate()
            .find(|(_, s)| i >= s.first && i < s.first + s.count)
            .ok_or_else(|| {
                SynthError::Config(format!(
                    "sample {i} is not in the dataset ({} samples)",
                    self.len()
                ))
            })?;
        let sh = sh.clone();
        let sdir = self.dir.join(&sh.name);
        let local = (i - sh.first) as usize;
        let meta = self.meta(si, &sdir)?.get(local).cloned().ok_or_else(|| {
            SynthError::invalid(sdir.join("meta.jsonl"), format!("no line for sample {i}"))
        })?;
        if meta.index != i {
            return Err(SynthError::invalid(
                sdir.join("meta.jsonl"),
                format!("line {local} holds sample {}, expected {i}", meta.index),
            ));
        }
        let img_path = sdir.join("images").join(format!("{i:08}.png"));
        let img = image::open(&img_path)
            .map_err(|e| SynthError::invalid(&img_path, format!("cannot read image: {e}")))?
            .into_rgb8();
        let res = self.index.resolution;
        if img.width() as usize != res || img.height() as usize != res {
            return Err(SynthError::invalid(
                &img_path,
                format!(
                    "image is {}x{}, expected {res}x{res}",
                    img.width(),
                    img.height()
                ),
            ));
        }
        let map = read_map(
            &sdir.join("maps.safetensors"),
            local,
            sh.count,
            self.index.map_resolution,
        )?;
        Ok(Sample {
            image: img.into_raw(),
            resolution: res,
            map,
            map_resolution: self.index.map_resolution,
            meta,
        })
    }

    fn meta(&mut self, si: usize, sdir: &Path) -> Result<&Vec<SampleMeta>, SynthError> {
        if self.cached.as_ref().map(|c| c.0) != Some(si) {
            let path = sdir.join("meta.jsonl");
            let f = File::open(&path).map_err(|e| SynthError::io(&path, e))?;
            let mut v = Vec::new();
            for (n, line) in BufReader::new(f).lines().enumerate() {
                let line = line.map_err(|e| SynthError::io(&path, e))?;
                v.push(
                    serde_json::from_str(&line)
                        .map_err(|e| SynthError::invalid(&path, format!("line {}: {e}", n + 1)))?,
                );
            }
            self.cached = Some((si, v));
        }
        Ok(&self.cached.as_ref().expect("filled above").1)
    }
}

/// Reads map `local` of a shard's maps file, checking the header.
fn read_map(path: &Path, local: usize, count: u64, m: usize) -> Result<Vec<f32>, SynthError> {
    let mut f = File::open(path).map_err(|e| SynthError::io(path, e))?;
    let mut n8 = [0u8; 8];
    f.read_exact(&mut n8).map_err(|e| SynthError::io(path, e))?;
    let hlen = u64::from_le_bytes(n8);
    if hlen > 1 << 20 {
        return Err(SynthError::invalid(path, "safetensors header too large"));
    }
    let mut h = vec![0u8; hlen as usize];
    f.read_exact(&mut h).map_err(|e| SynthError::io(path, e))?;
    let header: serde_json::Value = serde_json::from_slice(&h)
        .map_err(|e| SynthError::invalid(path, format!("bad safetensors header: {e}")))?;
    let t = &header["maps"];
    let shape: Vec<u64> = t["shape"]
        .as_array()
        .map(|a| a.iter().filter_map(|v| v.as_u64()).collect())
        .unwrap_or_default();
    if t["dtype"] != "F16" || shape != [count, m as u64, m as u64, 3] {
        return Err(SynthError::invalid(
            path,
            format!(
                "tensor 'maps' is {} {:?}, expected F16 [{count}, {m}, {m}, 3]",
                t["dtype"], shape
            ),
        ));
    }
    let per = m * m * 3 * 2;
    f.seek(SeekFrom::Start(8 + hlen + (local * per) as u64))
        .map_err(|e| SynthError::io(path, e))?;
    let mut buf = vec![0u8; per];
    f.read_exact(&mut buf)
        .map_err(|e| SynthError::invalid(path, format!("truncated maps data: {e}")))?;
    Ok(buf
        .chunks_exact(2)
        .map(|b| half::f16::from_le_bytes([b[0], b[1]]).to_f32())
        .collect())
}
