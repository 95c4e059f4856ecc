//! glTF 2.0 writer (gltf-json): skinned mesh, joint nodes, inverse bind matrices,
//! optional morph targets, texture and animation.

use crate::error::{ExportError, Result};
use crate::skeleton::Prepared;
use crate::{write_atomic, Avatar, ExportOptions};
use gltf_json as json;
use json::validation::{Checked::Valid, USize64};
use json::Index;
use nalgebra::{Matrix4, UnitQuaternion, Vector3};
use std::collections::BTreeMap;
use std::path::Path;

/// A document under construction with its binary buffer.
pub struct DocBuilder {
    pub root: json::Root,
    pub bin: Vec<u8>,
}

/// Raw value of an `extras` field.
pub(crate) fn extras(v: serde_json::Value) -> json::Extras {
    serde_json::value::to_raw_value(&v).ok()
}

impl DocBuilder {
    /// A builder around an existing document and buffer (e.g. to append animation).
    pub fn from_parts(root: json::Root, bin: Vec<u8>) -> Self {
        DocBuilder { root, bin }
    }

    /// Appends bytes as a new buffer view (4-byte aligned).
    pub fn view(
        &mut self,
        bytes: &[u8],
        target: Option<json::buffer::Target>,
    ) -> Index<json::buffer::View> {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        self.root.push(json::buffer::View {
            buffer: Index::new(0),
            byte_length: USize64(bytes.len() as u64),
            byte_offset: Some(USize64(offset as u64)),
            byte_stride: None,
            name: None,
            target: target.map(Valid),
            extensions: None,
            extras: None,
        })
    }

    /// Appends an accessor over `values` (f32), `per` components per element.
    pub fn f32_accessor(
        &mut self,
        values: &[f32],
        ty: json::accessor::Type,
        target: Option<json::buffer::Target>,
        bounds: bool,
    ) -> Index<json::accessor::Accessor> {
        let per = ty.multiplicity();
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let view = self.view(&bytes, target);
        let (min, max) = if bounds {
            let mut lo = vec![f32::INFINITY; per];
            let mut hi = vec![f32::NEG_INFINITY; per];
            for e in values.chunks_exact(per) {
                for c in 0..per {
                    lo[c] = lo[c].min(e[c]);
                    hi[c] = hi[c].max(e[c]);
                }
            }
            (Some(serde_json::json!(lo)), Some(serde_json::json!(hi)))
        } else {
            (None, None)
        };
        self.accessor(
            view,
            values.len() / per,
            json::accessor::ComponentType::F32,
            ty,
            min,
            max,
        )
    }

    fn accessor(
        &mut self,
        view: Index<json::buffer::View>,
        count: usize,
        ct: json::accessor::ComponentType,
        ty: json::accessor::Type,
        min: Option<serde_json::Value>,
        max: Option<serde_json::Value>,
    ) -> Index<json::accessor::Accessor> {
        self.root.push(json::Accessor {
            buffer_view: Some(view),
            byte_offset: None,
            count: USize64(count as u64),
            component_type: Valid(json::accessor::GenericComponentType(ct)),
            extensions: None,
            extras: None,
            type_: Valid(ty),
            min,
            max,
            name: None,
            normalized: false,
            sparse: None,
        })
    }

    /// The finished buffer entry (call once, after all views).
    fn finish_buffer(&mut self, uri: Option<String>) {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let b = json::Buffer {
            byte_length: USize64(self.bin.len() as u64),
            name: None,
            uri,
            extensions: None,
            extras: None,
        };
        if self.root.buffers.is_empty() {
            self.root.buffers.push(b);
        } else {
            self.root.buffers[0] = b;
        }
    }

    /// GLB bytes.
    pub fn glb(mut self) -> Result<Vec<u8>> {
        self.finish_buffer(None);
        crate::glb::to_glb(&self.root, &self.bin)
    }
}

pub(crate) fn quat_f32(q: &UnitQuaternion<f64>) -> [f32; 4] {
    let c = q.as_ref().coords; // x, y, z, w
    let v = [c.x as f32, c.y as f32, c.z as f32, c.w as f32];
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    v.map(|x| x / n)
}

