//! USD writer.
use crate::error::{ExportError, Result};
use crate::{Avatar, ExportOptions};
use std::path::Path;
/// Writes .usda.
pub fn write_usda(_a: &Avatar<'_>, _o: &ExportOptions, p: &Path) -> Result<()> {
    Err(ExportError::Param(format!("{}: not yet", p.display())))
}
/// Writes .usdc/.usdz.
pub fn write_usd_binary(_a: &Avatar<'_>, _o: &ExportOptions, p: &Path) -> Result<()> {
    Err(ExportError::Param(format!("{}: not yet", p.display())))
}
