//! SURREAL-like synthetic samples: shapes, poses, camera, software rendering, shards