pub(crate) fn vec_f32(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

fn mat_cols(m: &Matrix4<f64>) -> [f32; 16] {
    let mut out = [0f32; 16];
    for (i, x) in m.iter().enumerate() {
        out[i] = *x as f32; // nalgebra iterates column-major, as glTF stores matrices.
    }
    out[3] = 0.0;
    out[7] = 0.0;
    out[11] = 0.0;
    out[15] = 1.0;
    out
}

impl DocBuilder {
    /// An empty document whose asset names densebody and the body model's licence.
    pub fn for_model(model: &densebody_body::BodyModel) -> DocBuilder {
        DocBuilder {
            root: json::Root {
                asset: json::Asset {
                    generator: Some(format!("densebody {}", env!("CARGO_PKG_VERSION"))),
                    copyright: Some(format!("Body model '{}': {}", model.name, model.licence)),
                    ..Default::default()
                },
                ..Default::default()
            },
            bin: Vec::new(),
        }
    }
}

/// One avatar's nodes in a document: its skeleton's root joint and its skinned
/// mesh node (both unparented: a scene or a placing node takes them).
pub struct AvatarNodes {
    pub root_joint: Index<json::Node>,
    pub mesh_node: Index<json::Node>,
}

/// Builds the glTF document for `avatar`.
pub fn build(avatar: &Avatar<'_>, opts: &ExportOptions) -> Result<(DocBuilder, Prepared)> {
    let mut d = DocBuilder::for_model(avatar.model);
    let (nodes, p) = append_avatar(&mut d, avatar, opts)?;
    let scene = d.root.push(json::Scene {
        extensions: None,
        extras: extras(serde_json::json!({
            "densebody": {
                "body_model": avatar.model.name,
                "rig": avatar.model.rigs[avatar.rig].name,
                "rest_pose": format!("{:?}", opts.rest).to_lowercase(),
                "beta": avatar.beta,
            }
        })),
        name: Some(opts.name.clone()),
        nodes: vec![nodes.root_joint, nodes.mesh_node],
    });
    d.root.scene = Some(scene);
    Ok((d, p))
}

/// Adds `avatar` (mesh, material, joint nodes, skin) to `d`; the scene is the
/// caller's. Names: the mesh and its node `<opts.name>_body`.
pub fn append_avatar(
    d: &mut DocBuilder,
    avatar: &Avatar<'_>,
    opts: &ExportOptions,
) -> Result<(AvatarNodes, Prepared)> {
    let p = Prepared::new(avatar, opts)?;
    use json::accessor::Type;
    use json::buffer::Target::{ArrayBuffer, ElementArrayBuffer};
    use json::mesh::Semantic;
    let flat3 = |v: &[[f32; 3]]| v.iter().flatten().copied().collect::<Vec<f32>>();
    let mut attrs = BTreeMap::new();
    attrs.insert(
        Valid(Semantic::Positions),
        d.f32_accessor(&flat3(&p.positions), Type::Vec3, Some(ArrayBuffer), true),
    );
    attrs.insert(
        Valid(Semantic::Normals),
        d.f32_accessor(&flat3(&p.normals), Type::Vec3, Some(ArrayBuffer), false),
    );
    if let Some(uv) = &p.uvs {
        let flat: Vec<f32> = uv.iter().flatten().copied().collect();
        attrs.insert(
            Valid(Semantic::TexCoords(0)),
            d.f32_accessor(&flat, Type::Vec2, Some(ArrayBuffer), false),
        );
    }
    let k = p.influences;
    let nv = p.positions.len();
    for set in 0..k / 4 {
        let mut jb = Vec::with_capacity(nv * 8);
        let mut wv = Vec::with_capacity(nv * 4);
        for v in 0..nv {
            for s in 0..4 {
                jb.extend(p.joints[v * k + set * 4 + s].to_le_bytes());
                wv.push(p.weights[v * k + set * 4 + s]);
            }
        }
        let view = d.view(&jb, Some(ArrayBuffer));
        let ja = d.accessor(
            view,
            nv,
            json::accessor::ComponentType::U16,
            Type::Vec4,
            None,
            None,
        );
        attrs.insert(Valid(Semantic::Joints(set as u32)), ja);
        attrs.insert(
            Valid(Semantic::Weights(set as u32)),
            d.f32_accessor(&wv, Type::Vec4, Some(ArrayBuffer), false),
        );
    }
    let idx_bytes: Vec<u8> = p.indices.iter().flat_map(|i| i.to_le_bytes()).collect();
    let iview = d.view(&idx_bytes, Some(ElementArrayBuffer));
    let max_index = p.indices.iter().copied().max().unwrap_or(0);
    let indices = d.accessor(
        iview,
        p.indices.len(),
        json::accessor::ComponentType::U32,
        Type::Scalar,
        Some(serde_json::json!([0])),
        Some(serde_json::json!([max_index])),
    );
    let targets = (!p.morphs.is_empty()).then(|| {
        p.morphs
            .iter()
            .map(|(_, offs)| json::mesh::MorphTarget {
                positions: Some(d.f32_accessor(&flat3(offs), Type::Vec3, Some(ArrayBuffer), true)),
                normals: None,
                tangents: None,
            })
            .collect::<Vec<_>>()
    });
    let material = add_material(d, opts)?;
    let mesh = d.root.push(json::Mesh {
        extensions: None,
        extras: (!p.morphs.is_empty()).then(|| extras(serde_json::json!({ "targetNames": p.morphs.iter().map(|m| &m.0).collect::<Vec<_>>() }))).flatten(),
        name: Some(format!("{}_body", opts.name)),
        primitives: vec![json::mesh::Primitive {
            attributes: attrs,
            extensions: None,
            extras: None,
            indices: Some(indices),
            material: Some(material),
            mode: Valid(json::mesh::Mode::Triangles),
            targets,
        }],
        weights: (!p.morphs.is_empty()).then(|| vec![0.0; p.morphs.len()]),
    });

    // Joint nodes first (node index = first + joint index), the mesh node last.
    let first = d.root.nodes.len() as u32;
    let trs = p.local_trs(&p.pose_world);
    let nj = p.names.len();
    let mut children: Vec<Vec<Index<json::Node>>> = vec![Vec::new(); nj];
    for (c, par) in p.parents.iter().enumerate() {
        if let Some(par) = par {
            children[*par].push(Index::new(first + c as u32));
        }
    }
    for c in 0..nj {
        let (t, q) = &trs[c];
        d.root.push(json::Node {
            name: Some(p.names[c].clone()),
            translation: Some(vec_f32(t)),
            rotation: Some(json::scene::UnitQuaternion(quat_f32(q))),
            children: (!children[c].is_empty()).then(|| children[c].clone()),
            ..Default::default()
        });
    }
    let ibm: Vec<f32> = p.inverse_bind().iter().flat_map(mat_cols).collect();
    let ibm = d.f32_accessor(&ibm, Type::Mat4, None, false);
    let skin = d.root.push(json::Skin {
        extensions: None,
        extras: None,
        inverse_bind_matrices: Some(ibm),
        joints: (first..first + nj as u32).map(Index::new).collect(),
        name: Some(avatar.model.rigs[avatar.rig].name.clone()),
        skeleton: Some(Index::new(first)),
    });
    let mesh_node = d.root.push(json::Node {
        name: Some(format!("{}_body", opts.name)),
        mesh: Some(mesh),
        skin: Some(skin),
        ..Default::default()
    });
    let nodes = AvatarNodes {
        root_joint: Index::new(first),
        mesh_node,
    };
    Ok((nodes, p))
}

fn add_material(d: &mut DocBuilder, opts: &ExportOptions) -> Result<Index<json::Material>> {
    let mut pbr = json::material::PbrMetallicRoughness {
        base_color_factor: json::material::PbrBaseColorFactor([0.8, 0.62, 0.52, 1.0]),
        metallic_factor: json::material::StrengthFactor(0.0),
        roughness_factor: json::material::StrengthFactor(0.8),
        ..Default::default()
    };
    if let Some(img) = &opts.texture {
        let mut png = Vec::new();
        image::DynamicImage::ImageRgb8(img.clone())
            .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| ExportError::Param(format!("cannot encode texture PNG: {e}")))?;
        let view = d.view(&png, None);
        let image = d.root.push(json::Image {
            buffer_view: Some(view),
            mime_type: Some(json::image::MimeType("image/png".into())),
            name: Some("photo_texture".into()),
            uri: None,
            extensions: None,
            extras: None,
        });
        let sampler = d.root.push(json::texture::Sampler {
            mag_filter: Some(Valid(json::texture::MagFilter::Linear)),
            min_filter: Some(Valid(json::texture::MinFilter::LinearMipmapLinear)),
            ..Default::default()
        });
        let tex = d.root.push(json::Texture {
            name: None,
            sampler: Some(sampler),
            source: image,
            extensions: None,
            extras: None,
        });
        pbr.base_color_factor = json::material::PbrBaseColorFactor([1.0; 4]);
        pbr.base_color_texture = Some(json::texture::Info {
            index: tex,
            tex_coord: 0,
            extensions: None,
            extras: None,
        });
    }
    Ok(d.root.push(json::Material {
        name: Some("skin".into()),
        pbr_metallic_roughness: pbr,
        ..Default::default()
    }))
}

/// Writes a binary glTF (.glb).
pub fn write_glb(avatar: &Avatar<'_>, opts: &ExportOptions, path: &Path) -> Result<()> {
    let (d, _) = build(avatar, opts)?;
    write_atomic(path, &d.glb()?)
}

/// Writes a .gltf with its buffer in `<stem>.bin` next to it.
pub fn write_gltf(avatar: &Avatar<'_>, opts: &ExportOptions, path: &Path) -> Result<()> {
    let (mut d, _) = build(avatar, opts)?;
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .ok_or_else(|| ExportError::Param(format!("{}: bad file name", path.display())))?;
    let bin_name = format!("{stem}.bin");
    d.finish_buffer(Some(bin_name.clone()));
    write_atomic(&path.with_file_name(&bin_name), &d.bin)?;
    let js = json::serialize::to_string_pretty(&d.root)
        .map_err(|e| ExportError::Param(format!("cannot encode glTF JSON: {e}")))?;
    write_atomic(path, js.as_bytes())
}
