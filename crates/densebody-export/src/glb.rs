//! The GLB container (glTF 2.0 binary): writing, reading, and accessor decoding for
//! the files we write (float, u8/u16 components, tightly packed).

use crate::error::{ExportError, Result};
use gltf_json as json;

const MAGIC: u32 = 0x4654_6C67; // "glTF"
const CHUNK_JSON: u32 = 0x4E4F_534A;
const CHUNK_BIN: u32 = 0x004E_4942;

/// Builds a GLB from the document JSON and the binary buffer.
pub fn to_glb(doc: &json::Root, bin: &[u8]) -> Result<Vec<u8>> {
    let mut js = json::serialize::to_vec(doc)
        .map_err(|e| ExportError::Param(format!("cannot encode glTF JSON: {e}")))?;
    while js.len() % 4 != 0 {
        js.push(b' ');
    }
    let mut bin = bin.to_vec();
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let total = 12 + 8 + js.len() + if bin.is_empty() { 0 } else { 8 + bin.len() };
    let mut out = Vec::with_capacity(total);
    out.extend(MAGIC.to_le_bytes());
    out.extend(2u32.to_le_bytes());
    out.extend((total as u32).to_le_bytes());
    out.extend((js.len() as u32).to_le_bytes());
    out.extend(CHUNK_JSON.to_le_bytes());
    out.extend(js);
    if !bin.is_empty() {
        out.extend((bin.len() as u32).to_le_bytes());
        out.extend(CHUNK_BIN.to_le_bytes());
        out.extend(bin);
    }
    Ok(out)
}

/// A parsed GLB: the document and its BIN chunk.
pub struct Glb {
    pub doc: json::Root,
    pub bin: Vec<u8>,
}

fn u32_at(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?))
}

/// Parses GLB bytes; `origin` names the file in errors.
pub fn parse_glb(bytes: &[u8], origin: &str) -> Result<Glb> {
    let bad = |p: &str| ExportError::invalid(origin, p);
    if u32_at(bytes, 0) != Some(MAGIC) {
        return Err(bad("not a GLB file (no 'glTF' magic)"));
    }
    if u32_at(bytes, 4) != Some(2) {
        return Err(bad("unsupported GLB version (expected 2)"));
    }
    let len = u32_at(bytes, 12).ok_or_else(|| bad("truncated GLB header"))? as usize;
    if u32_at(bytes, 16) != Some(CHUNK_JSON) || bytes.len() < 20 + len {
        return Err(bad("first GLB chunk is not a complete JSON chunk"));
    }
    let doc: json::Root = json::deserialize::from_slice(&bytes[20..20 + len])
        .map_err(|e| bad(&format!("bad glTF JSON: {e}")))?;
    let at = 20 + len;
    let bin = match (u32_at(bytes, at), u32_at(bytes, at + 4)) {
        (Some(n), Some(CHUNK_BIN)) => bytes
            .get(at + 8..at + 8 + n as usize)
            .ok_or_else(|| bad("truncated BIN chunk"))?
            .to_vec(),
        _ => Vec::new(),
    };
    Ok(Glb { doc, bin })
}

impl Glb {
    /// Reads accessor `index` as f32 components (normalised ints are scaled to [0, 1]).
    pub fn read_f32(&self, index: usize, origin: &str) -> Result<Vec<f32>> {
        let bad = |p: String| ExportError::invalid(origin, p);
        let acc = self
            .doc
            .accessors
            .get(index)
            .ok_or_else(|| bad(format!("accessor {index} missing")))?;
        let view_i = acc
            .buffer_view
            .ok_or_else(|| bad(format!("accessor {index} has no buffer view")))?
            .value();
        let view = self
            .doc
            .buffer_views
            .get(view_i)
            .ok_or_else(|| bad(format!("buffer view {view_i} missing")))?;
        let ct = match acc.component_type {
            json::validation::Checked::Valid(c) => c.0,
            _ => return Err(bad(format!("accessor {index}: bad component type"))),
        };
        let ty = match acc.type_ {
            json::validation::Checked::Valid(t) => t,
            _ => return Err(bad(format!("accessor {index}: bad type"))),
        };
        let n = acc.count.0 as usize * ty.multiplicity();
        let size = ct.size();
        let stride = view
            .byte_stride
            .map(|s| s.0)
            .unwrap_or(size * ty.multiplicity());
        let start = view.byte_offset.map_or(0, |o| o.0 as usize)
            + acc.byte_offset.map_or(0, |o| o.0 as usize);
        let per = ty.multiplicity();
        let mut out = Vec::with_capacity(n);
        for e in 0..acc.count.0 as usize {
            for c in 0..per {
                let at = start + e * stride + c * size;
                let b = self
                    .bin
                    .get(at..at + size)
                    .ok_or_else(|| bad(format!("accessor {index} reads past the buffer")))?;
                use json::accessor::ComponentType as C;
                let v = match ct {
                    C::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
                    C::U8 if acc.normalized => b[0] as f32 / 255.0,
                    C::U8 => b[0] as f32,
                    C::U16 if acc.normalized => u16::from_le_bytes([b[0], b[1]]) as f32 / 65535.0,
                    C::U16 => u16::from_le_bytes([b[0], b[1]]) as f32,
                    C::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32,
                    _ => return Err(bad(format!("accessor {index}: unsupported component type"))),
                };
                out.push(v);
            }
        }
        Ok(out)
    }
}
