//! Fitting the body model to dense vertices and to meshes
