//! Animation.
/// Report.
pub struct AnimateReport;
/// Animate.
pub fn animate_glb() {}
