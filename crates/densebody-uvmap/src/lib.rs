//! UV layout raster tables, position maps, re-sampling, loss weight and part masks.
//!
//! A *position map* is an R x R x 3 float image in a UV layout of the body
//! model: row-major, HWC, row 0 = v = 1 (top of the UV square), column 0 = u = 0.
//! Its support pixels hold the x, y, z of the body surface point they show, in
//! the crop frame ([`crop::CropFrame`], docs/crop-frame.md); other pixels are 0.
//!
//! [`UvMapper`] bundles what one layout at one resolution needs: the raster
//! table (pixel -> face + barycentrics), the re-sampling taps (vertex <- texels)
//! and the flip correspondence. Build it once and share it (it is immutable).
//! docs/uvmap.md has the measured re-sampling error per layout and resolution.

#![forbid(unsafe_code)]

pub mod crop;
pub mod cropbox;
pub mod error;
pub mod experiment;
pub mod flip;
pub mod layout;
pub mod masks;
mod pack;
pub mod raster;
pub mod resample;
#[cfg(any(test, feature = "test-support"))]
pub mod synthetic;

pub use crop::{CropBox, CropFrame, Intrinsics};
pub use error::{Result, UvMapError};
pub use flip::FlipTable;
pub use layout::{layout_for, Layout, DEFAULT_LAYOUT};
pub use masks::{LossMasks, MaskOptions, PART_NAMES};
pub use raster::{RasterTable, DEFAULT_DILATION};
pub use resample::{ResampleStats, Taps};

use densebody_body::{BodyModel, UvLayout};

/// The default map resolution (chosen by `densebody uvmap error`; docs/uvmap.md).
pub const DEFAULT_RESOLUTION: usize = 256;

/// Raster table + re-sampling taps + flip table of one layout at one resolution.
#[derive(Debug, Clone)]
pub struct UvMapper {
    pub raster: RasterTable,
    /// Per-vertex re-sampling taps (V items).
    pub taps: Taps,
    /// How the vertices were resolved.
    pub stats: ResampleStats,
    /// Flip correspondence (None if the model has no mirror table).
    pub flip: Option<FlipTable>,
}

impl UvMapper {
    /// Builds the tables of `layout` (a layout of `model`, see [`layout_for`]) at
    /// `resolution`, with the default border ring.
    pub fn new(model: &BodyModel, layout: &UvLayout, resolution: usize) -> Result<Self> {
        Self::with_dilation(model, layout, resolution, DEFAULT_DILATION)
    }

    /// The tables for the model's default layout ([`DEFAULT_LAYOUT`]) at `resolution`.
    pub fn for_model(model: &BodyModel, resolution: usize) -> Result<Self> {
        Self::new(model, &layout_for(model, DEFAULT_LAYOUT)?, resolution)
    }

    /// Like [`UvMapper::new`] with a border ring of `dilation` pixels.
    pub fn with_dilation(
        model: &BodyModel,
        layout: &UvLayout,
        resolution: usize,
        dilation: f32,
    ) -> Result<Self> {
        raster::check_layout(layout, &model.faces, model.num_vertices(), &model.name)?;
        let raster = RasterTable::build(
            layout,
            &model.faces,
            model.num_vertices(),
            resolution,
            dilation,
        )?;
        let (taps, stats) = resample::vertex_taps(&raster, layout, &model.faces, &model.template);
        let flip = match &model.mirror {
            Some(m)
                if m.len() == model.num_vertices() && m.iter().all(|&v| (v as usize) < m.len()) =>
            {
                Some(FlipTable::build(&raster, layout, &model.faces, m, &taps))
            }
            Some(m) => {
                return Err(UvMapError::LayoutMismatch {
                    layout: layout.id.clone(),
                    model: model.name.clone(),
                    problem: format!(
                        "mirror table has {} entries or an index out of range for {} vertices",
                        m.len(),
                        model.num_vertices()
                    ),
                })
            }
            None => None,
        };
        Ok(UvMapper {
            raster,
            taps,
            stats,
            flip,
        })
    }

    /// Map resolution R.
    pub fn resolution(&self) -> usize {
        self.raster.resolution
    }

    /// Id of the layout the tables were built from.
    pub fn layout_id(&self) -> &str {
        &self.raster.layout_id
    }

    /// Number of floats in a map: R * R * 3.
    pub fn map_len(&self) -> usize {
        self.raster.num_pixels() * 3
    }

    fn check_map(&self, map: &[f32]) -> Result<()> {
        if map.len() != self.map_len() {
            return Err(UvMapError::Size {
                what: format!(
                    "position map for layout '{}' at {}^2",
                    self.layout_id(),
                    self.resolution()
                ),
                expected: self.map_len(),
                got: map.len(),
            });
        }
        Ok(())
    }

    /// Rasterises per-vertex values (e.g. posed vertices already in the crop
    /// frame) into a map. Zeros outside the support.
    pub fn render(&self, vertex_values: &[[f32; 3]]) -> Result<Vec<f32>> {
        self.raster.render(vertex_values)
    }

    /// Like [`UvMapper::render`] into a caller buffer (support pixels overwritten).
    pub fn render_into(&self, vertex_values: &[[f32; 3]], out: &mut [f32]) -> Result<()> {
        self.raster.render_into(vertex_values, out)
    }

    /// Re-samples every vertex from a map (never fails for a vertex; see [`resample`]).
    pub fn resample(&self, map: &[f32]) -> Result<Vec<[f32; 3]>> {
        self.check_map(map)?;
        Ok(self.taps.apply3(map))
    }

    /// Left/right flip of a map: the map of the mirrored body (x negated).
    pub fn flip_map(&self, map: &[f32]) -> Result<Vec<f32>> {
        self.check_map(map)?;
        let f = self
            .flip
            .as_ref()
            .ok_or_else(|| UvMapError::NoMirror(self.layout_id().to_string()))?;
        Ok(f.apply(&self.raster, map))
    }

    /// Whether [`Self::flip_map`] is available: the body model has a mirror table.
    pub fn can_flip(&self) -> bool {
        self.flip.is_some()
    }

    /// Loss weight and part masks for these tables.
    pub fn loss_masks(&self, model: &BodyModel, opts: MaskOptions) -> Result<LossMasks> {
        LossMasks::new(model, &self.raster, opts)
    }
}
