//! UV layout raster tables, position maps, re-sampling, loss weight and part masks
